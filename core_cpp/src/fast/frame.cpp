// Per-frame setup of the fast engine: grid-space volume description, LUTs and the
// brick classification for this transfer function (fast/frame.hpp).
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

#include "fast/frame.hpp"

namespace cube3::fast {
namespace {

// Exact max of the piecewise-linear opacity over [u0, u1] (end points and break points).
double max_opacity(const TransferFunction& tf, double u0, double u1) {
  double m = std::max(tf.eval_opacity(u0), tf.eval_opacity(u1));
  for (const auto& p : tf.opacity)
    if (p[0] > u0 && p[0] < u1) m = std::max(m, p[1]);
  return m;
}

// Frame::premarch for MIP (mip) or MinIP by default: on where fewer than half the bricks can be skipped
// from a ray's first sample on, i.e. hold nothing but the volume's extreme value (a sparse volume
// skips its empty space with or without a pre-march, which would only add a second traversal).
int premarch_auto(const std::vector<float>& umin, const std::vector<float>& umax, bool mip) {
  if (umax.empty()) return 1;
  const float lo = *std::min_element(umin.begin(), umin.end()), hi = *std::max_element(umax.begin(), umax.end());
  size_t flat = 0;  // bricks of the extreme value only
  for (size_t b = 0; b < umax.size(); ++b) flat += mip ? umax[b] <= lo : umin[b] >= hi;
  return 2 * flat < umax.size() ? kPremarch : 1;
}

// Frame::premarch: CUBE3_FAST_PREMARCH = on | off, else the default (auto).
int premarch_choice(int automatic) {
  const char* e = std::getenv("CUBE3_FAST_PREMARCH");
  const std::string how = e ? e : "auto";
  if (how == "on") return kPremarch;
  if (how == "off") return 1;
  if (how != "auto" && !how.empty())
    throw std::invalid_argument("CUBE3_FAST_PREMARCH = '" + how + "' (expected auto, on or off)");
  return automatic;
}

// CUBE3_FAST_ADAPTIVE = auto | on | off, else the default (auto): Frame::smooth, all_smooth and
// adaptive (docs/fast_engine.md, "Fewer samples: the double step").
enum class Adaptive { Off, Auto, On };
Adaptive adaptive_choice() {
  const char* e = std::getenv("CUBE3_FAST_ADAPTIVE");
  const std::string how = e ? e : "auto";
  if (how == "on") return Adaptive::On;
  if (how == "off") return Adaptive::Off;
  if (how == "auto" || how.empty()) return Adaptive::Auto;
  throw std::invalid_argument("CUBE3_FAST_ADAPTIVE = '" + how + "' (expected auto, on or off)");
}

// fn(b) for every brick b < n, over the pool's threads when there is one (each b writes only its
// own entries).
template <class Fn>
void for_bricks(size_t n, ThreadPool* pool, const Fn& fn) {
  if (!pool) {
    for (size_t b = 0; b < n; ++b) fn(b);
    return;
  }
  pool->parallel_for(n, 4096, [&](size_t a, size_t e, int) {
    for (size_t b = a; b < e; ++b) fn(b);
  });
}

// Ranges of the SIMD kernels' classification (Frame::lut_argb: step-corrected opacity, 10-bit
// colour) over runs of table entries, as a sparse table: level j, entry i covers [i, i + 2^j).
struct LutRanges {
  struct R {
    float amin, amax, cmin[3], cmax[3];
  };
  std::vector<std::vector<R>> lv;
  explicit LutRanges(const std::vector<uint64_t>& argb) {
    const int n = int(argb.size());
    lv.emplace_back(size_t(n));
    for (int i = 0; i < n; ++i) {
      R& r = lv[0][i];
      const uint32_t a = uint32_t(argb[i]), q = uint32_t(argb[i] >> 32);
      std::memcpy(&r.amin, &a, 4);
      r.amax = r.amin;
      for (int c = 0; c < 3; ++c) r.cmin[c] = r.cmax[c] = float((q >> (10 * c)) & 1023u) / 1023.f;
    }
    build();
  }
  // Of the slopes of Frame::lut (r, g, b, a per entry) per unit u: entry i holds the slope from
  // entry i to i + 1.
  explicit LutRanges(const std::vector<float>& lut) {
    const int n = int(lut.size() / 4) - 1;
    lv.emplace_back(size_t(n));
    for (int i = 0; i < n; ++i) {
      const float* e = &lut[size_t(i) * 4];
      R& r = lv[0][i];
      r.amin = r.amax = (e[7] - e[3]) * float(kLut);
      for (int c = 0; c < 3; ++c) r.cmin[c] = r.cmax[c] = (e[4 + c] - e[c]) * float(kLut);
    }
    build();
  }
  void build() {
    const int n = int(lv[0].size());
    for (int j = 1; (1 << j) <= n; ++j) {
      const auto& prev = lv.back();
      std::vector<R> cur(size_t(n - (1 << j) + 1));
      for (size_t i = 0; i < cur.size(); ++i) cur[i] = join(prev[i], prev[i + (size_t(1) << (j - 1))]);
      lv.push_back(std::move(cur));
    }
  }
  static R join(const R& x, const R& y) {
    R r;
    r.amin = std::min(x.amin, y.amin), r.amax = std::max(x.amax, y.amax);
    for (int c = 0; c < 3; ++c) r.cmin[c] = std::min(x.cmin[c], y.cmin[c]), r.cmax[c] = std::max(x.cmax[c], y.cmax[c]);
    return r;
  }
  R over(int i0, int i1) const {  // entries [i0, i1]
    const int j = 31 - __builtin_clz(unsigned(i1 - i0 + 1));
    return join(lv[j][i0], lv[j][i1 - (1 << j) + 1]);
  }
};

// Frame::smooth for composite. Bit 0 where the error of a double step (one sample at the
// midpoint of samples k and k + 1, with the opacity of two steps) is estimated at most kDoubleStep
// times the two steps' opacity a2 = a (2 - a), for any a the brick's values classify to, so a ray
// moves by about kDoubleStep per channel at most (the sum of T a2 along it is at most 1). Over one
// step (s voxels at most along an axis) u changes by at most d1 = D1 s and bends by at most
// d2 = D2 s^2 (the brick's BrickGrid::d1, d2 in u). With the table's opacity A(u) and colour C(u)
// (slopes at most La, Lc in magnitude over the brick's range, and varying by Ja, Jc: the kinks of
// a piecewise linear function), the pair's samples differ from the midpoint's as
//   a0 + a1 - 2 a_m <= ea = La d2 / 4 + Ja d1 / 2,
//   c0 + c1 - 2 c_m <= ec = Lc d2 / 4 + Jc d1 / 2,
// and the pair's colour, a0 c0 + (1 - a0) a1 c1, differs from a2 c_m by at most about
//   C ea + a ec + a^2 Lc d1 / 2 + La Lc d1^2 / 4,
// its transmittance (1 - a0) (1 - a1) from (1 - a_m)^2 by about ea (the terms of a Taylor
// expansion in the half-step changes; second order where the pair's data and table are linear).
// Bit 1 where moreover the brick and its 26 neighbours hold a single value (shading: the
// gradient is 0 there). all_smooth: every brick has the mode's bit (so none is skipped).
constexpr double kCrossings = 4;  // a ray crossing a kink's level this often stays within kDoubleStep
void build_smooth(Frame& f, const BrickGrid& bricks, double lo, double inv, double step_voxels, ThreadPool* pool) {
  const size_t nbk = bricks.size();
  f.smooth.assign(nbk + 4, 0);
  f.any_smooth = false;
  const LutRanges lr(f.lut_argb), slope(f.lut);
  for_bricks(nbk, pool, [&](size_t b) {
    if (f.skip[b]) return;
    if (bricks.vmin[b] == bricks.vmax[b]) {  // every sample there classifies the same
      f.smooth[b] = 1;
      return;
    }
    const double u0 = std::clamp((double(bricks.vmin[b]) - lo) * inv, 0.0, 1.0);
    const double u1 = std::clamp((double(bricks.vmax[b]) - lo) * inv, 0.0, 1.0);
    const int i0 = int(std::max(u0 * kLut - 0.01, 0.0)), i1 = std::min(int(u1 * kLut + 0.01) + 1, kLut);
    const LutRanges::R r = lr.over(i0, i1),
                       g = slope.over(std::min(i0, kLut - 1), std::max(std::min(i1, kLut) - 1, i0));
    const double d1 = std::abs(inv) * bricks.d1[b] * step_voxels,
                 d2 = std::abs(inv) * bricks.d2[b] * step_voxels * step_voxels;
    const double la = std::max(std::abs(g.amin), std::abs(g.amax)), ka = (g.amax - g.amin) * d1 / 2;
    const double a2 = double(r.amin) * (2.0 - r.amin), amax = r.amax, bound = kDoubleStep * a2;
    bool ok = r.amin > 0 && la * d2 / 4 <= bound && ka <= kDoubleStep / kCrossings;
    for (int c = 0; ok && c < 3; ++c) {
      const double lc = std::max(std::abs(g.cmin[c]), std::abs(g.cmax[c]));
      const double kc = (g.cmax[c] - g.cmin[c]) * d1 / 2;
      ok = r.cmax[c] * la * d2 / 4 + amax * lc * d2 / 4 + amax * amax * lc * d1 / 2 + la * lc * d1 * d1 / 4 <= bound &&
           r.cmax[c] * ka + amax * kc <= kDoubleStep / kCrossings;
    }
    f.smooth[b] = ok;
  });
  for (int bz = 0; bz < f.nb[2]; ++bz)
    for (int by = 0; by < f.nb[1]; ++by)
      for (int bx = 0; bx < f.nb[0]; ++bx) {
        const size_t b = (size_t(bz) * f.nb[1] + by) * f.nb[0] + bx;
        const float v = bricks.vmin[b];
        bool flat = f.smooth[b] && bricks.vmax[b] == v;
        for (int z = std::max(bz - 1, 0); flat && z <= std::min(bz + 1, f.nb[2] - 1); ++z)
          for (int y = std::max(by - 1, 0); flat && y <= std::min(by + 1, f.nb[1] - 1); ++y)
            for (int x = std::max(bx - 1, 0); flat && x <= std::min(bx + 1, f.nb[0] - 1); ++x) {
              const size_t n = (size_t(z) * f.nb[1] + y) * f.nb[0] + x;
              flat = bricks.vmin[n] == v && bricks.vmax[n] == v;
            }
        f.smooth[b] |= uint8_t(flat ? 2 : 0);
      }
  f.all_smooth = true;
  const uint8_t bit = f.shade ? 2 : 1;
  for (size_t b = 0; b < nbk && f.all_smooth; ++b) f.all_smooth = f.smooth[b] & bit;  // skipped: 0
  // Dilated: a brick keeps a bit when its 26 neighbours have it too (skipped bricks have none), so
  // that a lane may decide on a double step from where it was a pass earlier.
  // Separably: the AND over 3 neighbours along x, then y, then z.
  std::vector<uint8_t> tmp(nbk);
  const size_t step[3] = {1, size_t(f.nb[0]), size_t(f.nb[0]) * f.nb[1]};
  for (int a = 0; a < 3; ++a) {
    std::copy(f.smooth.begin(), f.smooth.begin() + nbk, tmp.begin());
    const size_t sa = step[a], n = size_t(f.nb[a]), outer = nbk / (sa * n);
    for (size_t o = 0; o < outer; ++o)
      for (size_t i = 0; i < n; ++i)
        for (size_t r = 0; r < sa; ++r) {
          const size_t b = (o * n + i) * sa + r;
          uint8_t m = tmp[b];
          if (i > 0) m &= tmp[b - sa];
          if (i + 1 < n) m &= tmp[b + sa];
          f.smooth[b] = m;
        }
  }
  size_t live = 0, with = 0;
  for (size_t b = 0; b < nbk; ++b) live += !f.skip[b], with += (f.smooth[b] & bit) != 0;
  f.any_smooth = with > 0;
  f.smooth_share = live ? double(with) / double(live) : 0.0;
}

// How the frame takes double steps: every lane with no table read (Frame::double_all) where every
// brick qualifies, else lane by lane (Frame::adaptive) where some do (auto: at least half of the
// bricks not skipped; the table reads cost more than the samples saved on fewer: sparse 512^3
// composite, 1 brick in 7296, was 10 % slower lane by lane).
// Lane by lane, a double step is decided a pass ahead (march-inl.h), within 3 steps of a dilated
// brick: at most 8/3 voxels a step.
constexpr double kAutoShare = 0.5;
void choose_double_steps(Frame& f, Adaptive how, bool allowed, double step_voxels) {
  f.double_all = allowed && f.all_smooth && f.clip.empty();  // all_smooth: no brick is skipped
  f.adaptive = allowed && !f.double_all && f.any_smooth && 3 * step_voxels <= kBrick &&
               (how == Adaptive::On || f.smooth_share >= kAutoShare);
}

// The classification LUTs and the specular table, unless the last frame's were built from the
// same function, sample distance and specular power.
void build_tables(Frame& f, const TransferFunction& tf, double specular_power) {
  Frame::LutKey key{tf.color, tf.opacity, f.dt, specular_power};
  if (f.lut_key_valid && f.lut_key == key) return;
  f.lut_key_valid = false;
  f.lut.assign(size_t(kLut + 1) * 4, 0.f);
  for (int i = 0; i <= kLut; ++i) {
    const double u = double(i) / kLut;
    const auto c = tf.eval_color(u);
    const double a = tf.eval_opacity(u);
    float* e = &f.lut[size_t(i) * 4];
    e[0] = float(c[0]), e[1] = float(c[1]), e[2] = float(c[2]);
    e[3] = float(1.0 - std::pow(1.0 - a, f.dt));
  }

  f.lut_argb.assign(kLut + 1, 0u);
  for (int i = 0; i <= kLut; ++i) {
    const float* e = &f.lut[size_t(i) * 4];
    uint32_t q[3], a;
    for (int c = 0; c < 3; ++c) q[c] = uint32_t(std::lround(std::clamp(e[c], 0.f, 1.f) * 1023.f));
    std::memcpy(&a, &e[3], 4);
    f.lut_argb[i] = uint64_t(a) | uint64_t(q[0] | q[1] << 10 | q[2] << 20) << 32;
  }

  f.spec.assign(kSpecLut + 1, 0.f);
  for (int i = 0; i <= kSpecLut; ++i) f.spec[i] = float(std::pow(double(i) / kSpecLut, specular_power));
  f.lut_key = std::move(key);
  f.lut_key_valid = true;
}

}  // namespace

void setup_frame(Frame& f, const VolumeData& v, const RenderRequest& req, const CameraRays& rays,
                 const BrickGrid& bricks, ThreadPool* pool) {
  const auto& d = v.desc;
  const auto& P = req.params;
  const auto& tf = P.tf;
  f.data = v.data();
  f.dtype = d.dtype;
  f.n[0] = d.nx, f.n[1] = d.ny, f.n[2] = d.nz;
  f.pitch[0] = 1, f.pitch[1] = d.nx, f.pitch[2] = int64_t(d.nx) * d.ny;
  for (int a = 0; a < 3; ++a) {
    f.gmax[a] = float(f.n[a] - 1);
    f.cmax[a] = std::max(f.n[a] - 2, 0);
    f.stride[a] = f.n[a] > 1 ? f.pitch[a] : 0;
  }
  f.lo = float(tf.range_lo);
  f.inv = float(1.0 / (tf.range_hi - tf.range_lo));
  f.origin = d.origin, f.spacing = d.spacing;
  f.inv_spacing = {1.0 / d.spacing.x, 1.0 / d.spacing.y, 1.0 / d.spacing.z};

  f.rays = &rays;
  f.cam_pos = req.camera.position;
  f.cam_d = rays.direction(), f.cam_r = rays.right(), f.cam_u = rays.up();
  f.aspect = double(req.width) / double(req.height);
  f.tan_half = std::tan(req.camera.view_angle * M_PI / 360.0);
  f.parallel_scale = req.camera.parallel_scale;
  f.parallel = req.camera.parallel_projection;
  f.width = req.width, f.height = req.height;
  f.box_lo = d.origin;
  f.box_hi = {d.origin.x + d.spacing.x * (d.nx - 1), d.origin.y + d.spacing.y * (d.ny - 1),
              d.origin.z + d.spacing.z * (d.nz - 1)};
  f.tol = 1e-6 * d.spacing;
  f.sheared = !P.unshear.is_identity();
  f.unshear = P.unshear;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) f.unshear_t[3 * r + c] = float(P.unshear.m[3 * c + r]);
  f.vol_lo = f.box_lo, f.vol_hi = f.box_hi;
  f.ref = d.origin;
  f.bounded = P.is_brick_request();
  f.extremum_out = P.output_extremum;
  for (int a = 0; a < 3; ++a) f.goff[a] = 0.f, f.rlo[a] = -HUGE_VALF, f.rhi[a] = HUGE_VALF;
  if (f.bounded) {
    if (P.lattice) {
      f.box_lo = P.lattice_lo, f.box_hi = P.lattice_hi;
      // Whole voxels from the lattice origin to this volume's origin: positions are then
      // computed from the lattice origin, identically in every brick.
      bool integral = true;
      double off[3];
      for (int a = 0; a < 3; ++a) {
        const double o = (d.origin[a] - P.lattice_lo[a]) / d.spacing[a];
        off[a] = std::round(o);
        integral &= std::abs(o - off[a]) <= 1e-6 * std::max(1.0, std::abs(o)) && std::abs(off[a]) < 1 << 22;
      }
      if (integral) {
        f.ref = P.lattice_lo;
        for (int a = 0; a < 3; ++a) f.goff[a] = float(off[a]);
      }
    }
    for (int a = 0; a < 3; ++a) {
      f.rlo[a] = float((P.region_lo[a] - f.ref[a]) / d.spacing[a]);
      f.rhi[a] = float((P.region_hi[a] - f.ref[a]) / d.spacing[a]);
    }
  }
  f.dt = P.sample_distance > 0 ? P.sample_distance : std::min({d.spacing.x, d.spacing.y, d.spacing.z});
  f.mode = P.mode;
  f.shade = P.shading.enabled && (P.mode == Mode::Composite || P.mode == Mode::FirstOpaque);
  // Clip planes in grid space: n . (ref + s g - o) = (n s) . g + n . (ref - o). Sheared, the
  // world plane (o, n) is first the grid-frame plane (U o, U^-T n): n . (U^-1 q - o) =
  // (U^-T n) . (q - U o) at grid-frame point q = U p.
  f.clip.clear();
  const Mat3 to_world = f.sheared ? P.unshear.inverse() : Mat3{};
  for (const auto& world : P.clip_planes) {
    ClipPlane cp = world;
    if (f.sheared) cp.origin = P.unshear * world.origin, cp.normal = to_world.transposed_times(world.normal);
    ClipPlane g;
    g.normal = {cp.normal.x * d.spacing.x, cp.normal.y * d.spacing.y, cp.normal.z * d.spacing.z};
    g.origin = {dot(cp.normal, f.ref - cp.origin), 0, 0};  // origin.x holds the offset (grid of f.ref)
    f.clip.push_back(g);
  }
  f.tf = &tf;
  f.opaque_threshold = float(P.opaque_threshold);
  f.depth_log2 = float(std::log2(P.depth_cue_weight) * f.dt);

  f.ka = float(P.shading.ambient), f.kd = float(P.shading.diffuse), f.ks = float(P.shading.specular);
  build_tables(f, tf, P.shading.specular_power);
  const Vec3 dir = rays.direction();
  f.view_dir[0] = float(dir.x), f.view_dir[1] = float(dir.y), f.view_dir[2] = float(dir.z);

  // Brick classification for this transfer function and mode (kept from the last frame when
  // it was for the same volume state, mode and opacity function).
  Frame::BrickKey key;
  key.volume_id = v.volume_id, key.version = v.version, key.mode = P.mode;
  key.opaque_threshold = P.opaque_threshold, key.range_lo = tf.range_lo, key.range_hi = tf.range_hi;
  key.opacity = tf.opacity;
  const char* skip_env = std::getenv("CUBE3_FAST_SKIP");  // off: tests compare skipping with none
  key.no_skip = skip_env && std::string(skip_env) == "off";
  const Adaptive adaptive = adaptive_choice();
  key.adaptive = adaptive != Adaptive::Off && P.mode == Mode::Composite && !f.bounded;
  const double step_voxels = f.dt * std::max({f.inv_spacing[0], f.inv_spacing[1], f.inv_spacing[2]});
  if (key.adaptive) key.dt = f.dt, key.color = tf.color, key.shade = f.shade, key.step_voxels = step_voxels;
  const bool extrema = P.mode == Mode::Mip || P.mode == Mode::Minip;
  if (f.brick_key_valid && f.brick_key == key && f.nb[0] == bricks.nb[0] && f.nb[1] == bricks.nb[1] &&
      f.nb[2] == bricks.nb[2]) {
    f.premarch = extrema ? premarch_choice(f.premarch_auto) : 1;
    choose_double_steps(f, adaptive, key.adaptive, step_voxels);
    return;
  }
  f.brick_key_valid = false;
  for (int a = 0; a < 3; ++a) f.nb[a] = bricks.nb[a];
  const size_t nbk = bricks.size();
  f.skip.assign(nbk + 4, 0);
  f.any_skip = false;
  f.umax.assign(extrema ? nbk : 0, 0.f);
  f.umin.assign(extrema ? nbk : 0, 0.f);
  const double lo = tf.range_lo, inv = 1.0 / (tf.range_hi - tf.range_lo);
  for_bricks(nbk, pool, [&](size_t b) {
    const double u0 = std::clamp((double(bricks.vmin[b]) - lo) * inv, 0.0, 1.0);
    const double u1 = std::clamp((double(bricks.vmax[b]) - lo) * inv, 0.0, 1.0);
    if (extrema) {
      f.umin[b] = key.no_skip ? -1.f : float(u0), f.umax[b] = key.no_skip ? 2.f : float(u1);
      return;
    }
    // The LUT interpolates between the entries around u, so look one cell further each way.
    const double amax = max_opacity(tf, std::max(0.0, u0 - 1.0 / kLut), std::min(1.0, u1 + 1.0 / kLut));
    f.skip[b] = !key.no_skip && (P.mode == Mode::FirstOpaque ? amax < P.opaque_threshold : amax <= 0.0);
  });
  for (size_t b = 0; b < nbk && !f.any_skip; ++b) f.any_skip = f.skip[b] != 0;
  f.smooth.clear();
  f.any_smooth = f.all_smooth = false;
  if (key.adaptive) build_smooth(f, bricks, lo, inv, step_voxels, pool);
  f.premarch_auto = extrema ? premarch_auto(f.umin, f.umax, P.mode == Mode::Mip) : 1;
  f.premarch = extrema ? premarch_choice(f.premarch_auto) : 1;
  // Coarse bricks: skipped when all their bricks are; extrema over their bricks.
  for (int a = 0; a < 3; ++a) f.ncb[a] = (f.nb[a] + (1 << kCoarseShift) - 1) >> kCoarseShift;
  const size_t ncbk = size_t(f.ncb[0]) * f.ncb[1] * f.ncb[2];
  f.skip2.assign(ncbk + 4, 1);
  f.skip2.back() = f.skip2[ncbk + 2] = f.skip2[ncbk + 1] = f.skip2[ncbk] = 0;
  f.umax2.assign(extrema ? ncbk : 0, -1.f);
  f.umin2.assign(extrema ? ncbk : 0, 2.f);
  for (int bz = 0; bz < f.nb[2]; ++bz)
    for (int by = 0; by < f.nb[1]; ++by)
      for (int bx = 0; bx < f.nb[0]; ++bx) {
        const size_t b = (size_t(bz) * f.nb[1] + by) * f.nb[0] + bx;
        const size_t c = (size_t(bz >> kCoarseShift) * f.ncb[1] + (by >> kCoarseShift)) * f.ncb[0] +
                         (bx >> kCoarseShift);
        if (extrema) {
          f.umax2[c] = std::max(f.umax2[c], f.umax[b]);
          f.umin2[c] = std::min(f.umin2[c], f.umin[b]);
        } else if (!f.skip[b]) {
          f.skip2[c] = 0;
        }
      }
  choose_double_steps(f, adaptive, key.adaptive, step_voxels);
  f.brick_key = std::move(key);
  f.brick_key_valid = true;
}

bool simd_covers(const Frame& f) {
  const int64_t voxels = int64_t(f.n[0]) * f.n[1] * f.n[2];
  const bool mode_ok = f.mode == Mode::Composite || f.mode == Mode::Mip || f.mode == Mode::Minip ||
                       f.mode == Mode::Xray;
  // 32-bit lane offsets (in elements), x pairs need nx >= 2, uint8 reads 4 bytes. Sort-last
  // brick frames (lattice, region, extremum output) too, in these modes.
  return mode_ok && f.n[0] >= 2 && voxels >= 4 && voxels < (int64_t(1) << 31) - 8;
}

}  // namespace cube3::fast
