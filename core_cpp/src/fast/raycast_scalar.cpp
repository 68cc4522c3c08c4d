// The fast engine's portable kernels: one ray at a time in float, in grid space,
// with LUT classification, early ray termination and min-max brick skipping. A sheared
// volume's rays and gradients are mapped between the world and the grid frame (Frame::sheared).
// Samples stay exactly at t0 + k dt (docs/conventions.md): a skip jumps k to the
// first sample past the brick, so skipped samples are ones that cannot change the pixel.
#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

#include "fast/dispatch.hpp"
#include "fast/frame.hpp"

namespace cube3::fast {
namespace {

// BR: a sort-last brick frame (Frame::bounded): positions in the grid of f.ref, samples
// kept in [rlo, rhi), k cut to this volume's box, double accumulation, composite stopping
// early only at opacity 1 - 2^-23.
template <class T, Mode M, bool SHADE, bool BR>
struct Caster {
  using Acc = std::conditional_t<BR, double, float>;

  const Frame& f;
  const T* data;

  explicit Caster(const Frame& fr) : f(fr), data(static_cast<const T*>(fr.data)) {}

  // Tri-linear raw value at clamped grid point g; i / fr are its cell and fractions.
  float trilinear(const float g[3], int i[3], float fr[3]) const {
    for (int a = 0; a < 3; ++a) {
      i[a] = std::min(int(g[a]), f.cmax[a]);
      fr[a] = g[a] - float(i[a]);
    }
    const T* p = data + i[0] * f.pitch[0] + i[1] * f.pitch[1] + i[2] * f.pitch[2];
    const int64_t sx = f.stride[0], sy = f.stride[1], sz = f.stride[2];
    const float c000 = float(p[0]), c100 = float(p[sx]), c010 = float(p[sy]), c110 = float(p[sx + sy]);
    const float c001 = float(p[sz]), c101 = float(p[sx + sz]), c011 = float(p[sy + sz]), c111 = float(p[sx + sy + sz]);
    const float c00 = c000 + fr[0] * (c100 - c000), c10 = c010 + fr[0] * (c110 - c010);
    const float c01 = c001 + fr[0] * (c101 - c001), c11 = c011 + fr[0] * (c111 - c011);
    const float c0 = c00 + fr[1] * (c10 - c00), c1 = c01 + fr[1] * (c11 - c01);
    return c0 + fr[2] * (c1 - c0);
  }
  float value_at(float gx, float gy, float gz) const {
    float g[3] = {std::clamp(gx, 0.f, f.gmax[0]), std::clamp(gy, 0.f, f.gmax[1]), std::clamp(gz, 0.f, f.gmax[2])};
    int i[3];
    float fr[3];
    return trilinear(g, i, fr);
  }

  // Central differences of the tri-linear field at +-1 voxel (conventions.md, Shading),
  // in grid units. Away from the faces this is the tri-linear interpolation of the
  // voxels' central differences, read from the 32 voxels around the cell.
  void gradient(const float g[3], const int i[3], const float fr[3], float G[3]) const {
    const bool interior = i[0] >= 1 && i[0] + 3 <= f.n[0] && i[1] >= 1 && i[1] + 3 <= f.n[1] && i[2] >= 1 &&
                          i[2] + 3 <= f.n[2];
    if (!interior) {
      // g +- 1, rounded in f.ref's grid for bricks (g + goff is exact), so that every brick
      // reads the same points; the - goff is exact again.
      auto at = [&](int a, float s) { return BR ? ((g[a] + f.goff[a]) + s) - f.goff[a] : g[a] + s; };
      G[0] = value_at(at(0, 1), g[1], g[2]) - value_at(at(0, -1), g[1], g[2]);
      G[1] = value_at(g[0], at(1, 1), g[2]) - value_at(g[0], at(1, -1), g[2]);
      G[2] = value_at(g[0], g[1], at(2, 1)) - value_at(g[0], g[1], at(2, -1));
      return;
    }
    const T* p = data + i[0] * f.pitch[0] + i[1] * f.pitch[1] + i[2] * f.pitch[2];
    const int64_t px = f.pitch[0], py = f.pitch[1], pz = f.pitch[2];
    auto V = [&](int dx, int dy, int dz) { return float(p[dx * px + dy * py + dz * pz]); };
    auto diff = [](float m1, float v0, float v1, float v2, float t) {
      return (v1 + t * (v2 - v1)) - (m1 + t * (v0 - m1));
    };
    const float wx[2] = {1 - fr[0], fr[0]}, wy[2] = {1 - fr[1], fr[1]}, wz[2] = {1 - fr[2], fr[2]};
    float gx = 0, gy = 0, gz = 0;
    for (int b = 0; b < 2; ++b)
      for (int c = 0; c < 2; ++c) {
        gx += wy[b] * wz[c] * diff(V(-1, b, c), V(0, b, c), V(1, b, c), V(2, b, c), fr[0]);
        gy += wx[b] * wz[c] * diff(V(b, -1, c), V(b, 0, c), V(b, 1, c), V(b, 2, c), fr[1]);
        gz += wx[b] * wy[c] * diff(V(b, c, -1), V(b, c, 0), V(b, c, 1), V(b, c, 2), fr[2]);
      }
    G[0] = gx, G[1] = gy, G[2] = gz;
  }

  void shade(const float g[3], const int i[3], const float fr[3], float rgb[3]) const {
    float G[3];
    gradient(g, i, fr, G);
    float wx = G[0] * float(f.inv_spacing.x), wy = G[1] * float(f.inv_spacing.y), wz = G[2] * float(f.inv_spacing.z);
    if (f.sheared) {  // the grid-frame gradient to the world's: U^T g
      const float* m = f.unshear_t;
      const float x = m[0] * wx + m[1] * wy + m[2] * wz, y = m[3] * wx + m[4] * wy + m[5] * wz;
      wz = m[6] * wx + m[7] * wy + m[8] * wz, wx = x, wy = y;
    }
    const float m2 = wx * wx + wy * wy + wz * wz;
    float diff = 0, spec = 0;
    if (m2 > 0) {
      const float nl = std::min(1.f,
                                std::abs(wx * f.view_dir[0] + wy * f.view_dir[1] + wz * f.view_dir[2]) / std::sqrt(m2));
      diff = nl;
      const float x = nl * kSpecLut;
      const int s = std::min(int(x), kSpecLut - 1);
      spec = f.spec[s] + (x - float(s)) * (f.spec[s + 1] - f.spec[s]);
    }
    const float k = f.ka + f.kd * diff, sp = f.ks * spec;
    for (int c = 0; c < 3; ++c) rgb[c] = std::clamp(rgb[c] * k + sp, 0.f, 1.f);
  }

  bool clipped(const float g[3]) const {
    for (const auto& cp : f.clip)
      if (float(cp.normal.x) * g[0] + float(cp.normal.y) * g[1] + float(cp.normal.z) * g[2] + float(cp.origin.x) < 0.f)
        return true;
    return false;
  }

  // Steps from sample position g (cell i) to the first sample outside its brick.
  static long exit_steps(const float g[3], const int i[3], const float dg[3], const float idg[3]) {
    float s = std::numeric_limits<float>::infinity();
    for (int a = 0; a < 3; ++a) {
      const float b0 = float((i[a] >> kBrickShift) << kBrickShift);
      if (dg[a] > 0) s = std::min(s, (b0 + float(kBrick) - g[a]) * idg[a]);
      else if (dg[a] < 0) s = std::min(s, (g[a] - b0) * idg[a]);
    }
    // Rounding may leave us one step short (the brick is then tested again), never past.
    return std::max(1L, long(std::floor(std::min(s, 1e9f) - 1e-3f)) + 1);
  }

  // One ray; writes premultiplied RGBA; returns the samples taken.
  long ray(const Ray& ray, float* out) const {
    out[0] = out[1] = out[2] = out[3] = 0.f;
    double t0, t1;
    if (!intersect_box(ray, f.box_lo, f.box_hi, t0, t1, f.tol)) return 0;
    t0 = std::max(t0, 0.0);
    if (t1 < t0) return 0;
    const long K = long(std::floor((t1 - t0) / f.dt + 1e-9));
    long k = 0, kend = K;
    if constexpr (BR) {
      // Only samples in this volume's box can be owned (the region lies inside it); one
      // step of margin each way, ownership is decided per sample below.
      double s0, s1;
      if (!intersect_box(ray, f.vol_lo, f.vol_hi, s0, s1, f.tol)) return 0;
      k = std::max(0L, long(std::floor((s0 - t0) / f.dt)) - 1);
      kend = std::min(K, long(std::ceil((s1 - t0) / f.dt)) + 1);
    }
    float g0[3], dg[3], idg[3];
    for (int a = 0; a < 3; ++a) {
      g0[a] = float((ray.origin[a] + t0 * ray.dir[a] - f.ref[a]) * f.inv_spacing[a]);
      dg[a] = float(ray.dir[a] * f.dt * f.inv_spacing[a]);
      idg[a] = dg[a] != 0 ? 1.f / std::abs(dg[a]) : 0.f;
    }
    const bool has_clip = !f.clip.empty();
    Acc C[3] = {0, 0, 0}, A = 0;
    float best = M == Mode::Mip ? -1.f : 2.f;
    bool any = false;
    long ns = 0;
    while (k <= kend) {
      const float kf = float(k);
      float gu[3], gw[3], g[3], fr[3];
      int i[3];
      for (int a = 0; a < 3; ++a) {
        gw[a] = g0[a] + kf * dg[a];              // grid of f.ref: the same in every brick
        gu[a] = BR ? gw[a] - f.goff[a] : gw[a];  // exact: owned samples have gw >= goff
        g[a] = std::clamp(gu[a], 0.f, f.gmax[a]);
        i[a] = std::min(int(g[a]), f.cmax[a]);
      }
      const size_t b = (size_t(i[2] >> kBrickShift) * size_t(f.nb[1]) + size_t(i[1] >> kBrickShift)) * size_t(f.nb[0]) +
                       size_t(i[0] >> kBrickShift);
      bool skip;
      if constexpr (M == Mode::Mip) skip = f.umax[b] <= best;
      else if constexpr (M == Mode::Minip) skip = f.umin[b] >= best;
      else skip = f.skip[b];
      if (skip) {
        k += exit_steps(g, i, dg, idg);
        continue;
      }
      const long kk = k++;
      if constexpr (BR) {
        if (!(gw[0] >= f.rlo[0] && gw[0] < f.rhi[0] && gw[1] >= f.rlo[1] && gw[1] < f.rhi[1] && gw[2] >= f.rlo[2] &&
              gw[2] < f.rhi[2]))
          continue;
      }
      if (has_clip && clipped(gw)) continue;
      ++ns;
      const float v = trilinear(g, i, fr);
      const float u = std::clamp((v - f.lo) * f.inv, 0.f, 1.f);
      if constexpr (M == Mode::Mip || M == Mode::Minip) {
        any = true;
        if (M == Mode::Mip ? u > best : u < best) best = u;
        if (M == Mode::Mip ? best >= 1.f : best <= 0.f) break;
        continue;
      } else if constexpr (M == Mode::FirstOpaque) {
        const double a = f.tf->eval_opacity(u);
        if (a >= f.opaque_threshold) {
          const auto c = f.tf->eval_color(u);
          float rgb[3] = {float(c[0]), float(c[1]), float(c[2])};
          if constexpr (SHADE) shade(g, i, fr, rgb);
          C[0] = rgb[0], C[1] = rgb[1], C[2] = rgb[2], A = 1;
          break;
        }
      } else {
        const float x = u * kLut;
        const int li = std::min(int(x), kLut - 1);
        const float w = x - float(li);
        const float* e = &f.lut[size_t(li) * 4];
        const float alpha = e[3] + w * (e[7] - e[3]);
        if (alpha <= 0.f) continue;
        float rgb[3] = {e[0] + w * (e[4] - e[0]), e[1] + w * (e[5] - e[1]), e[2] + w * (e[6] - e[2])};
        if constexpr (M == Mode::Composite) {
          if constexpr (SHADE) shade(g, i, fr, rgb);
          const Acc wt = (1 - A) * alpha;
          C[0] += wt * rgb[0], C[1] += wt * rgb[1], C[2] += wt * rgb[2];
          A += wt;
          // Bricks stop only where the rest changes a channel by < 2^-23 (N bricks then
          // equal one brick within 1e-6); whole frames at kOpaque (frame.hpp).
          if (A >= (BR ? 1.0 - 0x1p-23 : kOpaque)) break;
        } else {
          const Acc wt = M == Mode::Xray ? alpha : alpha * std::exp2(float(kk) * f.depth_log2);
          C[0] += wt * rgb[0], C[1] += wt * rgb[1], C[2] += wt * rgb[2];
          A += wt;
          // All clamp to 1 (the sums only grow; for a brick the bricks' sum clamps to 1 as well).
          if (A >= 1 && C[0] >= 1 && C[1] >= 1 && C[2] >= 1) break;
        }
      }
    }
    if constexpr (M == Mode::Mip || M == Mode::Minip) {
      if (!any) return ns;
      if (BR && f.extremum_out) {
        out[0] = out[1] = out[2] = best;
        out[3] = 1.f;
        return ns;
      }
      const auto c = f.tf->eval_color(best);
      const double a = f.tf->eval_opacity(best);
      C[0] = float(c[0] * a), C[1] = float(c[1] * a), C[2] = float(c[2] * a), A = float(a);
    }
    for (int c = 0; c < 3; ++c) out[c] = float(std::min<Acc>(C[c], 1));
    out[3] = float(std::min<Acc>(A, 1));
    return ns;
  }
};

template <class T, Mode M, bool SHADE>
struct ScalarTile {
  static double run(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
    return f.bounded ? cast<true>(f, r0, r1, c0, c1, rgba) : cast<false>(f, r0, r1, c0, c1, rgba);
  }
  template <bool BR>
  static double cast(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
    Caster<T, M, SHADE, BR> caster(f);
    double ns = 0;
    for (int r = r0; r < r1; ++r)
      for (int c = c0; c < c1; ++c) {
        Ray ray = f.rays->ray(double(r), double(c));
        if (f.sheared) ray = {f.unshear * ray.origin, f.unshear * ray.dir};  // into the grid frame
        ns += double(caster.ray(ray, rgba + (size_t(r) * f.width + c) * 4));
      }
    return ns;
  }
};

}  // namespace

double render_tile_scalar(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  return dispatch<ScalarTile>(f, r0, r1, c0, c1, rgba);
}

}  // namespace cube3::fast
