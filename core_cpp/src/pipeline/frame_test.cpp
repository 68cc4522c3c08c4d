// Sim engine frames (pipeline/frame.hpp): the identity view pinned bit for bit, and sheared
// volumes (RenderParams::unshear) against checks that do not share the engine's formulas:
//  - scaling: U = diag(1/a, 1/b, 1/c) is the unsheared volume with origin and spacing scaled;
//  - rotation: U = R is the unsheared volume seen by the camera (and clip planes) rotated by R;
//  - a true shear against a small double-precision ray caster written here (world samples at
//    t0 + k dt mapped by U into the grid, world-frame central differences for the gradient),
//    in every mode, and on perspective fans diverging enough to be averaged.
// The sheared tests draw fresh seeds, printed on failure; CUBE3_SEED=<n> replays one.
#include "pipeline/frame.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>
#include <vector>

#include "cube3/camera.hpp"
#include "cube3/crc32c.hpp"
#include "cube3/device.hpp"

using namespace cube3;

namespace {

// Deterministic on every standard library (std::uniform_real_distribution is not).
struct Rng {
  std::mt19937_64 g;
  explicit Rng(uint64_t seed) : g(seed) {}
  double uni(double a, double b) { return a + (b - a) * double(g() >> 11) * 0x1p-53; }
  int pick(int lo, int hi) { return lo + int(g() % uint64_t(hi - lo + 1)); }  // [lo, hi]
};

uint64_t fresh_seed() {
  return std::random_device{}() ^ uint64_t(std::chrono::steady_clock::now().time_since_epoch().count());
}

struct Case {
  VolumeDesc desc;
  std::vector<uint16_t> data;  // (z, y, x)
};

// A band-limited random volume (what scanners deliver): four Gaussian blobs, 16 bits.
Case smooth_volume(Rng& rng, int nx, int ny, int nz) {
  Case c;
  c.desc.nx = nx, c.desc.ny = ny, c.desc.nz = nz;
  c.desc.dtype = DType::U16;
  std::vector<double> f(size_t(nx) * ny * nz, 0.0);
  for (int b = 0; b < 4; ++b) {
    const double cx = rng.uni(0.2, 0.8), cy = rng.uni(0.2, 0.8), cz = rng.uni(0.2, 0.8);
    const double s = rng.uni(0.12, 0.3), w = rng.uni(0.3, 1.0);
    for (int z = 0; z < nz; ++z)
      for (int y = 0; y < ny; ++y)
        for (int x = 0; x < nx; ++x) {
          const double dx = double(x) / (nx - 1) - cx, dy = double(y) / (ny - 1) - cy, dz = double(z) / (nz - 1) - cz;
          f[(size_t(z) * ny + y) * nx + x] += w * std::exp(-(dx * dx + dy * dy + dz * dz) / (2 * s * s));
        }
  }
  const double mx = *std::max_element(f.begin(), f.end());
  c.data.resize(f.size());
  for (size_t i = 0; i < f.size(); ++i) c.data[i] = uint16_t(std::lround(f[i] / mx * 65535.0));
  return c;
}

TransferFunction ramp_tf(Rng& rng) {
  TransferFunction tf;
  tf.color = {{0, 0.1, 0.2, 0.9}, {0.4, 0.9, 0.4, 0.1}, {1, 1, 1, 0.8}};
  tf.opacity = {{0, 0}, {0.3, rng.uni(0.05, 0.3)}, {1, rng.uni(0.4, 0.9)}};
  tf.range_lo = 0, tf.range_hi = 65535;
  return tf;
}

std::vector<float> render_sim(const Case& c, const Camera& cam, int W, int H, const RenderParams& P,
                              Counters* counters = nullptr, int threads = 2) {
  Volume vol(c.desc, c.data.data(), c.data.size() * sizeof(uint16_t));
  Device dev("sim", threads);
  RenderRequest req;
  req.camera = cam, req.width = W, req.height = H, req.params = P;
  std::vector<float> img(size_t(W) * H * 4);
  dev.render(vol, req, img.data());
  if (counters) *counters = dev.stats();
  return img;
}

double psnr(const std::vector<float>& a, const std::vector<float>& b) {
  double se = 0;
  for (size_t i = 0; i < a.size(); ++i) se += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
  const double mse = se / double(a.size());
  return mse == 0 ? 200.0 : 10.0 * std::log10(1.0 / mse);
}

double max_error(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(double(a[i]) - b[i]));
  return m;
}

Vec3 box_centre(const VolumeDesc& d) {
  return d.origin + 0.5 * Vec3{d.spacing.x * (d.nx - 1), d.spacing.y * (d.ny - 1), d.spacing.z * (d.nz - 1)};
}
double box_radius(const VolumeDesc& d) {
  return 0.5 * norm(Vec3{d.spacing.x * (d.nx - 1), d.spacing.y * (d.ny - 1), d.spacing.z * (d.nz - 1)});
}

// A camera at `dist` radii from `centre` along a random direction, framing a sphere of `radius`.
Camera framing(Rng& rng, const Vec3& centre, double radius, bool parallel, double dist = 3.0) {
  const double az = rng.uni(0, 2 * M_PI), el = rng.uni(-1.3, 1.3);
  const Vec3 d{std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
  Camera cam;
  cam.focal_point = centre;
  cam.position = centre + dist * radius * d;
  cam.view_up = std::abs(d.z) < 0.9 ? Vec3{0, 0, 1} : Vec3{1, 0, 0};
  cam.parallel_projection = parallel;
  cam.parallel_scale = radius * rng.uni(0.8, 1.2);
  cam.view_angle = 2.0 * std::atan(rng.uni(0.8, 1.2) / std::sqrt(dist * dist - 1)) * 180.0 / M_PI;
  return cam;
}

// ---------------------------------------------------------------------------------------
// The reference: world rays of the VTK camera, samples at t0 + k dt (world distance) from
// the entry into the sheared box, each world sample p read at grid point U p (tri-linear,
// clamped like cube3/reference.py's Field); gradients by central differences along the
// WORLD axes of that same field (so nothing of the engine's U^T mapping is reused).
struct Reference {
  const Case& c;
  Mat3 U;
  TransferFunction tf;
  std::vector<double> u;  // (raw - lo) / (hi - lo), unclamped

  Reference(const Case& cs, const Mat3& unshear, const TransferFunction& t) : c(cs), U(unshear), tf(t) {
    u.resize(c.data.size());
    for (size_t i = 0; i < u.size(); ++i) u[i] = (double(c.data[i]) - tf.range_lo) / (tf.range_hi - tf.range_lo);
  }
  double field_grid(const Vec3& pg) const {
    const VolumeDesc& d = c.desc;
    const int n[3] = {d.nx, d.ny, d.nz};
    int i0[3], i1[3];
    double f[3];
    for (int a = 0; a < 3; ++a) {
      const double g = std::clamp((pg[a] - d.origin[a]) / d.spacing[a], 0.0, double(n[a] - 1));
      i0[a] = std::min(int(std::floor(g)), std::max(n[a] - 2, 0));
      f[a] = g - i0[a];
      i1[a] = std::min(i0[a] + 1, n[a] - 1);
    }
    double out = 0;
    for (int dz = 0; dz < 2; ++dz)
      for (int dy = 0; dy < 2; ++dy)
        for (int dx = 0; dx < 2; ++dx) {
          const double w = (dx ? f[0] : 1 - f[0]) * (dy ? f[1] : 1 - f[1]) * (dz ? f[2] : 1 - f[2]);
          const int x = dx ? i1[0] : i0[0], y = dy ? i1[1] : i0[1], z = dz ? i1[2] : i0[2];
          out += w * u[(size_t(z) * d.ny + y) * d.nx + x];
        }
    return out;
  }
  double field(const Vec3& pw) const { return field_grid(U * pw); }
  // A deliberately wrong variant for the tests that must tell it apart: the grid frame's
  // gradient taken as the world one (what an engine that forgot U^T would shade with).
  bool grid_gradient = false;
  Vec3 gradient(const Vec3& pw) const {
    const double h = std::min({c.desc.spacing.x, c.desc.spacing.y, c.desc.spacing.z});
    Vec3 g;
    for (int a = 0; a < 3; ++a) {
      Vec3 e;
      e[a] = h;
      g[a] = grid_gradient ? (field_grid(U * pw + e) - field_grid(U * pw - e)) / (2 * h)
                           : (field(pw + e) - field(pw - e)) / (2 * h);
    }
    return g;
  }
  // Entry and exit of world ray (o, d) through the sheared box: its six faces are the planes
  // (U p)_a = lo_a, hi_a, i.e. rows of U dotted with p; slab by slab.
  bool interval(const Vec3& o, const Vec3& d, double& t0, double& t1) const {
    const VolumeDesc& v = c.desc;
    const int n[3] = {v.nx, v.ny, v.nz};
    t0 = -HUGE_VAL, t1 = HUGE_VAL;
    for (int a = 0; a < 3; ++a) {
      const Vec3 row{U.m[3 * a], U.m[3 * a + 1], U.m[3 * a + 2]};
      const double lo = v.origin[a], hi = v.origin[a] + v.spacing[a] * (n[a] - 1);
      const double tol = 1e-6 * v.spacing[a];
      const double oa = dot(row, o), da = dot(row, d);
      if (da == 0) {
        if (oa < lo - tol || oa > hi + tol) return false;
        continue;
      }
      double ta = (lo - oa) / da, tb = (hi - oa) / da;
      if (ta > tb) std::swap(ta, tb);
      t0 = std::max(t0, ta), t1 = std::min(t1, tb);
    }
    t0 = std::max(t0, 0.0);
    return t1 >= t0;
  }
  void shade(double rgb[3], const Vec3& g, const Vec3& L, const Shading& sh) const {
    const double gm = norm(g);
    const double nl = gm > 0 ? std::abs(dot(g, L)) / gm : 0.0;
    const double spec = gm > 0 ? std::pow(nl, sh.specular_power) : 0.0;
    for (int k = 0; k < 3; ++k)
      rgb[k] = std::clamp(rgb[k] * (sh.ambient + sh.diffuse * nl) + sh.specular * spec, 0.0, 1.0);
  }

  std::vector<float> render(const Camera& cam, int W, int H, const RenderParams& P) const {
    CameraRays rays(cam, W, H);
    const Vec3 L = -1.0 * rays.direction();
    const double dt = P.sample_distance;
    const bool shade_on = P.shading.enabled && (P.mode == Mode::Composite || P.mode == Mode::FirstOpaque);
    std::vector<float> img(size_t(W) * H * 4, 0.f);
    for (int i = 0; i < H; ++i)
      for (int j = 0; j < W; ++j) {
        const Ray r = rays.ray(i, j);
        double t0, t1;
        if (!interval(r.origin, r.dir, t0, t1)) continue;
        const int ns = int(std::floor((t1 - t0) / dt + 1e-9)) + 1;
        double C[3] = {0, 0, 0}, A = 0, best = NAN;
        for (int k = 0; k < ns; ++k) {
          const Vec3 p = r.origin + (t0 + k * dt) * r.dir;
          bool keep = true;
          for (const auto& cp : P.clip_planes) keep = keep && dot(p - cp.origin, cp.normal) >= 0;
          if (!keep) continue;
          const double uv = std::clamp(field(p), 0.0, 1.0);
          if (P.mode == Mode::Mip || P.mode == Mode::Minip) {
            if (std::isnan(best) || (P.mode == Mode::Mip ? uv > best : uv < best)) best = uv;
            continue;
          }
          double rgb[3], a;
          if (!tf.table2d.empty()) {
            const auto o = tf.eval_table2d(uv, norm(gradient(p)) / tf.gradient_max);
            rgb[0] = o[0], rgb[1] = o[1], rgb[2] = o[2], a = o[3];
          } else {
            const auto cc = tf.eval_color(uv);
            rgb[0] = cc[0], rgb[1] = cc[1], rgb[2] = cc[2], a = tf.eval_opacity(uv);
          }
          if (P.mode == Mode::FirstOpaque) {
            if (a < P.opaque_threshold) continue;
            if (shade_on) shade(rgb, gradient(p), L, P.shading);
            C[0] = rgb[0], C[1] = rgb[1], C[2] = rgb[2], A = 1;
            break;
          }
          const double alpha = 1.0 - std::pow(1.0 - a, dt);
          if (P.mode == Mode::Composite) {
            if (shade_on) shade(rgb, gradient(p), L, P.shading);
            const double w = (1 - A) * alpha;
            for (int q = 0; q < 3; ++q) C[q] += w * rgb[q];
            A += w;
          } else {
            const double w = P.mode == Mode::Xray ? 1.0 : std::pow(P.depth_cue_weight, k * dt);
            for (int q = 0; q < 3; ++q) C[q] += w * alpha * rgb[q];
            A += w * alpha;
          }
        }
        if (P.mode == Mode::Mip || P.mode == Mode::Minip) {
          if (std::isnan(best)) continue;
          const auto cc = tf.eval_color(best);
          const double a = tf.eval_opacity(best);
          C[0] = cc[0] * a, C[1] = cc[1] * a, C[2] = cc[2] * a, A = a;
        }
        float* out = &img[(size_t(i) * W + j) * 4];
        for (int q = 0; q < 3; ++q) out[q] = float(std::min(C[q], 1.0));
        out[3] = float(std::min(A, 1.0));
      }
    return img;
  }
};

Mat3 diag(double a, double b, double c) {
  Mat3 m;
  m.m = {a, 0, 0, 0, b, 0, 0, 0, c};
  return m;
}
// A random proper rotation (det +1): Gram-Schmidt of random rows.
Mat3 random_rotation(Rng& rng) {
  const Vec3 x = normalize(Vec3{rng.uni(-1, 1), rng.uni(-1, 1), rng.uni(-1, 1)});
  const Vec3 t{rng.uni(-1, 1), rng.uni(-1, 1), rng.uni(-1, 1)};
  const Vec3 y = normalize(t - dot(t, x) * x), z = cross(x, y);
  Mat3 m;
  m.m = {x.x, x.y, x.z, y.x, y.y, y.z, z.x, z.y, z.z};
  return m;
}
// A unit upper-triangular shear, off-diagonals in [-0.4, 0.4] (at least one of them large).
Mat3 random_shear(Rng& rng) {
  Mat3 m;
  m.m[1] = rng.uni(-0.4, 0.4), m.m[2] = rng.uni(-0.4, 0.4), m.m[5] = rng.uni(-0.4, 0.4);
  const int big = rng.pick(0, 2);
  const int idx = big == 0 ? 1 : (big == 1 ? 2 : 5);
  m.m[idx] = (rng.uni(0, 1) < 0.5 ? -1 : 1) * rng.uni(0.25, 0.4);
  return m;
}
std::string mat_str(const Mat3& m) {
  std::string s = "[";
  for (int i = 0; i < 9; ++i) s += std::to_string(m.m[i]) + (i == 8 ? "]" : (i % 3 == 2 ? "; " : ", "));
  return s;
}
std::string cam_str(const Camera& c) {
  char buf[320];
  std::snprintf(buf, sizeof buf,
                "pos (%.4f %.4f %.4f) focal (%.4f %.4f %.4f) up (%.3f %.3f %.3f) %s angle %.2f scale %.3f",
                c.position.x, c.position.y, c.position.z, c.focal_point.x, c.focal_point.y, c.focal_point.z,
                c.view_up.x, c.view_up.y, c.view_up.z, c.parallel_projection ? "parallel" : "perspective", c.view_angle,
                c.parallel_scale);
  return buf;
}

struct ModeCase {
  const char* name;
  Mode mode;
  bool shaded;
  double bound_db;  // PSNR bound on the median of the draws (tests/test_sim_agreement.py's)
};
// tests/test_sim_agreement.py's bounds for the sim engine against the float64 reference on
// smooth volumes (unsheared), 40 x 32 images: composite 35 / 29 (shaded), mip 48, minip 47,
// xray 33, depth_cue 25, first_opaque 26 / 25.
const ModeCase kModes[] = {
    {"composite", Mode::Composite, false, 35.0},
    {"composite_shaded", Mode::Composite, true, 29.0},
    {"mip", Mode::Mip, false, 48.0},
    {"minip", Mode::Minip, false, 47.0},
    {"xray", Mode::Xray, false, 33.0},
    {"depth_cue", Mode::DepthCue, false, 25.0},
    {"first_opaque", Mode::FirstOpaque, false, 26.0},
    {"first_opaque_shaded", Mode::FirstOpaque, true, 25.0},
};

RenderParams params_for(const ModeCase& mc, Rng& rng, double min_spacing) {
  RenderParams P;
  P.mode = mc.mode;
  P.tf = ramp_tf(rng);
  P.shading.enabled = mc.shaded;
  P.gradient = Gradient(rng.pick(0, 2));
  P.sample_distance = 0.6 * min_spacing;
  return P;
}

}  // namespace

namespace {

Mat3 mul(const Mat3& A, const Mat3& B) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double s = 0;
      for (int k = 0; k < 3; ++k) s += A.m[3 * i + k] * B.m[3 * k + j];
      r.m[3 * i + j] = s;
    }
  return r;
}

// A test's seed: CUBE3_SEED=<n> replays a draw, otherwise a fresh one each run.
uint64_t test_seed() {
  if (const char* s = std::getenv("CUBE3_SEED")) return std::strtoull(s, nullptr, 0);
  return fresh_seed();
}
std::string seed_note(uint64_t seed) {
  return "seed " + std::to_string(seed) + " (CUBE3_SEED=" + std::to_string(seed) + " replays it)";
}

// tests/test_sim_agreement.py's smooth_case: 10 .. 23 voxels a side, spacing 0.6 .. 1.6,
// origin in [-5, 5]^3 (here in the grid frame of a sheared volume).
Case random_case(Rng& rng) {
  const int nx = rng.pick(10, 23), ny = rng.pick(10, 23), nz = rng.pick(10, 23);
  Case c = smooth_volume(rng, nx, ny, nz);
  c.desc.spacing = {rng.uni(0.6, 1.6), rng.uni(0.6, 1.6), rng.uni(0.6, 1.6)};
  c.desc.origin = {rng.uni(-5, 5), rng.uni(-5, 5), rng.uni(-5, 5)};
  return c;
}
double min_spacing(const VolumeDesc& d) { return std::min({d.spacing.x, d.spacing.y, d.spacing.z}); }

// The sphere about a sheared volume's box in the world: its grid-frame corners mapped by U^-1.
void world_sphere(const VolumeDesc& d, const Mat3& U, Vec3& centre, double& radius) {
  const Mat3 Ui = U.inverse();
  centre = Ui * box_centre(d);
  radius = 0;
  for (int k = 0; k < 8; ++k) {
    const Vec3 q{d.origin.x + ((k & 1) ? d.spacing.x * (d.nx - 1) : 0.0),
                 d.origin.y + ((k & 2) ? d.spacing.y * (d.ny - 1) : 0.0),
                 d.origin.z + ((k & 4) ? d.spacing.z * (d.nz - 1) : 0.0)};
    radius = std::max(radius, norm(Ui * q - centre));
  }
}

Vec3 random_unit(Rng& rng) {
  for (;;) {
    const Vec3 v{rng.uni(-1, 1), rng.uni(-1, 1), rng.uni(-1, 1)};
    const double n = norm(v);
    if (n > 0.1 && n <= 1) return (1.0 / n) * v;
  }
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string list_db(const std::vector<double>& v) {
  std::string s;
  char buf[32];
  for (double x : v) std::snprintf(buf, sizeof buf, "%s%.1f", s.empty() ? "" : " ", x), s += buf;
  return s;
}

}  // namespace

// ---------------------------------------------------------------------------------------
// 1. Scaling: U = diag(1/a, 1/b, 1/c) with grid-frame origin o and spacing s is the
// unsheared volume with origin diag(a, b, c) o and spacing (a sx, b sy, c sz), seen by the
// same camera and clip planes. In index space the two views are the same rays, so only
// rounding can tell them apart (the grid-frame camera U position, a ray's (U o) + t (U d), a
// clip normal U^-T n against n, the stencil's length |U^-1 e_a| s_a against a s_a).
// Measured on 128 draws (16 of every mode, parallel and perspective, every estimator, a clip
// plane in half of them) and as many rotations below: every image bit-equal to its twin. A
// change that only moves rounding (a parallel lattice ray's origin slid along the ray) cost
// 71 dB on one draw in 16, so the bound is 60 dB: room for such flips, while the mapping
// errors tried all fell under it (the world gradient g instead of U^T g: 22 .. 43 dB; a clip
// normal mapped by U instead of U^-T: 22 .. 36; a fan's t in grid rather than world
// distance: 26 .. 56; the stencil step of the grid frame, min s / |U d|: 53).
constexpr double kScalingBoundDb = 60.0;
// One draw of every mode per round (CUBE3_DRAWS rounds, for measuring), small images: the
// views are the same in both frames.
const int kEquivalenceDraws = std::getenv("CUBE3_DRAWS") ? std::atoi(std::getenv("CUBE3_DRAWS")) : 1;
constexpr int kEqW = 24, kEqH = 20;

namespace {
// One draw of an equivalence: the sheared request (grid case, world camera, params with
// unshear) and its unsheared twin, which must render the same image.
struct Twins {
  Case grid, twin;
  Camera cam, twin_cam;
  RenderParams P, Q;  // P.unshear set, Q the identity
  std::string what;   // for the failure message
};

// kEquivalenceDraws rounds of every mode: make(rng, mode) draws the twins; each PSNR >= bound.
template <class Make>
void check_twins(const char* name, double bound, Make make) {
  const uint64_t seed = test_seed();
  SCOPED_TRACE(seed_note(seed));
  Rng rng(seed);
  std::vector<double> all;
  for (int draw = 0; draw < kEquivalenceDraws; ++draw)
    for (const auto& mc : kModes) {
      const Twins t = make(rng, mc);
      const auto expect = render_sim(t.twin, t.twin_cam, kEqW, kEqH, t.Q);
      const auto img = render_sim(t.grid, t.cam, kEqW, kEqH, t.P);
      const double db = psnr(img, expect);
      all.push_back(db);
      EXPECT_GE(db, bound) << mc.name << " draw " << draw << ": " << t.what << " gradient " << int(t.P.gradient)
                           << (t.P.clip_planes.empty() ? "" : " clip plane") << ", " << cam_str(t.cam) << ", max error "
                           << max_error(img, expect);
    }
  std::printf("%s: PSNR %s dB\n", name, list_db(all).c_str());
}
}  // namespace

TEST(SimFrameSheared, ScalingIsTheUnshearedVolumeWithScaledOriginAndSpacing) {
  check_twins("scaling", kScalingBoundDb, [](Rng& rng, const ModeCase& mc) {
    Twins t;
    t.grid = random_case(rng);
    const double a = rng.uni(0.6, 1.6), b = rng.uni(0.6, 1.6), c = rng.uni(0.6, 1.6);
    t.twin = t.grid;  // the same voxels, unsheared: the grid frame scaled into the world
    t.twin.desc.origin = {a * t.grid.desc.origin.x, b * t.grid.desc.origin.y, c * t.grid.desc.origin.z};
    t.twin.desc.spacing = {a * t.grid.desc.spacing.x, b * t.grid.desc.spacing.y, c * t.grid.desc.spacing.z};
    const Vec3 centre = box_centre(t.twin.desc);
    const double r = box_radius(t.twin.desc);
    const bool parallel = rng.pick(0, 1);
    t.cam = t.twin_cam = framing(rng, centre, r, parallel);
    t.Q = params_for(mc, rng, min_spacing(t.twin.desc));
    if (rng.pick(0, 1)) t.Q.clip_planes.push_back({centre + 0.3 * r * random_unit(rng), random_unit(rng)});
    t.P = t.Q;  // the same world camera and clip plane
    t.P.unshear = diag(1 / a, 1 / b, 1 / c);
    t.what = "diag(" + std::to_string(a) + ", " + std::to_string(b) + ", " + std::to_string(c) + ")";
    return t;
  });
}

// ---------------------------------------------------------------------------------------
// 2. Rotation: U = R is the unsheared volume (the same origin and spacing) seen by the
// camera whose position, focal point and view up are mapped by R, with every clip plane
// (o, n) mapped to (R o, R n). Again the same rays in index space, the headlight's L and the
// world gradient R^T g against R L and g (the same dot product), so only rounding differs;
// the bound is scaling's (measured: 128 draws, every image bit-equal to its twin).
constexpr double kRotationBoundDb = 60.0;

TEST(SimFrameSheared, RotationIsTheUnshearedVolumeSeenByTheRotatedCamera) {
  check_twins("rotation", kRotationBoundDb, [](Rng& rng, const ModeCase& mc) {
    Twins t;
    t.grid = t.twin = random_case(rng);
    const Mat3 R = random_rotation(rng);
    Vec3 centre;
    double r;
    world_sphere(t.grid.desc, R, centre, r);
    const bool parallel = rng.pick(0, 1);
    t.cam = framing(rng, centre, r, parallel);
    t.P = params_for(mc, rng, min_spacing(t.grid.desc));
    if (rng.pick(0, 1)) t.P.clip_planes.push_back({centre + 0.3 * r * random_unit(rng), random_unit(rng)});
    t.Q = t.P;  // unsheared: camera and clip planes into the grid frame
    t.twin_cam = t.cam;
    t.twin_cam.position = R * t.cam.position, t.twin_cam.focal_point = R * t.cam.focal_point;
    t.twin_cam.view_up = R * t.cam.view_up;
    for (auto& cp : t.Q.clip_planes) cp = {R * cp.origin, R * cp.normal};
    t.P.unshear = R;
    t.what = "R = " + mat_str(R);
    return t;
  });
}

// ---------------------------------------------------------------------------------------
// 3. A true shear (random_shear, and random_shear times a rotation) against Reference, every
// mode, with kModes' bounds on the median of the draws (the bounds the unsheared engine
// meets against cube3/reference.py). Where a mode misses its bound (or with
// CUBE3_SHEAR_BASELINE set) the same draws are also rendered unsheared -- identity U, the
// camera moved by the offset of the grid-frame box from the sheared one, the reference
// likewise -- and printed, to tell the shear from the baseline.
// Measured on 30 fresh draws per mode (median, lowest; the same draws unsheared): composite
// 56.0, 46.1 (56.7, 39.7); shaded 48.2, 37.6 (48.5, 39.8); mip 68.8, 57.8 (69.0, 49.9); minip
// 68.9, 57.3 (69.3, 56.7); xray 51.2, 36.7 (51.0, 37.8); depth_cue 50.8, 38.8 (50.4, 41.5);
// first_opaque 44.0, 32.1 (46.1, 31.3); shaded 45.8, 33.6 (43.7, 35.5) dB: the shear costs
// nothing measurable against the baseline.
// Draws per mode (the median of these is held to the bound; CUBE3_DRAWS multiplies them).
const int kShearDraws = std::getenv("CUBE3_DRAWS") ? 5 * std::atoi(std::getenv("CUBE3_DRAWS")) : 5;
const int kFanDraws = std::getenv("CUBE3_DRAWS") ? 3 * std::atoi(std::getenv("CUBE3_DRAWS")) : 3;
namespace {
struct ShearDraw {
  Case g;
  Mat3 U;
  Camera cam;
  RenderParams P;
  Vec3 centre;  // of the sheared box in the world
};
ShearDraw shear_draw(Rng& rng, const ModeCase& mc, int draw) {
  ShearDraw d{random_case(rng), random_shear(rng), {}, {}, {}};
  if (draw % 2) d.U = mul(d.U, random_rotation(rng));
  double r;
  world_sphere(d.g.desc, d.U, d.centre, r);
  d.cam = framing(rng, d.centre, r, rng.pick(0, 1));
  d.P = params_for(mc, rng, min_spacing(d.g.desc));
  d.P.unshear = d.U;
  return d;
}
double shear_psnr(const ShearDraw& d, bool sheared = true) {
  RenderParams P = d.P;
  Camera cam = d.cam;
  if (!sheared) {  // the baseline: the same view of the unsheared box
    P.unshear = Mat3{};
    const Vec3 shift = box_centre(d.g.desc) - d.centre;
    cam.position = cam.position + shift, cam.focal_point = cam.focal_point + shift;
  }
  const Reference ref(d.g, P.unshear, P.tf);
  return psnr(render_sim(d.g, cam, 40, 32, P), ref.render(cam, 40, 32, P));
}
}  // namespace

TEST(SimFrameSheared, TrueShearMatchesTheReferenceInEveryMode) {
  const uint64_t seed = test_seed();
  SCOPED_TRACE(seed_note(seed));
  Rng rng(seed);
  for (const auto& mc : kModes) {
    std::vector<ShearDraw> draws;
    std::vector<double> db;
    std::string detail;
    for (int i = 0; i < kShearDraws; ++i) {
      draws.push_back(shear_draw(rng, mc, i));
      db.push_back(shear_psnr(draws.back()));
      detail += "\n  " + std::to_string(db.back()) + " dB: U = " + mat_str(draws.back().U) + " gradient " +
                std::to_string(int(draws.back().P.gradient)) + ", " + cam_str(draws.back().cam);
    }
    const double med = median(db);
    std::printf("shear %-20s median %.1f dB (bound %.0f): %s\n", mc.name, med, mc.bound_db, list_db(db).c_str());
    if (med >= mc.bound_db && !std::getenv("CUBE3_SHEAR_BASELINE")) continue;
    std::vector<double> base;
    for (const auto& d : draws) base.push_back(shear_psnr(d, false));
    std::printf("  identity U, same draws: median %.1f dB: %s\n", median(base), list_db(base).c_str());
    EXPECT_GE(med, mc.bound_db) << mc.name << ": sheared median " << med << " dB, the same draws unsheared "
                                << median(base) << " dB" << detail;
  }
}

// The 2D transfer function over (value, |grad u|) of a sheared volume: opacity from the world
// gradient's length, every estimator, against the reference (tests/test_sim_agreement.py's
// 2D case and TF2D_BOUND_DB, 22 dB, on the median of the draws).
// Measured on 24 fresh draws per estimator (median, lowest; the same draws unsheared): N6
// 42.7, 27.0 (42.0, 27.0); N10 40.5, 31.5 (40.1, 30.7); N26 40.8, 29.0 (41.2, 31.4) dB. One
// draw of each estimator, held on their median: 5 dB under the lowest single draw measured.
TEST(SimFrameSheared, TwoDimensionalTransferFunctionOverTheWorldGradient) {
  const uint64_t seed = test_seed();
  SCOPED_TRACE(seed_note(seed));
  Rng rng(seed);
  const int rounds = std::getenv("CUBE3_DRAWS") ? std::atoi(std::getenv("CUBE3_DRAWS")) : 1;
  std::vector<double> db, base;
  std::string detail;
  for (int i = 0; i < 3 * rounds; ++i) {  // every estimator in turn
    const ModeCase mc{"tf2d", Mode::Composite, false, 22.0};
    ShearDraw d = shear_draw(rng, mc, i);
    d.P.gradient = Gradient(i % 3);
    const int nv = 16, ng = 8;
    d.P.tf.table2d.resize(size_t(nv) * ng * 4);
    for (int gi = 0; gi < ng; ++gi)
      for (int v = 0; v < nv; ++v) {
        float* t = &d.P.tf.table2d[(size_t(gi) * nv + v) * 4];
        const float fv = float(v) / (nv - 1), fg = float(gi) / (ng - 1);
        t[0] = fv, t[1] = 1 - fv, t[2] = fg, t[3] = fv > 0.2f ? std::min(1.f, 0.2f + 0.8f * fg) : 0.f;
      }
    d.P.tf.table2d_nv = nv, d.P.tf.table2d_ng = ng, d.P.tf.gradient_max = rng.uni(0.05, 0.15);
    db.push_back(shear_psnr(d));
    if (std::getenv("CUBE3_SHEAR_BASELINE")) base.push_back(shear_psnr(d, false));
    detail += "\n  " + std::to_string(db.back()) + " dB: gradient " + std::to_string(i % 3) + ", U = " + mat_str(d.U) +
              ", " + cam_str(d.cam);
  }
  std::printf("tf2d: median %.1f dB: %s%s%s\n", median(db), list_db(db).c_str(), base.empty() ? "" : "; unsheared ",
              list_db(base).c_str());
  EXPECT_GE(median(db), 22.0) << detail;
}

// The world gradient on its own: a field linear in the grid frame, u = u0 + k . (x - o), has
// the constant world gradient U^T k, which every estimator finds up to the 16-bit words and
// TRILIN's 7-bit weights, and the reference's world central differences find exactly. With
// a diffuse headlight the image is then n . L of U^T k, so the engine must agree with the
// reference clearly better than with the same reference shading by the grid frame's k (what
// an engine that forgot U^T would show). Measured on 72 fresh draws: 32.5 .. 53.7 dB (median
// 44.9) against the reference, 0.0 .. 32.4 dB (median 12.6) better than against the wrong
// one; the engine changed to shade with the grid-frame gradient: median 33.5 dB, and -33.8 ..
// 0.0 dB (median -12.1) "better". Bounds on the median of 9 draws.
constexpr double kRampBoundDb = 36.0, kRampMarginDb = 1.0;

TEST(SimFrameSheared, ShadingUsesTheWorldGradient) {
  const uint64_t seed = test_seed();
  SCOPED_TRACE(seed_note(seed));
  Rng rng(seed);
  std::vector<double> ok, gain;
  std::string detail;
  const int rounds = std::getenv("CUBE3_DRAWS") ? 3 * std::atoi(std::getenv("CUBE3_DRAWS")) : 3;
  for (int round = 0; round < rounds; ++round)
    for (int kind = 0; kind < 3; ++kind) {
      Case g;
      g.desc.nx = rng.pick(10, 18), g.desc.ny = rng.pick(10, 18), g.desc.nz = rng.pick(10, 18);
      g.desc.dtype = DType::U16;
      g.desc.spacing = {rng.uni(0.6, 1.6), rng.uni(0.6, 1.6), rng.uni(0.6, 1.6)};
      g.desc.origin = {rng.uni(-5, 5), rng.uni(-5, 5), rng.uni(-5, 5)};
      const Vec3 ext{g.desc.spacing.x * (g.desc.nx - 1), g.desc.spacing.y * (g.desc.ny - 1),
                     g.desc.spacing.z * (g.desc.nz - 1)};
      // k: a random direction, scaled so that u runs over [0.05, 0.95] on the box.
      Vec3 k = random_unit(rng);
      k = (0.9 / (std::abs(k.x) * ext.x + std::abs(k.y) * ext.y + std::abs(k.z) * ext.z)) * k;
      double u0 = 0.05;
      for (int a = 0; a < 3; ++a)
        if (k[a] < 0) u0 -= k[a] * ext[a];
      g.data.resize(size_t(g.desc.nx) * g.desc.ny * g.desc.nz);
      for (int z = 0; z < g.desc.nz; ++z)
        for (int y = 0; y < g.desc.ny; ++y)
          for (int x = 0; x < g.desc.nx; ++x) {
            const Vec3 q{g.desc.spacing.x * x, g.desc.spacing.y * y, g.desc.spacing.z * z};
            g.data[(size_t(z) * g.desc.ny + y) * g.desc.nx + x] = uint16_t(std::lround((u0 + dot(k, q)) * 65535.0));
          }
      Mat3 U = random_shear(rng);
      if (rng.pick(0, 1)) U = mul(U, random_rotation(rng));
      Vec3 centre;
      double r;
      world_sphere(g.desc, U, centre, r);
      const Camera cam = framing(rng, centre, r, rng.pick(0, 1));
      RenderParams P;
      P.mode = Mode::Composite;
      P.gradient = Gradient(kind);
      P.sample_distance = 0.6 * min_spacing(g.desc);
      P.unshear = U;
      P.tf.range_lo = 0, P.tf.range_hi = 65535;
      P.tf.color = {{0, 0.9, 0.9, 0.9}, {1, 0.9, 0.9, 0.9}};
      P.tf.opacity = {{0, 0.3}, {1, 0.3}};
      P.shading.enabled = true;
      P.shading.ambient = 0.1, P.shading.diffuse = 0.9, P.shading.specular = 0;
      // Six world clip planes keep the samples two voxels inside the faces, where neither
      // gradient sees the clamp of the field (the grid-frame plane (q, m) is (U^-1 q, U^T m)
      // in the world).
      const Mat3 Ui = U.inverse();
      for (int a = 0; a < 3; ++a)
        for (int side = 0; side < 2; ++side) {
          Vec3 q = g.desc.origin, m;
          q[a] += side ? ext[a] - 2 * g.desc.spacing[a] : 2 * g.desc.spacing[a];
          m[a] = side ? -1 : 1;
          P.clip_planes.push_back({Ui * q, U.transposed_times(m)});
        }
      Reference ref(g, U, P.tf);
      const auto img = render_sim(g, cam, 32, 24, P);
      ok.push_back(psnr(img, ref.render(cam, 32, 24, P)));
      ref.grid_gradient = true;
      gain.push_back(ok.back() - psnr(img, ref.render(cam, 32, 24, P)));
      char buf[96];
      std::snprintf(buf, sizeof buf, "\n  %.1f dB (%+.1f over the grid-frame gradient), gradient %d: ", ok.back(),
                    gain.back(), kind);
      detail += buf + ("U = " + mat_str(U) + ", " + cam_str(cam));
    }
  std::printf("world gradient: PSNR %s dB; over the grid-frame gradient %s dB\n", list_db(ok).c_str(),
              list_db(gain).c_str());
  EXPECT_GE(median(ok), kRampBoundDb) << detail;
  EXPECT_GE(median(gain), kRampMarginDb) << detail;
}

// Perspective fans that diverge beyond two voxels [§3.2], sheared: big pixels and an eye
// close to the volume, so the fan's back is averaged 2^L beams into one, in the grid frame
// (the fan through U position). tests/test_sim_agreement.py's diverging_fan_case, with the
// bounds it states for the unsheared fans (FAN_BOUND_DB), on the median of the draws.
// Measured on 18 fresh draws per mode (median, lowest): composite 40.0, 22.7; mip 50.0, 33.1;
// minip 63.5, 47.2; xray 33.2, 25.0; depth_cue 34.1, 27.8; first_opaque 71.3, 20.5 dB (the
// unsheared fans' medians there: 37, 48, 60, 34, 33, 66).
TEST(SimFrameSheared, DivergingPerspectiveFansAverageBeamsSheared) {
  struct FanMode {
    const char* name;
    Mode mode;
    double bound_db;
  };
  const FanMode modes[] = {{"composite", Mode::Composite, 22.0}, {"mip", Mode::Mip, 35.0},
                           {"minip", Mode::Minip, 43.0},         {"xray", Mode::Xray, 18.0},
                           {"depth_cue", Mode::DepthCue, 18.0},  {"first_opaque", Mode::FirstOpaque, 19.0}};
  const uint64_t seed = test_seed();
  SCOPED_TRACE(seed_note(seed));
  Rng rng(seed);
  for (const auto& fm : modes) {
    std::vector<double> db;
    std::string detail;
    for (int i = 0; i < kFanDraws; ++i) {
      Counters st;
      double got = 0;
      for (int attempt = 0; attempt < 20; ++attempt) {  // a draw whose fan reaches two voxels
        Case g = smooth_volume(rng, rng.pick(36, 51), rng.pick(36, 51), rng.pick(36, 51));
        g.desc.spacing = {rng.uni(0.7, 1.4), rng.uni(0.7, 1.4), rng.uni(0.7, 1.4)};
        Mat3 U = random_shear(rng);
        if (i % 2) U = mul(U, random_rotation(rng));
        Vec3 centre;
        double r;
        world_sphere(g.desc, U, centre, r);
        const Vec3 d = random_unit(rng);
        Camera cam;
        cam.focal_point = centre;
        cam.position = centre + rng.uni(1.2, 1.5) * r * d;
        cam.view_up = std::abs(d.z) < 0.9 ? Vec3{0, 0, 1} : Vec3{1, 0, 0};
        cam.view_angle = rng.uni(70, 80);
        RenderParams P;
        P.mode = fm.mode;
        P.tf = ramp_tf(rng);
        P.sample_distance = 0.7 * min_spacing(g.desc);
        P.unshear = U;
        const int W = rng.pick(6, 8), H = rng.pick(6, 8);
        const auto img = render_sim(g, cam, W, H, P, &st);
        if (st["max_averaging_factor"] < 2) continue;
        EXPECT_LE(st["averaged_beams"], st["beams_averaged"]);
        EXPECT_LE(st["beams_averaged"], st["beams_fetched"]);
        got = psnr(img, Reference(g, U, P.tf).render(cam, W, H, P));
        detail += "\n  " + std::to_string(got) + " dB: U = " + mat_str(U) + ", " + cam_str(cam);
        break;
      }
      ASSERT_GE(st["max_averaging_factor"], 2) << fm.name << ": no draw diverged beyond two voxels";
      db.push_back(got);
    }
    const double med = median(db);
    std::printf("fan %-14s median %.1f dB (bound %.0f): %s\n", fm.name, med, fm.bound_db, list_db(db).c_str());
    EXPECT_GE(med, fm.bound_db) << fm.name << detail;
  }
}

// ---------------------------------------------------------------------------------------
// 4. The identity: every image and counter bit-identical to the engine before the unshear
// field (hashes recorded from commit f147c30, whose sim engine ignores the field).

namespace {
struct PinCase {
  const char* name;
  bool parallel;
  Mode mode;
  bool shaded;
  Gradient gradient;
  int flags;  // 1: clip plane, 2: 2D transfer function, 4: wide fan inside the volume, 8: diverging fan
};
const PinCase kPins[] = {
    {"par_composite", true, Mode::Composite, false, Gradient::N6, 0},
    {"par_composite_shaded_n6", true, Mode::Composite, true, Gradient::N6, 0},
    {"per_composite_shaded_n10", false, Mode::Composite, true, Gradient::N10, 0},
    {"per_composite_shaded_n26_clip", false, Mode::Composite, true, Gradient::N26, 1},
    {"par_mip", true, Mode::Mip, false, Gradient::N6, 0},
    {"per_minip", false, Mode::Minip, false, Gradient::N6, 0},
    {"par_xray_clip", true, Mode::Xray, false, Gradient::N6, 1},
    {"per_depth_cue", false, Mode::DepthCue, false, Gradient::N6, 0},
    {"par_first_opaque_shaded", true, Mode::FirstOpaque, true, Gradient::N10, 0},
    {"per_first_opaque", false, Mode::FirstOpaque, false, Gradient::N6, 0},
    {"par_tf2d_n26", true, Mode::Composite, false, Gradient::N26, 2},
    {"per_inside_shaded", false, Mode::Composite, true, Gradient::N6, 4},
    {"per_diverging_fan", false, Mode::Composite, false, Gradient::N6, 8},
};

uint32_t counters_crc(const Counters& c) {
  std::string s;
  for (const auto& [k, v] : c) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "=%.17g;", v);
    s += k + buf;
  }
  return crc32c(s.data(), s.size());
}

void pin_render(const PinCase& pc, uint32_t& image_crc, uint32_t& count_crc, Counters& counters) {
  Rng rng(20261222);
  const bool fan = pc.flags & 8;
  Case c = fan ? smooth_volume(rng, 40, 37, 44) : smooth_volume(rng, 21, 17, 13);
  c.desc.spacing = fan ? Vec3{1.1, 0.9, 1.0} : Vec3{0.9, 1.2, 1.05};
  c.desc.origin = fan ? Vec3{0, 0, 0} : Vec3{-3, 2, 1};
  const Vec3 centre = box_centre(c.desc);
  const double r = box_radius(c.desc);
  Camera cam;
  cam.focal_point = centre;
  cam.position = centre + 3 * r * normalize(Vec3{0.61, -0.48, 0.37});
  cam.view_up = {0, 0, 1};
  cam.parallel_projection = pc.parallel;
  cam.parallel_scale = r;
  cam.view_angle = 40;
  int W = 40, H = 32;
  if (pc.flags & 4) cam.position = centre + 0.2 * r * normalize(Vec3{0.3, 0.2, 0.1}), cam.view_angle = 110;
  if (fan) cam.position = centre + 1.3 * r * normalize(Vec3{0.5, -0.7, 0.3}), cam.view_angle = 75, W = 8, H = 7;
  RenderParams P;
  P.mode = pc.mode;
  P.tf = ramp_tf(rng);
  P.shading.enabled = pc.shaded;
  P.gradient = pc.gradient;
  P.sample_distance = 0.6 * 0.9;
  if (pc.flags & 1) P.clip_planes.push_back({centre, normalize(Vec3{0.2, -0.5, 0.8})});
  if (pc.flags & 2) {
    const int nv = 16, ng = 8;
    P.tf.table2d.resize(size_t(nv) * ng * 4);
    for (int g = 0; g < ng; ++g)
      for (int v = 0; v < nv; ++v) {
        float* t = &P.tf.table2d[(size_t(g) * nv + v) * 4];
        const float fv = float(v) / (nv - 1), fg = float(g) / (ng - 1);
        t[0] = fv, t[1] = 1 - fv, t[2] = fg, t[3] = fv > 0.2f ? 0.2f + 0.8f * fg : 0.f;
      }
    P.tf.table2d_nv = nv, P.tf.table2d_ng = ng, P.tf.gradient_max = 0.08;
  }
  const auto img = render_sim(c, cam, W, H, P, &counters);
  image_crc = crc32c(img.data(), img.size() * sizeof(float));
  counters.erase("volume_version");  // the device's, not the engine's
  count_crc = counters_crc(counters);
}
}  // namespace

TEST(SimFrame, IdentityUnshearIsBitIdenticalToTheUnshearedEngine) {
#if !defined(__x86_64__)
  GTEST_SKIP() << "hashes recorded on x86-64 (other targets may contract floating-point expressions)";
#endif
  // {image CRC-32C, counters CRC-32C} per kPins entry, recorded before RenderParams::unshear
  // reached the sim engine.
  const uint32_t expect[][2] = {
      {0x584994e9, 0x56c4083c},  // par_composite
      {0xa6b15e19, 0x81031cd6},  // par_composite_shaded_n6
      {0xf01fe018, 0x02528068},  // per_composite_shaded_n10
      {0x77639a99, 0xef99fda7},  // per_composite_shaded_n26_clip
      {0xfea8da90, 0x56c4083c},  // par_mip
      {0x2917479b, 0xfc4f3578},  // per_minip
      {0x97df8b0a, 0xbbaab3f4},  // par_xray_clip
      {0x6cbd1130, 0xfc4f3578},  // per_depth_cue
      {0x32d3ad3c, 0x81031cd6},  // par_first_opaque_shaded
      {0x4c339ae2, 0xfc4f3578},  // per_first_opaque
      {0xcace8567, 0x81031cd6},  // par_tf2d_n26
      {0x494e0d68, 0x787a3afa},  // per_inside_shaded
      {0x636467bd, 0xe32efe32},  // per_diverging_fan
  };
  static_assert(std::size(expect) == std::size(kPins));
  for (size_t i = 0; i < std::size(kPins); ++i) {
    uint32_t ic, cc;
    Counters counters;
    pin_render(kPins[i], ic, cc, counters);
    std::printf("      {0x%08x, 0x%08x},  // %s (ray_sets %g, max_averaging_factor %g)\n", ic, cc, kPins[i].name,
                counters["ray_sets"], counters["max_averaging_factor"]);
    EXPECT_EQ(ic, expect[i][0]) << kPins[i].name << ": image differs";
    EXPECT_EQ(cc, expect[i][1]) << kPins[i].name << ": counters differ";
  }
}

TEST(SimFrame, PinnedCasesCoverFansAndSeveralRaySets) {
  Counters inside, fan;
  uint32_t a, b;
  pin_render(kPins[11], a, b, inside);
  pin_render(kPins[12], a, b, fan);
  EXPECT_GT(inside["ray_sets"], 1);
  EXPECT_GE(fan["max_averaging_factor"], 2);
}

TEST(SimFrame, IdentityUnshearSetExplicitlyIsTheDefault) {
  // An identity written out entry by entry is the default (is_identity compares values).
  Rng rng(7);
  Case c = smooth_volume(rng, 14, 12, 10);
  c.desc.spacing = {1.0, 0.8, 1.3};
  const Camera cam = framing(rng, box_centre(c.desc), box_radius(c.desc), false);
  RenderParams P = params_for(kModes[1], rng, 0.8);
  Counters c0, c1;
  const auto a = render_sim(c, cam, 24, 20, P, &c0);
  P.unshear.m = {1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0};
  const auto b = render_sim(c, cam, 24, 20, P, &c1);
  EXPECT_EQ(a, b);
  EXPECT_EQ(c0, c1);
}
