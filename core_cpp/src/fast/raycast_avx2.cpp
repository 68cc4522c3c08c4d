// The fast engine's AVX2 kernel (for CPUs without AVX-512): 8 rays of an image tile
// march together, one lane each, every lane with its own sample index k, so a lane's
// samples are exactly those of the scalar kernel (t0 + k dt). Same scheme as the
// AVX-512 kernel (raycast_avx512.cpp) with what AVX2 has: lane masks are vectors,
// lanes are refilled through memory once half of them are free, and voxels come by
// 32-bit gathers (a uint16 gather reads the x pair of a cell row). Ray set-up is the
// scalar one (CameraRays and intersect_box, out of line). Compiled with AVX2/FMA
// flags only and reached after the engine checked the CPU; internal linkage and no
// std:: inline function, so no AVX2 copy of shared inline code can reach other units.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>

#include "fast/dispatch.hpp"
#include "fast/frame.hpp"

namespace cube3::fast {
namespace {

using V = __m256;
using I = __m256i;  // also lane masks: all ones or zero per lane

constexpr int kPrefetch = 8;  // samples ahead (as the AVX-512 kernel)
constexpr int kRefill = 4;    // refill once this many of the 8 lanes are free

inline V splat(float x) { return _mm256_set1_ps(x); }
inline I splati(int x) { return _mm256_set1_epi32(x); }
inline V lerp(V a, V b, V t) { return _mm256_fmadd_ps(t, _mm256_sub_ps(b, a), a); }
inline V asf(I m) { return _mm256_castsi256_ps(m); }
inline I asi(V m) { return _mm256_castps_si256(m); }
inline unsigned bits(I m) { return unsigned(_mm256_movemask_ps(asf(m))); }
inline I mand(I a, I b) { return _mm256_and_si256(a, b); }
inline I mandnot(I a, I b) { return _mm256_andnot_si256(b, a); }  // a & ~b
inline I le(V a, V b) { return asi(_mm256_cmp_ps(a, b, _CMP_LE_OQ)); }
inline I ge(V a, V b) { return asi(_mm256_cmp_ps(a, b, _CMP_GE_OQ)); }
inline I gt(V a, V b) { return asi(_mm256_cmp_ps(a, b, _CMP_GT_OQ)); }
inline I lt(V a, V b) { return asi(_mm256_cmp_ps(a, b, _CMP_LT_OQ)); }
inline V sel(V a, V b, I m) { return _mm256_blendv_ps(a, b, asf(m)); }  // m ? b : a
inline I seli(I a, I b, I m) { return _mm256_blendv_epi8(a, b, m); }
inline V absf(V a) { return _mm256_andnot_ps(splat(-0.f), a); }

// Voxel reads as in the AVX-512 kernel: `pair` gives the values at p and p + 1 (same x-row).
template <class T>
struct Loader;

template <>
struct Loader<uint16_t> {
  const int* d;
  explicit Loader(const Frame& f) : d(static_cast<const int*>(f.data)) {}
  I gather(I m, I p) const { return _mm256_mask_i32gather_epi32(_mm256_setzero_si256(), d, p, m, 2); }
  void pair(I m, I p, V& lo, V& hi) const {
    const I w = gather(m, p);
    lo = _mm256_cvtepi32_ps(mand(w, splati(0xffff)));
    hi = _mm256_cvtepi32_ps(_mm256_srli_epi32(w, 16));
  }
  V one_lo(I m, I p) const { return _mm256_cvtepi32_ps(mand(gather(m, p), splati(0xffff))); }
  // p >= 1 is guaranteed by the callers.
  V one_hi(I m, I p) const { return _mm256_cvtepi32_ps(_mm256_srli_epi32(gather(m, _mm256_sub_epi32(p, splati(1))), 16)); }
};

template <>
struct Loader<uint8_t> {
  const int* d;
  I last;  // last byte offset a 32-bit read may start at
  explicit Loader(const Frame& f)
      : d(static_cast<const int*>(f.data)), last(splati(int(int64_t(f.n[0]) * f.n[1] * f.n[2] - 4))) {}
  I read(I m, I p) const {
    const I a = _mm256_min_epi32(p, last);
    const I w = _mm256_mask_i32gather_epi32(_mm256_setzero_si256(), d, a, m, 1);
    return _mm256_srlv_epi32(w, _mm256_slli_epi32(_mm256_sub_epi32(p, a), 3));
  }
  void pair(I m, I p, V& lo, V& hi) const {
    const I w = read(m, p);
    lo = _mm256_cvtepi32_ps(mand(w, splati(0xff)));
    hi = _mm256_cvtepi32_ps(mand(_mm256_srli_epi32(w, 8), splati(0xff)));
  }
  V one_lo(I m, I p) const { return _mm256_cvtepi32_ps(mand(read(m, p), splati(0xff))); }
  V one_hi(I m, I p) const { return one_lo(m, p); }
};

template <>
struct Loader<float> {
  const float* d;
  explicit Loader(const Frame& f) : d(static_cast<const float*>(f.data)) {}
  V one_lo(I m, I p) const { return _mm256_mask_i32gather_ps(_mm256_setzero_ps(), d, p, asf(m), 4); }
  V one_hi(I m, I p) const { return one_lo(m, p); }
  void pair(I m, I p, V& lo, V& hi) const {
    lo = one_lo(m, p);
    hi = _mm256_mask_i32gather_ps(_mm256_setzero_ps(), d + 1, p, asf(m), 4);
  }
};

template <class T, Mode MODE, bool SHADE>
struct Packet {
  const Frame& f;
  Loader<T> ld;
  explicit Packet(const Frame& fr) : f(fr), ld(fr) {}

  V gatherf(const float* t, I idx, I m) const { return _mm256_mask_i32gather_ps(_mm256_setzero_ps(), t, idx, asf(m), 4); }

  // Central differences of the tri-linear field at +-1 voxel, positions clamped to the
  // box (the AVX-512 kernel's formula, per-neighbour reads).
  void gradient(I m, I ix, I iy, I iz, V fx, V fy, V fz, const V c[2][2][2], V G[3]) const {
    const I nx1 = splati(f.n[0] - 1), ny1 = splati(f.n[1] - 1), nz1 = splati(f.n[2] - 1);
    const I py = splati(int(f.pitch[1])), pz = splati(int(f.pitch[2]));
    const I zero = _mm256_setzero_si256(), one = splati(1), two = splati(2);
    const I xm = _mm256_max_epi32(_mm256_sub_epi32(ix, one), zero);
    const I xp = _mm256_min_epi32(_mm256_add_epi32(ix, two), nx1);
    const I y[4] = {_mm256_max_epi32(_mm256_sub_epi32(iy, one), zero), iy, _mm256_min_epi32(_mm256_add_epi32(iy, one), ny1),
                    _mm256_min_epi32(_mm256_add_epi32(iy, two), ny1)};
    const I z[4] = {_mm256_max_epi32(_mm256_sub_epi32(iz, one), zero), iz, _mm256_min_epi32(_mm256_add_epi32(iz, one), nz1),
                    _mm256_min_epi32(_mm256_add_epi32(iz, two), nz1)};
    I yo[4], zo[4];
    for (int j = 0; j < 4; ++j) yo[j] = _mm256_mullo_epi32(y[j], py), zo[j] = _mm256_mullo_epi32(z[j], pz);
    const V onef = splat(1.f);
    const V wx[2] = {_mm256_sub_ps(onef, fx), fx}, wy[2] = {_mm256_sub_ps(onef, fy), fy}, wz[2] = {_mm256_sub_ps(onef, fz), fz};
    V gx = _mm256_setzero_ps(), gy = gx, gz = gx;
    for (int b = 0; b < 2; ++b)
      for (int cc = 0; cc < 2; ++cc) {
        const I row = _mm256_add_epi32(yo[1 + b], zo[1 + cc]);
        const V vm = ld.one_lo(m, _mm256_add_epi32(row, xm));
        const V vp = ld.one_hi(m, _mm256_add_epi32(row, xp));
        const V d = _mm256_sub_ps(lerp(c[cc][b][1], vp, fx), lerp(vm, c[cc][b][0], fx));
        gx = _mm256_fmadd_ps(_mm256_mul_ps(wy[b], wz[cc]), d, gx);
      }
    for (int cc = 0; cc < 2; ++cc) {
      V m0, m1, p0, p1;
      ld.pair(m, _mm256_add_epi32(_mm256_add_epi32(yo[0], zo[1 + cc]), ix), m0, m1);
      ld.pair(m, _mm256_add_epi32(_mm256_add_epi32(yo[3], zo[1 + cc]), ix), p0, p1);
      const V vm[2] = {m0, m1}, vp[2] = {p0, p1};
      for (int a = 0; a < 2; ++a) {
        const V d = _mm256_sub_ps(lerp(c[cc][1][a], vp[a], fy), lerp(vm[a], c[cc][0][a], fy));
        gy = _mm256_fmadd_ps(_mm256_mul_ps(wx[a], wz[cc]), d, gy);
      }
    }
    for (int b = 0; b < 2; ++b) {
      V m0, m1, p0, p1;
      ld.pair(m, _mm256_add_epi32(_mm256_add_epi32(yo[1 + b], zo[0]), ix), m0, m1);
      ld.pair(m, _mm256_add_epi32(_mm256_add_epi32(yo[1 + b], zo[3]), ix), p0, p1);
      const V vm[2] = {m0, m1}, vp[2] = {p0, p1};
      for (int a = 0; a < 2; ++a) {
        const V d = _mm256_sub_ps(lerp(c[1][b][a], vp[a], fz), lerp(vm[a], c[0][b][a], fz));
        gz = _mm256_fmadd_ps(_mm256_mul_ps(wx[a], wy[b]), d, gz);
      }
    }
    G[0] = gx, G[1] = gy, G[2] = gz;
  }

  void shade(I m, I ix, I iy, I iz, V fx, V fy, V fz, const V c[2][2][2], V rgb[3]) const {
    V G[3];
    gradient(m, ix, iy, iz, fx, fy, fz, c, G);
    const V wx = _mm256_mul_ps(G[0], splat(float(f.inv_spacing.x)));
    const V wy = _mm256_mul_ps(G[1], splat(float(f.inv_spacing.y)));
    const V wz = _mm256_mul_ps(G[2], splat(float(f.inv_spacing.z)));
    const V m2 = _mm256_fmadd_ps(wx, wx, _mm256_fmadd_ps(wy, wy, _mm256_mul_ps(wz, wz)));
    const I nz = mand(m, gt(m2, _mm256_setzero_ps()));
    const V dotv = _mm256_fmadd_ps(wx, splat(f.view_dir[0]),
                                   _mm256_fmadd_ps(wy, splat(f.view_dir[1]), _mm256_mul_ps(wz, splat(f.view_dir[2]))));
    // Lanes with |G| = 0 divide 0 by 1 (only the ambient term remains).
    const V den = sel(splat(1.f), _mm256_sqrt_ps(m2), nz);
    V nl = _mm256_and_ps(_mm256_div_ps(absf(dotv), den), asf(nz));
    nl = _mm256_min_ps(nl, splat(1.f));
    const V x = _mm256_mul_ps(nl, splat(float(kSpecLut)));
    const I s = _mm256_min_epi32(_mm256_cvttps_epi32(x), splati(kSpecLut - 1));
    const V s0 = gatherf(f.spec.data(), s, nz), s1 = gatherf(f.spec.data() + 1, s, nz);
    const V spec = _mm256_and_ps(lerp(s0, s1, _mm256_sub_ps(x, _mm256_cvtepi32_ps(s))), asf(nz));
    const V k = _mm256_fmadd_ps(splat(f.kd), nl, splat(f.ka)), sp = _mm256_mul_ps(splat(f.ks), spec);
    for (int ch = 0; ch < 3; ++ch)
      rgb[ch] = _mm256_min_ps(_mm256_max_ps(_mm256_fmadd_ps(rgb[ch], k, sp), _mm256_setzero_ps()), splat(1.f));
  }

  static constexpr int kMaxRays = 16 * 16;

  double tile(int r0, int r1, int c0, int c1, float* rgba) const {
    // The tile's rays that meet the box, as a queue (scalar set-up: conventions' box test).
    alignas(32) float q_g0[3][kMaxRays], q_dg[3][kMaxRays];
    alignas(32) int q_k[kMaxRays], q_pix[kMaxRays];
    int n = 0;
    for (int r = r0; r < r1; ++r) {
      __builtin_memset(rgba + (size_t(r) * f.width + c0) * 4, 0, sizeof(float) * 4 * size_t(c1 - c0));
      for (int c = c0; c < c1; ++c) {
        const Ray ray = f.rays->ray(double(r), double(c));
        double t0, t1;
        if (!intersect_box(ray, f.box_lo, f.box_hi, t0, t1, f.tol)) continue;
        t0 = t0 > 0.0 ? t0 : 0.0;
        if (t1 < t0) continue;
        const double kf = __builtin_floor((t1 - t0) / f.dt + 1e-9);
        q_k[n] = int(kf < 1e9 ? kf : 1e9);
        q_pix[n] = r * f.width + c;
        for (int a = 0; a < 3; ++a) {
          q_g0[a][n] = float((ray.origin[a] + t0 * ray.dir[a] - f.origin[a]) * f.inv_spacing[a]);
          q_dg[a][n] = float(ray.dir[a] * f.dt * f.inv_spacing[a]);
        }
        ++n;
      }
    }

    const V zero = _mm256_setzero_ps(), onef = splat(1.f), inf = splat(__builtin_inff());
    const I izero = _mm256_setzero_si256(), ones = _mm256_cmpeq_epi32(izero, izero);
    const float best0 = MODE == Mode::Mip ? -1.f : 2.f;
    V GMAX[3];
    I CMAX[3];
    for (int a = 0; a < 3; ++a) GMAX[a] = splat(f.gmax[a]), CMAX[a] = splati(f.cmax[a]);
    const I nbx = splati(f.nb[0]), nby = splati(f.nb[1]), ncbx = splati(f.ncb[0]), ncby = splati(f.ncb[1]);
    const I py = splati(int(f.pitch[1])), pz = splati(int(f.pitch[2]));
    const I sy = splati(int(f.stride[1])), sz = splati(int(f.stride[2]));
    const V lo = splat(f.lo), inv = splat(f.inv);
    const bool has_clip = !f.clip.empty();
    const bool check_bricks = f.any_skip || MODE == Mode::Mip || MODE == Mode::Minip;

    // Lane state, in memory for the refill (scalar, per lane) and in registers for the march.
    alignas(32) float s_g0[3][8], s_dg[3][8], s_idg[3][8], s_c[3][8], s_a[8], s_best[8];
    alignas(32) int s_k[8], s_kk[8], s_pix[8], s_any[8];
    for (int l = 0; l < 8; ++l) {
      for (int a = 0; a < 3; ++a) s_g0[a][l] = 0.f, s_dg[a][l] = 1.f, s_idg[a][l] = 1.f, s_c[a][l] = 0.f;
      s_a[l] = 0.f, s_best[l] = best0, s_k[l] = -1, s_kk[l] = 0, s_pix[l] = 0, s_any[l] = 0;
    }
    V G0[3], DG[3], IDG[3], C[3], A, best;
    I K, k, pix, any;
    auto load = [&] {
      for (int a = 0; a < 3; ++a)
        G0[a] = _mm256_load_ps(s_g0[a]), DG[a] = _mm256_load_ps(s_dg[a]), IDG[a] = _mm256_load_ps(s_idg[a]),
        C[a] = _mm256_load_ps(s_c[a]);
      A = _mm256_load_ps(s_a), best = _mm256_load_ps(s_best);
      K = _mm256_load_si256(reinterpret_cast<const I*>(s_k));
      k = _mm256_load_si256(reinterpret_cast<const I*>(s_kk));
      pix = _mm256_load_si256(reinterpret_cast<const I*>(s_pix));
      any = _mm256_load_si256(reinterpret_cast<const I*>(s_any));
    };
    auto store = [&] {
      for (int a = 0; a < 3; ++a)
        _mm256_store_ps(s_g0[a], G0[a]), _mm256_store_ps(s_dg[a], DG[a]), _mm256_store_ps(s_idg[a], IDG[a]),
        _mm256_store_ps(s_c[a], C[a]);
      _mm256_store_ps(s_a, A), _mm256_store_ps(s_best, best);
      _mm256_store_si256(reinterpret_cast<I*>(s_k), K);
      _mm256_store_si256(reinterpret_cast<I*>(s_kk), k);
      _mm256_store_si256(reinterpret_cast<I*>(s_pix), pix);
      _mm256_store_si256(reinterpret_cast<I*>(s_any), any);
    };
    // Writes the pixels of the lanes in `done` (state in memory).
    auto write = [&](unsigned done) {
      for (unsigned m = done; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        float* o = rgba + size_t(s_pix[l]) * 4;
        if constexpr (MODE == Mode::Mip || MODE == Mode::Minip) {
          if (!s_any[l]) continue;
          const auto col = f.tf->eval_color(s_best[l]);
          const double a = f.tf->eval_opacity(s_best[l]);
          o[0] = float(col[0] * a), o[1] = float(col[1] * a), o[2] = float(col[2] * a), o[3] = float(a);
        } else {
          for (int ch = 0; ch < 3; ++ch) o[ch] = s_c[ch][l] < 1.f ? s_c[ch][l] : 1.f;
          o[3] = s_a[l] < 1.f ? s_a[l] : 1.f;
        }
      }
    };
    load();
    I live = izero;
    unsigned pending = 0;  // lanes whose ray ended and whose pixel is not written yet
    int next = 0;
    double ns = 0;
    for (;;) {
      const unsigned free = ~bits(live) & 0xffu;
      if (next < n && __builtin_popcount(free) >= kRefill) {
        store();
        write(pending);
        pending = 0;
        for (unsigned m = free; m; m &= m - 1) {
          const int l = __builtin_ctz(m);
          if (next >= n) {  // nothing left to queue: the lane stays dead
            s_k[l] = -1, s_kk[l] = 0;
            continue;
          }
          for (int a = 0; a < 3; ++a) {
            s_g0[a][l] = q_g0[a][next], s_dg[a][l] = q_dg[a][next], s_c[a][l] = 0.f;
            const float ad = s_dg[a][l] < 0 ? -s_dg[a][l] : s_dg[a][l];
            s_idg[a][l] = 1.f / ad;
          }
          s_k[l] = q_k[next], s_kk[l] = 0, s_pix[l] = q_pix[next];
          s_a[l] = 0.f, s_best[l] = best0, s_any[l] = 0;
          ++next;
        }
        load();
        live = _mm256_cmpgt_epi32(_mm256_add_epi32(K, splati(1)), k);  // k <= K
      }
      if (!bits(live)) {
        store();
        write(pending);
        break;
      }
      const V kf = _mm256_cvtepi32_ps(k);
      V gu[3], g[3], fr[3];
      I ii[3];
      for (int a = 0; a < 3; ++a) {
        gu[a] = _mm256_fmadd_ps(kf, DG[a], G0[a]);
        g[a] = _mm256_min_ps(_mm256_max_ps(gu[a], zero), GMAX[a]);
        ii[a] = _mm256_min_epi32(_mm256_cvttps_epi32(g[a]), CMAX[a]);
        fr[a] = _mm256_sub_ps(g[a], _mm256_cvtepi32_ps(ii[a]));
      }
      I sk = izero, step = splati(1);
      if (check_bricks) {
        const I bx = _mm256_srai_epi32(ii[0], kBrickShift), by = _mm256_srai_epi32(ii[1], kBrickShift),
                bz = _mm256_srai_epi32(ii[2], kBrickShift);
        const I b = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(bz, nby), by), nbx), bx);
        if constexpr (MODE == Mode::Mip) {
          sk = mand(live, le(gatherf(f.umax.data(), b, live), best));
        } else if constexpr (MODE == Mode::Minip) {
          sk = mand(live, ge(gatherf(f.umin.data(), b, live), best));
        } else {
          const I s = _mm256_mask_i32gather_epi32(izero, reinterpret_cast<const int*>(f.skip.data()), b, live, 1);
          sk = mandnot(live, _mm256_cmpeq_epi32(mand(s, splati(0xff)), izero));
        }
        if (bits(sk)) {
          // Lanes whose coarse brick is skipped too leave the coarse brick.
          const int cs = kBrickShift + kCoarseShift;
          const I cb = _mm256_add_epi32(
              _mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(_mm256_srai_epi32(ii[2], cs), ncby),
                                                  _mm256_srai_epi32(ii[1], cs)),
                                 ncbx),
              _mm256_srai_epi32(ii[0], cs));
          I sk2;
          if constexpr (MODE == Mode::Mip) {
            sk2 = mand(sk, le(gatherf(f.umax2.data(), cb, sk), best));
          } else if constexpr (MODE == Mode::Minip) {
            sk2 = mand(sk, ge(gatherf(f.umin2.data(), cb, sk), best));
          } else {
            const I s2 = _mm256_mask_i32gather_epi32(izero, reinterpret_cast<const int*>(f.skip2.data()), cb, sk, 1);
            sk2 = mandnot(sk, _mm256_cmpeq_epi32(mand(s2, splati(0xff)), izero));
          }
          const I sh = seli(splati(kBrickShift), splati(cs), sk2);
          const V size = sel(splat(float(kBrick)), splat(float(1 << cs)), sk2);
          // Steps to the first sample outside the (coarse) brick (as the scalar kernel's exit_steps).
          V s = inf;
          for (int a = 0; a < 3; ++a) {
            const V b0 = _mm256_cvtepi32_ps(_mm256_sllv_epi32(_mm256_srav_epi32(ii[a], sh), sh));
            const V up = _mm256_mul_ps(_mm256_sub_ps(_mm256_add_ps(b0, size), g[a]), IDG[a]);
            const V dn = _mm256_mul_ps(_mm256_sub_ps(g[a], b0), IDG[a]);
            s = sel(s, _mm256_min_ps(s, up), gt(DG[a], zero));
            s = sel(s, _mm256_min_ps(s, dn), lt(DG[a], zero));
          }
          s = _mm256_sub_ps(_mm256_min_ps(s, splat(1e9f)), splat(1e-3f));
          const I st = _mm256_add_epi32(_mm256_cvttps_epi32(_mm256_floor_ps(s)), splati(1));
          step = seli(step, _mm256_max_epi32(st, splati(1)), sk);
        }
      }
      I sample = mandnot(live, sk);
      k = _mm256_add_epi32(k, mand(step, live));
      if (const unsigned sm = bits(sample)) {
        {  // prefetch the cell kPrefetch samples ahead, lane by lane
          const V kp = _mm256_min_ps(_mm256_add_ps(kf, splat(float(kPrefetch))), _mm256_cvtepi32_ps(K));
          I base = izero;
          for (int a = 0; a < 3; ++a) {
            const V ga = _mm256_min_ps(_mm256_max_ps(_mm256_fmadd_ps(kp, DG[a], G0[a]), zero), GMAX[a]);
            const I ia = _mm256_min_epi32(_mm256_cvttps_epi32(ga), CMAX[a]);
            base = _mm256_add_epi32(base, a == 0 ? ia : _mm256_mullo_epi32(ia, a == 1 ? py : pz));
          }
          alignas(32) int idx[8];
          _mm256_store_si256(reinterpret_cast<I*>(idx), base);
          const uintptr_t d = reinterpret_cast<uintptr_t>(f.data);
          const intptr_t esz = sizeof(T), oy = intptr_t(f.stride[1]) * esz, oz = intptr_t(f.stride[2]) * esz;
          auto pf = [](uintptr_t a) { _mm_prefetch(reinterpret_cast<const char*>(a), _MM_HINT_T0); };
          for (unsigned mm = sm; mm; mm &= mm - 1) {
            const uintptr_t q = d + uintptr_t(intptr_t(idx[__builtin_ctz(mm)]) * esz);
            pf(q), pf(q + oy), pf(q + oz), pf(q + oy + oz);
            if constexpr (SHADE) {  // the gradient's rows at y - 1, y + 2 (z0, z1) and z - 1, z + 2 (y0, y1)
              pf(q - oy), pf(q - oy + oz), pf(q + 2 * oy), pf(q + 2 * oy + oz);
              pf(q - oz), pf(q - oz + oy), pf(q + 2 * oz), pf(q + 2 * oz + oy);
            }
          }
        }
        for (const auto& cp : f.clip) {
          const V dv = _mm256_fmadd_ps(gu[0], splat(float(cp.normal.x)),
                                       _mm256_fmadd_ps(gu[1], splat(float(cp.normal.y)),
                                                       _mm256_fmadd_ps(gu[2], splat(float(cp.normal.z)),
                                                                       splat(float(cp.origin.x)))));
          sample = mand(sample, ge(dv, zero));
        }
        (void)has_clip;
      }
      I done = izero;
      if (const unsigned sm = bits(sample)) {
        ns += __builtin_popcount(sm);
        const I base = _mm256_add_epi32(_mm256_add_epi32(ii[0], _mm256_mullo_epi32(ii[1], py)), _mm256_mullo_epi32(ii[2], pz));
        V c[2][2][2];  // [z][y][x]
        ld.pair(sample, base, c[0][0][0], c[0][0][1]);
        ld.pair(sample, _mm256_add_epi32(base, sy), c[0][1][0], c[0][1][1]);
        ld.pair(sample, _mm256_add_epi32(base, sz), c[1][0][0], c[1][0][1]);
        ld.pair(sample, _mm256_add_epi32(base, _mm256_add_epi32(sy, sz)), c[1][1][0], c[1][1][1]);
        const V c00 = lerp(c[0][0][0], c[0][0][1], fr[0]), c10 = lerp(c[0][1][0], c[0][1][1], fr[0]);
        const V c01 = lerp(c[1][0][0], c[1][0][1], fr[0]), c11 = lerp(c[1][1][0], c[1][1][1], fr[0]);
        const V v = lerp(lerp(c00, c10, fr[1]), lerp(c01, c11, fr[1]), fr[2]);
        const V u = _mm256_min_ps(_mm256_max_ps(_mm256_mul_ps(_mm256_sub_ps(v, lo), inv), zero), onef);
        if constexpr (MODE == Mode::Mip) {
          any = _mm256_or_si256(any, sample);
          best = sel(best, _mm256_max_ps(best, u), sample);
          done = mand(sample, ge(best, onef));
        } else if constexpr (MODE == Mode::Minip) {
          any = _mm256_or_si256(any, sample);
          best = sel(best, _mm256_min_ps(best, u), sample);
          done = mand(sample, le(best, zero));
        } else {
          const V x = _mm256_mul_ps(u, splat(float(kLut)));
          const I li = _mm256_min_epi32(_mm256_cvttps_epi32(x), splati(kLut - 1));
          const V a0 = gatherf(f.lut_alpha.data(), li, sample), a1 = gatherf(f.lut_alpha.data() + 1, li, sample);
          const V alpha = lerp(a0, a1, _mm256_sub_ps(x, _mm256_cvtepi32_ps(li)));
          const I am = mand(sample, gt(alpha, zero));
          if (bits(am)) {
            const I ni = _mm256_cvtps_epi32(x);  // nearest entry (round to nearest even)
            const I q = _mm256_mask_i32gather_epi32(izero, reinterpret_cast<const int*>(f.lut_rgb10.data()), ni, am, 4);
            const I m10 = splati(1023);
            const V sc = splat(1.f / 1023.f);
            V rgb[3] = {_mm256_mul_ps(_mm256_cvtepi32_ps(mand(q, m10)), sc),
                        _mm256_mul_ps(_mm256_cvtepi32_ps(mand(_mm256_srli_epi32(q, 10), m10)), sc),
                        _mm256_mul_ps(_mm256_cvtepi32_ps(mand(_mm256_srli_epi32(q, 20), m10)), sc)};
            if constexpr (SHADE) shade(am, ii[0], ii[1], ii[2], fr[0], fr[1], fr[2], c, rgb);
            if constexpr (MODE == Mode::Composite) {
              const V wt = _mm256_and_ps(_mm256_mul_ps(_mm256_sub_ps(onef, A), alpha), asf(am));
              for (int ch = 0; ch < 3; ++ch) C[ch] = _mm256_fmadd_ps(wt, rgb[ch], C[ch]);
              A = _mm256_add_ps(A, wt);
              done = mand(am, ge(A, splat(kOpaque)));
            } else {  // x-ray
              const V wa = _mm256_and_ps(alpha, asf(am));
              for (int ch = 0; ch < 3; ++ch) C[ch] = _mm256_fmadd_ps(wa, rgb[ch], C[ch]);
              A = _mm256_add_ps(A, wa);
              done = mand(mand(am, ge(A, onef)),
                          mand(ge(C[0], onef), mand(ge(C[1], onef), ge(C[2], onef))));
            }
          }
        }
      }
      (void)ones;
      const I still = mandnot(mand(live, _mm256_cmpgt_epi32(_mm256_add_epi32(K, splati(1)), k)), done);
      pending |= bits(mandnot(live, still));
      live = still;
    }
    return ns;
  }
};

}  // namespace

double render_tile_avx2(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  return dispatch<PacketTile<Packet>::template Of>(f, r0, r1, c0, c1, rgba);
}

}  // namespace cube3::fast
