// The fast engine's AVX2 kernel (for CPUs without AVX-512): 8 rays of an image tile
// march together, one lane each, every lane with its own sample index k, so a lane's
// samples are exactly those of the scalar kernel (t0 + k dt). Same scheme as the
// AVX-512 kernel (raycast_avx512.cpp) with what AVX2 has: lane masks are vectors,
// lanes are refilled through memory once half of them are free, and voxels and table
// entries come by scalar loads inserted into the vectors, not gathers (AVX2 CPUs are
// mostly AMD Zen 1-3 today, whose gathers cost 39 uops per ymm; see words32). A uint16
// load reads the x pair of a cell row, the colour table gives alpha pair and colour in one
// 128-bit read. Ray set-up is the scalar one (CameraRays and intersect_box, out of line). Compiled with AVX2/FMA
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

// Reads of one value per lane, lane offsets idx[0..7] (elements of S bytes from p), by scalar
// loads inserted into the vector: on AMD Zen 3 a ymm gather is 39 uops with a reciprocal
// throughput of 8 cycles, these are about 2 uops per lane (vpinsrd with a memory operand).
// Every caller's offsets are clamped into its table or the volume, so all 8 lanes read
// (no masks): a dead lane reads a valid element and its value is never used.
template <int S, class E>
inline E at(const void* p, const int* idx, int l) {
  E v;
  __builtin_memcpy(&v, static_cast<const char*>(p) + intptr_t(idx[l]) * S, sizeof(E));
  return v;
}
template <int S>
inline I words32(const void* p, const int* idx) {  // 32 bits at each lane's offset
  __m128i a = _mm_cvtsi32_si128(at<S, int>(p, idx, 0)), b = _mm_cvtsi32_si128(at<S, int>(p, idx, 4));
  a = _mm_insert_epi32(a, at<S, int>(p, idx, 1), 1), b = _mm_insert_epi32(b, at<S, int>(p, idx, 5), 1);
  a = _mm_insert_epi32(a, at<S, int>(p, idx, 2), 2), b = _mm_insert_epi32(b, at<S, int>(p, idx, 6), 2);
  a = _mm_insert_epi32(a, at<S, int>(p, idx, 3), 3), b = _mm_insert_epi32(b, at<S, int>(p, idx, 7), 3);
  return _mm256_inserti128_si256(_mm256_castsi128_si256(a), b, 1);
}
template <int S>
inline I words16(const void* p, const int* idx) {  // 16 bits, zero-extended
  __m128i a = _mm_cvtsi32_si128(at<S, uint16_t>(p, idx, 0));
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 1), 1), a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 2), 2);
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 3), 3), a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 4), 4);
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 5), 5), a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 6), 6);
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 7), 7);
  return _mm256_cvtepu16_epi32(a);
}
inline I words8(const void* p, const int* idx) {  // 8 bits, zero-extended
  __m128i a = _mm_cvtsi32_si128(at<1, uint8_t>(p, idx, 0));
  // The lane is an immediate: written out, not a loop (a loop compiles only where it is unrolled).
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 1), 1), a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 2), 2);
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 3), 3), a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 4), 4);
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 5), 5), a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 6), 6);
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 7), 7);
  return _mm256_cvtepu8_epi32(a);
}
// 64 bits at each lane's offset, as their low and high 32-bit halves.
template <int S>
inline void words64(const void* p, const int* idx, I& lo, I& hi) {
  auto q = [&](int l0, int l1) {
    return _mm_insert_epi64(_mm_cvtsi64_si128(at<S, long long>(p, idx, l0)), at<S, long long>(p, idx, l1), 1);
  };
  // a = lanes (0, 1 | 4, 5), b = (2, 3 | 6, 7): the in-lane shuffles then give lanes 0..7 in order.
  const V a = _mm256_castsi256_ps(_mm256_inserti128_si256(_mm256_castsi128_si256(q(0, 1)), q(4, 5), 1));
  const V b = _mm256_castsi256_ps(_mm256_inserti128_si256(_mm256_castsi128_si256(q(2, 3)), q(6, 7), 1));
  lo = _mm256_castps_si256(_mm256_shuffle_ps(a, b, 0x88));
  hi = _mm256_castps_si256(_mm256_shuffle_ps(a, b, 0xdd));
}
inline V floats(const float* t, const int* idx) { return _mm256_castsi256_ps(words32<4>(t, idx)); }
inline void float_pairs(const float* t, const int* idx, V& a0, V& a1) {  // t[i], t[i + 1]
  I lo, hi;
  words64<4>(t, idx, lo, hi);
  a0 = _mm256_castsi256_ps(lo), a1 = _mm256_castsi256_ps(hi);
}
// Lane offsets for the scalar reads: stored once and read back by scalar loads (the empty asm
// keeps the compiler from extracting them lane by lane, 2 uops each on Zen 3, instead).
inline void put(int* out, I v) {
  _mm256_store_si256(reinterpret_cast<I*>(out), v);
  asm("" : "+m"(*reinterpret_cast<int (*)[8]>(out)));
}
// Entries i and i + 1 of Frame::lut_argb in one 128-bit read per lane: alpha a0, a1 and the
// packed colours c0, c1.
inline void argb_pairs(const uint64_t* t, const int* idx, V& a0, I& c0, V& a1, I& c1) {
  auto rd = [&](int l) {  // lanes l and l + 4: (a0, c0, a1, c1) each
    const float* p = reinterpret_cast<const float*>(t);
    return _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p + 2 * intptr_t(idx[l]))),
                                _mm_loadu_ps(p + 2 * intptr_t(idx[l + 4])), 1);
  };
  const V r0 = rd(0), r1 = rd(1), r2 = rd(2), r3 = rd(3);
  const V t0 = _mm256_unpacklo_ps(r0, r1), t1 = _mm256_unpackhi_ps(r0, r1);  // (a0 a0 c0 c0), (a1 a1 c1 c1)
  const V t2 = _mm256_unpacklo_ps(r2, r3), t3 = _mm256_unpackhi_ps(r2, r3);
  auto lo = [](V a, V b) { return _mm256_castpd_ps(_mm256_unpacklo_pd(_mm256_castps_pd(a), _mm256_castps_pd(b))); };
  auto hi = [](V a, V b) { return _mm256_castpd_ps(_mm256_unpackhi_pd(_mm256_castps_pd(a), _mm256_castps_pd(b))); };
  a0 = lo(t0, t2), c0 = _mm256_castps_si256(hi(t0, t2));
  a1 = lo(t1, t3), c1 = _mm256_castps_si256(hi(t1, t3));
}

// Voxel reads: `pair` gives the values at idx and idx + 1 (same x-row), `one` at idx, both
// at element offset `off` from each lane's idx.
template <class T>
struct Loader;

template <>
struct Loader<uint16_t> {
  const uint16_t* d;
  explicit Loader(const Frame& f) : d(static_cast<const uint16_t*>(f.data)) {}
  void pair(const int* idx, intptr_t off, V& lo, V& hi) const {
    const I w = words32<2>(d + off, idx);
    lo = _mm256_cvtepi32_ps(mand(w, splati(0xffff)));
    hi = _mm256_cvtepi32_ps(_mm256_srli_epi32(w, 16));
  }
  V one(const int* idx, intptr_t off) const { return _mm256_cvtepi32_ps(words16<2>(d + off, idx)); }
  // The x-row around a cell in one 64-bit read per lane (as the AVX-512 kernel's quad): the
  // values at x - 1, x, x + 1, x + 2 of the row whose cell starts at idx, the outer two clamped
  // to the row. q = idx - 1 inside, idx at x = 0 (lanes `first`), idx - 2 at x = nx - 2 (`last`);
  // needs nx >= 4.
  static constexpr bool kQuad = true;
  void quad(const int* q, intptr_t off, I first, I last, bool edge, V& xm, V& v0, V& v1, V& xp) const {
    I lo, hi;
    words64<2>(d + off, q, lo, hi);
    const I m16 = splati(0xffff);
    V f0 = _mm256_cvtepi32_ps(mand(lo, m16)), f1 = _mm256_cvtepi32_ps(_mm256_srli_epi32(lo, 16));
    V f2 = _mm256_cvtepi32_ps(mand(hi, m16)), f3 = _mm256_cvtepi32_ps(_mm256_srli_epi32(hi, 16));
    if (!edge) {
      xm = f0, v0 = f1, v1 = f2, xp = f3;
      return;
    }
    // first read (v0, v1, v2, v3) -> (v0, v0, v1, v2); last read (v-2, v-1, v0, v1) -> (v-1, v0, v1, v1).
    xm = sel(f0, f1, last);
    v0 = sel(sel(f1, f0, first), f2, last);
    v1 = sel(sel(f2, f1, first), f3, last);
    xp = sel(f3, f2, first);
  }
};

template <>
struct Loader<uint8_t> {
  static constexpr bool kQuad = false;
  void quad(const int*, intptr_t, I, I, bool, V&, V&, V&, V&) const {}
  const uint8_t* d;
  explicit Loader(const Frame& f) : d(static_cast<const uint8_t*>(f.data)) {}
  void pair(const int* idx, intptr_t off, V& lo, V& hi) const {
    const I w = words16<1>(d + off, idx);
    lo = _mm256_cvtepi32_ps(mand(w, splati(0xff)));
    hi = _mm256_cvtepi32_ps(_mm256_srli_epi32(w, 8));
  }
  V one(const int* idx, intptr_t off) const { return _mm256_cvtepi32_ps(words8(d + off, idx)); }
};

template <>
struct Loader<float> {
  static constexpr bool kQuad = false;
  void quad(const int*, intptr_t, I, I, bool, V&, V&, V&, V&) const {}
  const float* d;
  explicit Loader(const Frame& f) : d(static_cast<const float*>(f.data)) {}
  void pair(const int* idx, intptr_t off, V& lo, V& hi) const { float_pairs(d + off, idx, lo, hi); }
  V one(const int* idx, intptr_t off) const { return floats(d + off, idx); }
};

template <class T, Mode MODE, bool SHADE>
struct Packet {
  const Frame& f;
  Loader<T> ld;
  explicit Packet(const Frame& fr) : f(fr), ld(fr) {}

  // Central differences of the tri-linear field at +-1 voxel, positions clamped to the
  // box (the AVX-512 kernel's formula). xe (or null): the row values at x - 1 and x + 2
  // (clamped), xe[z][y][0 / 1], from Loader::quad; otherwise they are read here.
  void gradient(I ix, I iy, I iz, V fx, V fy, V fz, const V c[2][2][2], const V (*xe)[2][2], V G[3]) const {
    const I nx1 = splati(f.n[0] - 1), ny1 = splati(f.n[1] - 1), nz1 = splati(f.n[2] - 1);
    const I py = splati(int(f.pitch[1])), pz = splati(int(f.pitch[2]));
    const I zero = _mm256_setzero_si256(), one = splati(1), two = splati(2);
    const I y[4] = {_mm256_max_epi32(_mm256_sub_epi32(iy, one), zero), iy,
                    _mm256_min_epi32(_mm256_add_epi32(iy, one), ny1), _mm256_min_epi32(_mm256_add_epi32(iy, two), ny1)};
    const I z[4] = {_mm256_max_epi32(_mm256_sub_epi32(iz, one), zero), iz,
                    _mm256_min_epi32(_mm256_add_epi32(iz, one), nz1), _mm256_min_epi32(_mm256_add_epi32(iz, two), nz1)};
    I yo[4], zo[4];
    for (int j = 0; j < 4; ++j) yo[j] = _mm256_mullo_epi32(y[j], py), zo[j] = _mm256_mullo_epi32(z[j], pz);
    alignas(32) int idx[2][4][8];  // [first / second read][read][lane]
    const V onef = splat(1.f);
    const V wx[2] = {_mm256_sub_ps(onef, fx), fx}, wy[2] = {_mm256_sub_ps(onef, fy), fy},
            wz[2] = {_mm256_sub_ps(onef, fz), fz};
    V gx = _mm256_setzero_ps(), gy = gx, gz = gx;
    V vm[2][2], vp[2][2];  // x-rows' x - 1 and x + 2 values, [z][y]
    if (xe) {
      for (int cc = 0; cc < 2; ++cc)
        for (int b = 0; b < 2; ++b) vm[cc][b] = xe[cc][b][0], vp[cc][b] = xe[cc][b][1];
    } else {
      const I xm = _mm256_max_epi32(_mm256_sub_epi32(ix, one), zero);
      const I xp = _mm256_min_epi32(_mm256_add_epi32(ix, two), nx1);
      for (int cc = 0; cc < 2; ++cc)
        for (int b = 0; b < 2; ++b) {
          const I row = _mm256_add_epi32(yo[1 + b], zo[1 + cc]);
          put(idx[0][2 * cc + b], _mm256_add_epi32(row, xm)), put(idx[1][2 * cc + b], _mm256_add_epi32(row, xp));
        }
      for (int cc = 0; cc < 2; ++cc)
        for (int b = 0; b < 2; ++b)
          vm[cc][b] = ld.one(idx[0][2 * cc + b], 0), vp[cc][b] = ld.one(idx[1][2 * cc + b], 0);
    }
    for (int b = 0; b < 2; ++b)
      for (int cc = 0; cc < 2; ++cc) {
        const V d = _mm256_sub_ps(lerp(c[cc][b][1], vp[cc][b], fx), lerp(vm[cc][b], c[cc][b][0], fx));
        gx = _mm256_fmadd_ps(_mm256_mul_ps(wy[b], wz[cc]), d, gx);
      }
    // y-columns at z_cc (reads 0, 1: y - 1, y + 2) and z-columns at y_b (reads 2, 3: z - 1, z + 2),
    // each for x0 and x1 (one pair read).
    for (int j = 0; j < 2; ++j) {
      put(idx[j][0], _mm256_add_epi32(_mm256_add_epi32(yo[0], zo[1 + j]), ix));
      put(idx[j][1], _mm256_add_epi32(_mm256_add_epi32(yo[3], zo[1 + j]), ix));
      put(idx[j][2], _mm256_add_epi32(_mm256_add_epi32(yo[1 + j], zo[0]), ix));
      put(idx[j][3], _mm256_add_epi32(_mm256_add_epi32(yo[1 + j], zo[3]), ix));
    }
    for (int cc = 0; cc < 2; ++cc) {
      V m[2], q[2];
      ld.pair(idx[cc][0], 0, m[0], m[1]);
      ld.pair(idx[cc][1], 0, q[0], q[1]);
      for (int a = 0; a < 2; ++a) {
        const V d = _mm256_sub_ps(lerp(c[cc][1][a], q[a], fy), lerp(m[a], c[cc][0][a], fy));
        gy = _mm256_fmadd_ps(_mm256_mul_ps(wx[a], wz[cc]), d, gy);
      }
    }
    for (int b = 0; b < 2; ++b) {
      V m[2], q[2];
      ld.pair(idx[b][2], 0, m[0], m[1]);
      ld.pair(idx[b][3], 0, q[0], q[1]);
      for (int a = 0; a < 2; ++a) {
        const V d = _mm256_sub_ps(lerp(c[1][b][a], q[a], fz), lerp(m[a], c[0][b][a], fz));
        gz = _mm256_fmadd_ps(_mm256_mul_ps(wx[a], wy[b]), d, gz);
      }
    }
    G[0] = gx, G[1] = gy, G[2] = gz;
  }

  void shade(I m, I ix, I iy, I iz, V fx, V fy, V fz, const V c[2][2][2], const V (*xe)[2][2], V rgb[3]) const {
    V G[3];
    gradient(ix, iy, iz, fx, fy, fz, c, xe, G);
    const V wx = _mm256_mul_ps(G[0], splat(float(f.inv_spacing.x)));
    const V wy = _mm256_mul_ps(G[1], splat(float(f.inv_spacing.y)));
    const V wz = _mm256_mul_ps(G[2], splat(float(f.inv_spacing.z)));
    const V m2 = _mm256_fmadd_ps(wx, wx, _mm256_fmadd_ps(wy, wy, _mm256_mul_ps(wz, wz)));
    // |G|^2 at or below the smallest normal float counts as 0 (rsqrt flushes denormals).
    const I nz = mand(m, gt(m2, splat(1.17549435e-38f)));
    const V dotv = _mm256_fmadd_ps(wx, splat(f.view_dir[0]),
                                   _mm256_fmadd_ps(wy, splat(f.view_dir[1]), _mm256_mul_ps(wz, splat(f.view_dir[2]))));
    // |N.L| = |G.d| / |G| by a reciprocal square root and one Newton step (relative error
    // about 1e-6 from the 12-bit estimate; lanes with |G| = 0 keep only the ambient term).
    const V r0 = _mm256_and_ps(_mm256_rsqrt_ps(m2), asf(nz));
    const V r = _mm256_mul_ps(_mm256_mul_ps(splat(0.5f), r0), _mm256_fnmadd_ps(_mm256_mul_ps(m2, r0), r0, splat(3.f)));
    V nl = _mm256_min_ps(_mm256_mul_ps(absf(dotv), r), splat(1.f));
    const V x = _mm256_mul_ps(nl, splat(float(kSpecLut)));
    const I s = _mm256_min_epi32(_mm256_cvttps_epi32(x), splati(kSpecLut - 1));
    alignas(32) int si[8];
    put(si, s);
    V s0, s1;
    float_pairs(f.spec.data(), si, s0, s1);
    const V spec = _mm256_and_ps(lerp(s0, s1, _mm256_sub_ps(x, _mm256_cvtepi32_ps(s))), asf(nz));
    const V k = _mm256_fmadd_ps(splat(f.kd), nl, splat(f.ka)), sp = _mm256_mul_ps(splat(f.ks), spec);
    for (int ch = 0; ch < 3; ++ch)
      rgb[ch] = _mm256_min_ps(_mm256_max_ps(_mm256_fmadd_ps(rgb[ch], k, sp), _mm256_setzero_ps()), splat(1.f));
  }

  static constexpr int kMaxRays = 16 * 16;

  // Queues the ray of pixel (r, c) from its origin o, direction d and box entry / exit t0, t1
  // (t0 >= 0, t1 >= t0): CameraRays' and the conventions' formulas in double.
  void enqueue(int r, int c, const double* o, const double* d, double t0, double t1, int& n, float (*q_g0)[kMaxRays],
               float (*q_dg)[kMaxRays], int* q_k, int* q_pix) const {
    const double kf = __builtin_floor((t1 - t0) / f.dt + 1e-9);
    q_k[n] = int(kf < 1e9 ? kf : 1e9);
    q_pix[n] = r * f.width + c;
    for (int a = 0; a < 3; ++a) {
      q_g0[a][n] = float((o[a] + t0 * d[a] - f.origin[a]) * f.inv_spacing[a]);
      q_dg[a][n] = float(d[a] * f.dt * f.inv_spacing[a]);
    }
    ++n;
  }

  // Set-up of 4 rays of row r from column c (up to c1) in double precision, CameraRays' and
  // intersect_box's arithmetic lane by lane (as the AVX-512 kernel's enqueue8). Rays parallel
  // to a face or within the face tolerance of missing the box take the scalar set-up, which
  // applies the tolerance. Frog 512^2 composite: the scalar set-up alone was 16% of the time.
  template <class Scalar>
  void enqueue4(int r, int c, int c1, int& n, float (*q_g0)[kMaxRays], float (*q_dg)[kMaxRays], int* q_k, int* q_pix,
                Scalar& scalar) const {
    using D = __m256d;
    auto set = [](double x) { return _mm256_set1_pd(x); };
    const unsigned valid = (1u << (c1 - c < 4 ? c1 - c : 4)) - 1;
    const D col = _mm256_add_pd(set(double(c)), _mm256_setr_pd(0, 1, 2, 3));
    const double sy = 1.0 - 2.0 * (double(r) + 0.5) / double(f.height);
    const D sx = _mm256_mul_pd(_mm256_sub_pd(_mm256_div_pd(_mm256_mul_pd(set(2.0), _mm256_add_pd(col, set(0.5))),
                                                           set(double(f.width))),
                                             set(1.0)),
                               set(f.aspect));
    D o[3], d[3];
    if (f.parallel) {
      const D ssx = _mm256_mul_pd(set(f.parallel_scale), sx);
      const double ssy = f.parallel_scale * sy;
      for (int a = 0; a < 3; ++a) {
        o[a] = _mm256_add_pd(_mm256_add_pd(set(f.cam_pos[a]), _mm256_mul_pd(ssx, set(f.cam_r[a]))),
                             set(ssy * f.cam_u[a]));
        d[a] = set(f.cam_d[a]);
      }
    } else {
      const D tsx = _mm256_mul_pd(set(f.tan_half), sx);
      const double tsy = f.tan_half * sy;
      for (int a = 0; a < 3; ++a) {
        o[a] = set(f.cam_pos[a]);
        d[a] = _mm256_add_pd(_mm256_add_pd(set(f.cam_d[a]), _mm256_mul_pd(tsx, set(f.cam_r[a]))),
                             set(tsy * f.cam_u[a]));
      }
      const D nn = _mm256_sqrt_pd(_mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])),
                                                _mm256_mul_pd(d[2], d[2])));
      const D inv = _mm256_div_pd(set(1.0), nn);
      for (int a = 0; a < 3; ++a) d[a] = _mm256_mul_pd(inv, d[a]);
    }
    D t0 = set(-__builtin_inf()), t1 = set(__builtin_inf());
    unsigned odd = 0;
    for (int a = 0; a < 3; ++a) {
      odd |= unsigned(_mm256_movemask_pd(_mm256_cmp_pd(d[a], _mm256_setzero_pd(), _CMP_EQ_OQ)));
      const D ta = _mm256_div_pd(_mm256_sub_pd(set(f.box_lo[a]), o[a]), d[a]);
      const D tb = _mm256_div_pd(_mm256_sub_pd(set(f.box_hi[a]), o[a]), d[a]);
      t0 = _mm256_max_pd(t0, _mm256_min_pd(ta, tb));
      t1 = _mm256_min_pd(t1, _mm256_max_pd(ta, tb));
    }
    // Near misses (a gap within about the face tolerance) are decided by the scalar test.
    const D gap = _mm256_sub_pd(t0, t1);
    const D lim = _mm256_mul_pd(set(1e-5), _mm256_add_pd(set(1.0), _mm256_andnot_pd(set(-0.0), t0)));
    odd |= unsigned(_mm256_movemask_pd(
        _mm256_and_pd(_mm256_cmp_pd(gap, _mm256_setzero_pd(), _CMP_GT_OQ), _mm256_cmp_pd(gap, lim, _CMP_LE_OQ))));
    odd &= valid;
    t0 = _mm256_max_pd(t0, _mm256_setzero_pd());
    const unsigned hit = unsigned(_mm256_movemask_pd(_mm256_cmp_pd(t1, t0, _CMP_GE_OQ))) & valid & ~odd;
    if (hit) {
      alignas(32) double so[3][4], sd[3][4], st0[4], st1[4];
      for (int a = 0; a < 3; ++a) _mm256_store_pd(so[a], o[a]), _mm256_store_pd(sd[a], d[a]);
      _mm256_store_pd(st0, t0), _mm256_store_pd(st1, t1);
      for (unsigned m = hit; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        const double ol[3] = {so[0][l], so[1][l], so[2][l]}, dl[3] = {sd[0][l], sd[1][l], sd[2][l]};
        enqueue(r, c + l, ol, dl, st0[l], st1[l], n, q_g0, q_dg, q_k, q_pix);
      }
    }
    for (unsigned m = odd; m; m &= m - 1) scalar(r, c + __builtin_ctz(m));
  }

  double tile(int r0, int r1, int c0, int c1, float* rgba) const {
    // The tile's rays that meet the box, as a queue.
    alignas(32) float q_g0[3][kMaxRays], q_dg[3][kMaxRays];
    alignas(32) int q_k[kMaxRays], q_pix[kMaxRays];
    int n = 0;
    // The scalar set-up of one ray (conventions' box test with its face tolerance).
    auto enqueue_scalar = [&](int r, int c) {
      const Ray ray = f.rays->ray(double(r), double(c));
      double t0, t1;
      if (!intersect_box(ray, f.box_lo, f.box_hi, t0, t1, f.tol)) return;
      t0 = t0 > 0.0 ? t0 : 0.0;
      if (t1 < t0) return;
      const double o[3] = {ray.origin.x, ray.origin.y, ray.origin.z}, d[3] = {ray.dir.x, ray.dir.y, ray.dir.z};
      enqueue(r, c, o, d, t0, t1, n, q_g0, q_dg, q_k, q_pix);
    };
    for (int r = r0; r < r1; ++r) {
      __builtin_memset(rgba + (size_t(r) * f.width + c0) * 4, 0, sizeof(float) * 4 * size_t(c1 - c0));
      for (int c = c0; c < c1; c += 4) enqueue4(r, c, c1, n, q_g0, q_dg, q_k, q_pix, enqueue_scalar);
    }

    const V zero = _mm256_setzero_ps(), onef = splat(1.f), inf = splat(__builtin_inff());
    const I izero = _mm256_setzero_si256();
    const float best0 = MODE == Mode::Mip ? -1.f : 2.f;
    V GMAX[3];
    I CMAX[3];
    for (int a = 0; a < 3; ++a) GMAX[a] = splat(f.gmax[a]), CMAX[a] = splati(f.cmax[a]);
    const I nbx = splati(f.nb[0]), nby = splati(f.nb[1]), ncbx = splati(f.ncb[0]), ncby = splati(f.ncb[1]);
    const I py = splati(int(f.pitch[1])), pz = splati(int(f.pitch[2]));
    const V lo = splat(f.lo), inv = splat(f.inv);
    const bool has_clip = !f.clip.empty();
    constexpr bool extrema = MODE == Mode::Mip || MODE == Mode::Minip;
    const bool check_bricks = f.any_skip || extrema;
    // MIP / MinIP with Frame::premarch: each ray is marched twice, first every premarch-th
    // sample (a subset of the ray's samples), then every sample starting from the extremum of
    // the first march, so that the second skips from the start the bricks that cannot beat it.
    // The extremum over all the samples is the same (max and min do not depend on the order).
    const int stride = extrema ? f.premarch : 1;
    const int fine0 = stride > 1 ? 0 : -1;  // lanes start in the fine march (all ones) or not
    // Shading reads whole x-rows (Loader::quad) where the loader has them and nx >= 4.
    const bool use_quad = SHADE && Loader<T>::kQuad && f.n[0] >= 4;

    // Lane state, in memory for the refill (scalar, per lane) and in registers for the march.
    alignas(32) float s_g0[3][8], s_dg[3][8], s_idg[3][8], s_c[3][8], s_a[8], s_best[8];
    alignas(32) int s_k[8], s_kk[8], s_pix[8], s_any[8], s_fine[8];
    for (int l = 0; l < 8; ++l) {
      for (int a = 0; a < 3; ++a) s_g0[a][l] = 0.f, s_dg[a][l] = 1.f, s_idg[a][l] = 1.f, s_c[a][l] = 0.f;
      s_a[l] = 0.f, s_best[l] = best0, s_k[l] = -1, s_kk[l] = 0, s_pix[l] = 0, s_any[l] = 0, s_fine[l] = fine0;
    }
    V G0[3], DG[3], IDG[3], C[3], A, best;
    I K, k, pix, any, fine;
    auto load = [&] {
      for (int a = 0; a < 3; ++a)
        G0[a] = _mm256_load_ps(s_g0[a]), DG[a] = _mm256_load_ps(s_dg[a]), IDG[a] = _mm256_load_ps(s_idg[a]),
        C[a] = _mm256_load_ps(s_c[a]);
      A = _mm256_load_ps(s_a), best = _mm256_load_ps(s_best);
      K = _mm256_load_si256(reinterpret_cast<const I*>(s_k));
      k = _mm256_load_si256(reinterpret_cast<const I*>(s_kk));
      pix = _mm256_load_si256(reinterpret_cast<const I*>(s_pix));
      any = _mm256_load_si256(reinterpret_cast<const I*>(s_any));
      fine = _mm256_load_si256(reinterpret_cast<const I*>(s_fine));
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
      _mm256_store_si256(reinterpret_cast<I*>(s_fine), fine);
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
    int64_t ns = 0;
    for (unsigned pass = 0;; ++pass) {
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
          s_a[l] = 0.f, s_best[l] = best0, s_any[l] = 0, s_fine[l] = fine0;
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
      // Sample k of each lane: unclamped grid point gu, clamped g, cell ii, fractions fr.
      auto position = [&](V kf, V (&gu)[3], V (&g)[3], I (&ii)[3], V (&fr)[3]) {
        for (int a = 0; a < 3; ++a) {
          gu[a] = _mm256_fmadd_ps(kf, DG[a], G0[a]);
          g[a] = _mm256_min_ps(_mm256_max_ps(gu[a], zero), GMAX[a]);
          ii[a] = _mm256_min_epi32(_mm256_cvttps_epi32(g[a]), CMAX[a]);
          fr[a] = _mm256_sub_ps(g[a], _mm256_cvtepi32_ps(ii[a]));
        }
      };
      auto cell = [&](const I (&ii)[3]) {  // element offset of the cell's first voxel
        return _mm256_add_epi32(_mm256_add_epi32(ii[0], _mm256_mullo_epi32(ii[1], py)), _mm256_mullo_epi32(ii[2], pz));
      };
      const V kf = _mm256_cvtepi32_ps(k);
      V gu[3], g[3], fr[3];
      I ii[3], sk = izero;
      position(kf, gu, g, ii, fr);
      // Lanes in a skippable brick leave it (or its coarse brick) this pass. Testing again
      // where they land within the same pass, so that more lanes sample together, measured
      // no faster (dense 512^3 MIP; only 12% of the lane-passes are skips there).
      if (check_bricks) {
        I step = splati(1);
        const I bx = _mm256_srai_epi32(ii[0], kBrickShift), by = _mm256_srai_epi32(ii[1], kBrickShift),
                bz = _mm256_srai_epi32(ii[2], kBrickShift);
        const I b = _mm256_add_epi32(_mm256_mullo_epi32(_mm256_add_epi32(_mm256_mullo_epi32(bz, nby), by), nbx), bx);
        alignas(32) int bi[8];
        put(bi, b);
        if constexpr (MODE == Mode::Mip) {
          sk = mand(live, le(floats(f.umax.data(), bi), best));
        } else if constexpr (MODE == Mode::Minip) {
          sk = mand(live, ge(floats(f.umin.data(), bi), best));
        } else {
          sk = mandnot(live, _mm256_cmpeq_epi32(mand(words32<1>(f.skip.data(), bi), splati(0xff)), izero));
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
          put(bi, cb);
          if constexpr (MODE == Mode::Mip) {
            sk2 = mand(sk, le(floats(f.umax2.data(), bi), best));
          } else if constexpr (MODE == Mode::Minip) {
            sk2 = mand(sk, ge(floats(f.umin2.data(), bi), best));
          } else {
            sk2 = mandnot(sk, _mm256_cmpeq_epi32(mand(words32<1>(f.skip2.data(), bi), splati(0xff)), izero));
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
          k = _mm256_add_epi32(k, mand(step, sk));
          // With a pre-march (dense volumes), prefetch the cells the skipping lanes land in (dense
          // 512^3 MIP: 3-5% less time; sparse volumes, whose skips land in empty space: 6-10% more).
          if (stride > 1) {
            V gl[3], gc[3], fl[3];
            I il[3];
            position(_mm256_cvtepi32_ps(k), gl, gc, il, fl);
            alignas(32) int idx[8];
            put(idx, cell(il));
            const T* d = static_cast<const T*>(f.data);
            for (unsigned m = bits(sk); m; m &= m - 1) {
              const T* q = d + idx[__builtin_ctz(m)];
              _mm_prefetch(reinterpret_cast<const char*>(q), _MM_HINT_T0);
              _mm_prefetch(reinterpret_cast<const char*>(q + f.stride[1]), _MM_HINT_T0);
              _mm_prefetch(reinterpret_cast<const char*>(q + f.stride[2]), _MM_HINT_T0);
              _mm_prefetch(reinterpret_cast<const char*>(q + f.stride[1] + f.stride[2]), _MM_HINT_T0);
            }
          }
        }
      }
      // One sample per lane per pass: on Zen 3 the march is bound by the uop count, not by
      // latency (two samples per pass as in the AVX-512 kernel measured 7% slower).
      const I s0 = mandnot(live, sk);
      k = _mm256_add_epi32(k, mand(seli(splati(stride), splati(1), fine), s0));
      if (bits(s0)) {
        // Prefetch the cell kPrefetch samples ahead, every lane (a dead lane's cell is valid
        // too): two of its four x-rows, the diagonal pair (y, z) and (y + 1, z + 1) on even
        // passes, (y + 1, z) and (y, z + 1) on odd ones. A ray moves about one cell per sample,
        // so the other two rows are those of the neighbouring cells, prefetched a pass before
        // or after (half the prefetches of all four rows, the same time per sample).
        const V kp = _mm256_min_ps(_mm256_add_ps(kf,
                                                 sel(splat(float(kPrefetch * stride)), splat(float(kPrefetch)), fine)),
                                   _mm256_cvtepi32_ps(K));
        V gup[3], gp[3], frp[3];
        I ip[3];
        position(kp, gup, gp, ip, frp);
        alignas(32) int idx[8];
        put(idx, cell(ip));
        const intptr_t oy = f.stride[1], oz = f.stride[2];
        const bool odd = pass & 1;
        // Element offsets of the rows, from the cell's first: the cell's two, then (shading)
        // half the gradient's: y - 1 and y + 2 (at z0 or z1), z - 1 and z + 2 (at y0 or y1).
        const intptr_t rows[6] = {odd ? oy : 0,        odd ? oz : oy + oz,
                                  odd ? oz - oy : -oy, odd ? 2 * oy : 2 * oy + oz,
                                  odd ? oy - oz : -oz, odd ? 2 * oz : oy + 2 * oz};
        constexpr int nr = SHADE ? 6 : 2;
        uintptr_t p[nr];  // as integers: a gradient row may lie outside the volume, which a prefetch ignores
        for (int r = 0; r < nr; ++r)
          p[r] = reinterpret_cast<uintptr_t>(f.data) + uintptr_t(rows[r] * intptr_t(sizeof(T)));
        for (int l = 0; l < 8; ++l) {
          const uintptr_t o = uintptr_t(intptr_t(idx[l]) * intptr_t(sizeof(T)));
          for (int r = 0; r < nr; ++r) _mm_prefetch(reinterpret_cast<const char*>(p[r] + o), _MM_HINT_T0);
        }
      }
      auto clipped = [&](const V (&p)[3], I m) {
        for (const auto& cp : f.clip) {
          const V dv = _mm256_fmadd_ps(p[0], splat(float(cp.normal.x)),
                                       _mm256_fmadd_ps(p[1], splat(float(cp.normal.y)),
                                                       _mm256_fmadd_ps(p[2], splat(float(cp.normal.z)),
                                                                       splat(float(cp.origin.x)))));
          m = mand(m, ge(dv, zero));
        }
        return m;
      };
      // One sample at (cell ii, fractions fr) for the lanes in `sample`; returns the lanes it ended.
      auto process = [&](const I (&ii)[3], const V (&fr)[3], I sample) -> I {
        I done = izero;
        ns += __builtin_popcount(bits(sample));
        const I base = cell(ii);
        V c[2][2][2];   // [z][y][x]
        V xe[2][2][2];  // with quad reads: [z][y][x - 1, x + 2]
        const intptr_t rows[2][2] = {{0, f.stride[1]}, {f.stride[2], f.stride[1] + f.stride[2]}};
        alignas(32) int bi[8];
        if (use_quad) {
          const I first = _mm256_cmpeq_epi32(ii[0], izero), last = _mm256_cmpeq_epi32(ii[0], CMAX[0]);
          I q = _mm256_sub_epi32(base, splati(1));
          q = seli(q, base, first);
          q = seli(q, _mm256_sub_epi32(base, splati(2)), last);
          put(bi, q);
          const bool edge = bits(_mm256_or_si256(first, last)) != 0;
          for (int cc = 0; cc < 2; ++cc)
            for (int b = 0; b < 2; ++b)
              ld.quad(bi, rows[cc][b], first, last, edge, xe[cc][b][0], c[cc][b][0], c[cc][b][1], xe[cc][b][1]);
        } else {
          put(bi, base);
          for (int cc = 0; cc < 2; ++cc)
            for (int b = 0; b < 2; ++b) ld.pair(bi, rows[cc][b], c[cc][b][0], c[cc][b][1]);
        }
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
          alignas(32) int la[8];
          put(la, li);
          V a0, a1;
          I q0, q1;
          argb_pairs(f.lut_argb.data(), la, a0, q0, a1, q1);
          const V t = _mm256_sub_ps(x, _mm256_cvtepi32_ps(li));
          const V alpha = lerp(a0, a1, t);
          const I am = mand(sample, gt(alpha, zero));
          if (bits(am)) {
            const I q = seli(q0, q1, ge(t, splat(0.5f)));  // the nearest entry's colour
            const I m10 = splati(1023);
            const V sc = splat(1.f / 1023.f);
            V rgb[3] = {_mm256_mul_ps(_mm256_cvtepi32_ps(mand(q, m10)), sc),
                        _mm256_mul_ps(_mm256_cvtepi32_ps(mand(_mm256_srli_epi32(q, 10), m10)), sc),
                        _mm256_mul_ps(_mm256_cvtepi32_ps(mand(_mm256_srli_epi32(q, 20), m10)), sc)};
            if constexpr (SHADE) shade(am, ii[0], ii[1], ii[2], fr[0], fr[1], fr[2], c, use_quad ? xe : nullptr, rgb);
            if constexpr (MODE == Mode::Composite) {
              const V wt = _mm256_and_ps(_mm256_mul_ps(_mm256_sub_ps(onef, A), alpha), asf(am));
              for (int ch = 0; ch < 3; ++ch) C[ch] = _mm256_fmadd_ps(wt, rgb[ch], C[ch]);
              A = _mm256_add_ps(A, wt);
              done = mand(am, ge(A, splat(kOpaque)));
            } else {  // x-ray
              const V wa = _mm256_and_ps(alpha, asf(am));
              for (int ch = 0; ch < 3; ++ch) C[ch] = _mm256_fmadd_ps(wa, rgb[ch], C[ch]);
              A = _mm256_add_ps(A, wa);
              done = mand(mand(am, ge(A, onef)), mand(ge(C[0], onef), mand(ge(C[1], onef), ge(C[2], onef))));
            }
          }
        }
        return done;
      };
      const I sample0 = has_clip ? clipped(gu, s0) : s0;
      const I done = bits(sample0) ? process(ii, fr, sample0) : izero;
      const I on = _mm256_cmpgt_epi32(_mm256_add_epi32(K, splati(1)), k);  // k <= K
      I restart = izero;
      if (extrema) {  // lanes at the end of their coarse march start the fine one
        restart = mandnot(mandnot(mandnot(live, on), fine), done);
        if (bits(restart)) k = seli(k, izero, restart), fine = _mm256_or_si256(fine, restart);
      }
      const I still = mandnot(mand(live, _mm256_or_si256(on, restart)), done);
      pending |= bits(mandnot(live, still));
      live = still;
    }
    return double(ns);
  }
};

}  // namespace

double render_tile_avx2(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  return dispatch<PacketTile<Packet>::template Of>(f, r0, r1, c0, c1, rgba);
}

}  // namespace cube3::fast
