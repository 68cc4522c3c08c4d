// The exact caster: a direct multi-threaded double-precision ray caster that
// follows docs/conventions.md sample for sample (the C++ twin of cube3/reference.py).
// It was the first `fast` engine; the optimised engine (fast_engine.cpp) keeps it as
// the path for what its float kernels do not cover (2D transfer functions). A sheared
// volume (RenderParams::unshear U): samples are placed, owned and read in the grid frame on the
// mapped ray (U o) + t (U d), clip planes are tested at the world point o + t d, and a gradient
// found in the grid frame is the world gradient U^T g.
#include "fast/exact_caster.hpp"

#include <algorithm>
#include <cmath>

#include "cube3/camera.hpp"
#include "cube3/engine.hpp"
#include "cube3/thread_pool.hpp"

namespace cube3 {
namespace {

struct Field {
  const VolumeData& v;
  double lo, inv;  // linear map of raw values to u (unclamped)
  Vec3 origin, inv_spacing;
  int n[3];

  double raw(int x, int y, int z) const { return v.at(x, y, z); }
  // Tri-linear value of (v - lo) / (hi - lo) at point p of the grid frame (the world frame
  // unless sheared), clamped to the box.
  double sample(const Vec3& p) const {
    double g[3];
    int i0[3];
    double f[3];
    for (int a = 0; a < 3; ++a) {
      g[a] = (p[a] - origin[a]) * inv_spacing[a];
      g[a] = std::clamp(g[a], 0.0, double(n[a] - 1));
      i0[a] = std::min(int(std::floor(g[a])), std::max(0, n[a] - 2));
      f[a] = g[a] - i0[a];
    }
    const int x1 = std::min(i0[0] + 1, n[0] - 1), y1 = std::min(i0[1] + 1, n[1] - 1),
              z1 = std::min(i0[2] + 1, n[2] - 1);
    const double c000 = raw(i0[0], i0[1], i0[2]), c100 = raw(x1, i0[1], i0[2]);
    const double c010 = raw(i0[0], y1, i0[2]), c110 = raw(x1, y1, i0[2]);
    const double c001 = raw(i0[0], i0[1], z1), c101 = raw(x1, i0[1], z1);
    const double c011 = raw(i0[0], y1, z1), c111 = raw(x1, y1, z1);
    const double c00 = c000 + f[0] * (c100 - c000), c10 = c010 + f[0] * (c110 - c010);
    const double c01 = c001 + f[0] * (c101 - c001), c11 = c011 + f[0] * (c111 - c011);
    const double c0 = c00 + f[1] * (c10 - c00), c1 = c01 + f[1] * (c11 - c01);
    return (c0 + f[2] * (c1 - c0) - lo) * inv;
  }
  Vec3 gradient(const Vec3& p, const Vec3& spacing) const {
    Vec3 g;
    for (int a = 0; a < 3; ++a) {
      Vec3 e{0, 0, 0};
      e[a] = spacing[a];
      g[a] = (sample(p + e) - sample(p - e)) / (2.0 * spacing[a]);
    }
    return g;
  }
};

class ExactCaster {
 public:
  explicit ExactCaster(ThreadPool& pool) : pool_(pool) {}

  void render(const VolumeData& vol, const RenderRequest& req, float* rgba, Counters& counters) {
    const auto& d = vol.desc;
    const auto& P = req.params;
    const auto& tf = P.tf;
    const double dt = P.sample_distance > 0 ? P.sample_distance : std::min({d.spacing.x, d.spacing.y, d.spacing.z});
    Field field{vol,
                tf.range_lo,
                1.0 / (tf.range_hi - tf.range_lo),
                d.origin,
                {1.0 / d.spacing.x, 1.0 / d.spacing.y, 1.0 / d.spacing.z},
                {d.nx, d.ny, d.nz}};
    // The box that places the samples: this volume's, or for a brick the whole volume's.
    const Vec3 lo = P.lattice ? P.lattice_lo : d.origin;
    const Vec3 hi = P.lattice ? P.lattice_hi
                              : Vec3{d.origin.x + d.spacing.x * (d.nx - 1), d.origin.y + d.spacing.y * (d.ny - 1),
                                     d.origin.z + d.spacing.z * (d.nz - 1)};
    const bool bounded = P.is_brick_request();
    auto owned = [&](const Vec3& p) {
      for (int a = 0; a < 3; ++a)
        if (!(p[a] >= P.region_lo[a] && p[a] < P.region_hi[a])) return false;
      return true;
    };
    CameraRays rays(req.camera, req.width, req.height);
    const Vec3 L = -1.0 * rays.direction();
    const Mat3& U = P.unshear;
    const bool sheared = !U.is_identity();
    // The world gradient at grid-frame point q: central differences in the grid frame, U^T g.
    auto gradient = [&](const Vec3& q) {
      const Vec3 g = field.gradient(q, d.spacing);
      return sheared ? U.transposed_times(g) : g;
    };
    const bool use2d = !tf.table2d.empty();
    const bool shade = P.shading.enabled && (P.mode == Mode::Composite || P.mode == Mode::FirstOpaque);
    std::vector<double> samples_per_row(req.height, 0.0);

    auto classify = [&](const Vec3& p, double u, double rgb[3], double& a) {
      if (use2d) {
        const Vec3 g = gradient(p);
        const auto o = tf.eval_table2d(u, norm(g) / tf.gradient_max);
        rgb[0] = o[0], rgb[1] = o[1], rgb[2] = o[2], a = o[3];
      } else {
        auto c = tf.eval_color(u);
        rgb[0] = c[0], rgb[1] = c[1], rgb[2] = c[2];
        a = tf.eval_opacity(u);
      }
    };
    auto shade_rgb = [&](const Vec3& p, double rgb[3]) {
      const Vec3 g = gradient(p);
      const double gm = norm(g);
      double diff = 0, spec = 0;
      if (gm > 0) {
        const double nl = std::abs(dot(-1.0 / gm * g, L));
        diff = nl;
        spec = std::pow(nl, P.shading.specular_power);
      }
      for (int c = 0; c < 3; ++c)
        rgb[c] = std::clamp(rgb[c] * (P.shading.ambient + P.shading.diffuse * diff) + P.shading.specular * spec, 0.0,
                            1.0);
    };

    pool_.parallel_for(size_t(req.height), 1, [&](size_t r0, size_t r1, int) {
      for (size_t row = r0; row < r1; ++row) {
        double nsamples = 0;
        for (int col = 0; col < req.width; ++col) {
          float* out = rgba + (row * size_t(req.width) + col) * 4;
          out[0] = out[1] = out[2] = out[3] = 0.f;
          const Ray world = rays.ray(double(row), double(col));
          const Ray ray = sheared ? Ray{U * world.origin, U * world.dir} : world;  // in the grid frame
          double t0, t1;
          if (!intersect_box(ray, lo, hi, t0, t1, 1e-6 * d.spacing)) continue;
          t0 = std::max(t0, 0.0);
          if (t1 < t0) continue;
          const long K = long(std::floor((t1 - t0) / dt + 1e-9));
          double C[3] = {0, 0, 0}, A = 0, best = -1, found = 0;
          bool any = false;
          for (long k = 0; k <= K; ++k) {
            const Vec3 p = ray.origin + (t0 + k * dt) * ray.dir;  // grid frame
            const Vec3 pw = sheared ? world.origin + (t0 + k * dt) * world.dir : p;
            bool clipped = false;
            for (const auto& cp : P.clip_planes)
              if (dot(cp.normal, pw - cp.origin) < 0) {
                clipped = true;
                break;
              }
            if (clipped || (bounded && !owned(p))) continue;
            ++nsamples;
            const double u = std::clamp(field.sample(p), 0.0, 1.0);
            if (P.mode == Mode::Mip || P.mode == Mode::Minip) {
              if (!any || (P.mode == Mode::Mip ? u > best : u < best)) best = u;
              any = true;
              continue;
            }
            double rgb[3], a;
            classify(p, u, rgb, a);
            if (P.mode == Mode::FirstOpaque) {
              if (a >= P.opaque_threshold) {
                if (shade) shade_rgb(p, rgb);
                C[0] = rgb[0], C[1] = rgb[1], C[2] = rgb[2], A = 1.0;
                found = 1;
                break;
              }
              continue;
            }
            const double alpha = 1.0 - std::pow(1.0 - a, dt);
            if (P.mode == Mode::Composite) {
              if (shade) shade_rgb(p, rgb);
              const double w = (1.0 - A) * alpha;
              for (int c = 0; c < 3; ++c) C[c] += w * rgb[c];
              A += w;
            } else {  // weighted sums
              const double w = P.mode == Mode::Xray ? 1.0 : std::pow(P.depth_cue_weight, k * dt);
              for (int c = 0; c < 3; ++c) C[c] += w * alpha * rgb[c];
              A += w * alpha;
            }
          }
          if (P.mode == Mode::Mip || P.mode == Mode::Minip) {
            if (!any) continue;
            if (P.output_extremum) {
              out[0] = out[1] = out[2] = float(best);
              out[3] = 1.f;
              continue;
            }
            auto c = tf.eval_color(best);
            const double a = tf.eval_opacity(best);
            C[0] = c[0] * a, C[1] = c[1] * a, C[2] = c[2] * a, A = a;
          }
          (void)found;
          for (int c = 0; c < 3; ++c) out[c] = float(std::min(C[c], 1.0));
          out[3] = float(std::min(A, 1.0));
        }
        samples_per_row[row] = nsamples;
      }
    });
    double total = 0;
    for (double s : samples_per_row) total += s;
    counters["samples"] = total;
    counters["rays"] = double(req.width) * req.height;
  }

 private:
  ThreadPool& pool_;
};

}  // namespace

void render_exact(ThreadPool& pool, const VolumeData& volume, const RenderRequest& request, float* rgba,
                  Counters& counters) {
  ExactCaster(pool).render(volume, request, rgba, counters);
}

}  // namespace cube3
