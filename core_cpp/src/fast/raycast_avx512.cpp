// The fast engine's AVX-512 kernel: 16 rays of an image tile march together,
// one lane each, every lane with its own sample index k (so lanes skip bricks and
// terminate independently; a lane's samples are exactly those of the scalar kernel,
// t0 + k dt). Voxels come by 32-bit gathers: for uint16 one gather reads the x pair
// (x0, x0 + 1) of a cell row, so a tri-linear sample costs 4 gathers. Compiled with
// AVX-512 flags only; reached after the engine checked the CPU (runtime dispatch).
// Everything here has internal linkage and no std:: inline function is called, so
// the linker cannot pick an AVX-512 copy of shared inline code for the other units.
// GCC 12 warns about the _mm512_undefined_* placeholders inside its own intrinsic
// headers (a false positive, GCC PR 105593); nothing here reads an undefined value.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#include <immintrin.h>

#include "fast/dispatch.hpp"
#include "fast/frame.hpp"

namespace cube3::fast {
namespace {

using V = __m512;
using I = __m512i;
using M = __mmask16;

constexpr int kPrefetch = 8;  // samples ahead
// Ended rays are written and their lanes refilled once this many lanes are free: fewer,
// more predictable branches for a few idle lanes (dense 512^3: about 5% less time than 1).
constexpr int kRefill = 8;

inline V splat(float x) { return _mm512_set1_ps(x); }
inline I splati(int x) { return _mm512_set1_epi32(x); }

// Voxel reads: `pair` gives the values at index p and p + 1 (same row, x), `one` at p.
template <class T>
struct Loader;

template <>
struct Loader<uint16_t> {
  const uint16_t* d;
  explicit Loader(const Frame& f) : d(static_cast<const uint16_t*>(f.data)) {}
  void pair(M m, I p, V& lo, V& hi) const {
    const I w = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, p, d, 2);
    lo = _mm512_cvtepi32_ps(_mm512_and_si512(w, splati(0xffff)));
    hi = _mm512_cvtepi32_ps(_mm512_srli_epi32(w, 16));
  }
  // p >= 1 is guaranteed by the callers that read the high half.
  V one_lo(M m, I p) const {
    const I w = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, p, d, 2);
    return _mm512_cvtepi32_ps(_mm512_and_si512(w, splati(0xffff)));
  }
  V one_hi(M m, I p) const {
    const I w = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, _mm512_sub_epi32(p, splati(1)), d, 2);
    return _mm512_cvtepi32_ps(_mm512_srli_epi32(w, 16));
  }
  // The x-row around a cell in one 64-bit read per lane: the values at x - 1, x, x + 1,
  // x + 2 of the row starting at cell index p, the outer two clamped to the row (lanes
  // `first` have x = 0, lanes `last` x = nx - 2; needs nx >= 4 so they are distinct).
  // Costs as many gathered elements as `pair` and gives the x-gradient's neighbours too.
  static constexpr bool kQuad = true;
  void quad(M m, I p, M first, M last, V& xm, V& v0, V& v1, V& xp) const {
    I q = _mm512_sub_epi32(p, splati(1));              // interior: read x - 1 .. x + 2
    q = _mm512_mask_mov_epi32(q, first, p);            // x = 0: read x .. x + 3
    q = _mm512_mask_sub_epi32(q, last, p, splati(2));  // x = nx - 2: read x - 2 .. x + 1
    const I z = _mm512_setzero_si512();
    I w[2] = {_mm512_mask_i32gather_epi64(z, __mmask8(m), _mm512_castsi512_si256(q), d, 2),
              _mm512_mask_i32gather_epi64(z, __mmask8(m >> 8), _mm512_extracti64x4_epi64(q, 1), d, 2)};
    const I low16 = _mm512_set1_epi64(0xffff), top16 = _mm512_set1_epi64(int64_t(0xffff000000000000ull));
    for (int h = 0; h < 2; ++h) {
      const __mmask8 fm = __mmask8(first >> (8 * h)), lm = __mmask8(last >> (8 * h));
      // first: (a0, a1, a2, a3) -> (a0, a0, a1, a2); last: (a0, a1, a2, a3) -> (a1, a2, a3, a3).
      w[h] = _mm512_mask_or_epi64(w[h], fm, _mm512_slli_epi64(w[h], 16), _mm512_and_si512(w[h], low16));
      w[h] = _mm512_mask_or_epi64(w[h], lm, _mm512_srli_epi64(w[h], 16), _mm512_and_si512(w[h], top16));
    }
    const I even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const I lo = _mm512_permutex2var_epi32(w[0], even, w[1]);                               // xm | v0 << 16
    const I hi = _mm512_permutex2var_epi32(w[0], _mm512_add_epi32(even, splati(1)), w[1]);  // v1 | xp << 16
    const I m16 = splati(0xffff);
    xm = _mm512_cvtepi32_ps(_mm512_and_si512(lo, m16)), v0 = _mm512_cvtepi32_ps(_mm512_srli_epi32(lo, 16));
    v1 = _mm512_cvtepi32_ps(_mm512_and_si512(hi, m16)), xp = _mm512_cvtepi32_ps(_mm512_srli_epi32(hi, 16));
  }
};

template <>
struct Loader<uint8_t> {
  static constexpr bool kQuad = false;
  void quad(M, I, M, M, V&, V&, V&, V&) const {}
  const uint8_t* d;
  I last;  // last byte offset a 32-bit read may start at
  explicit Loader(const Frame& f)
      : d(static_cast<const uint8_t*>(f.data)), last(splati(int(int64_t(f.n[0]) * f.n[1] * f.n[2] - 4))) {}
  // A 32-bit read at p could pass the end of the volume: read at min(p, last) and shift.
  I read(M m, I p) const {
    const I a = _mm512_min_epi32(p, last);
    const I w = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), m, a, d, 1);
    return _mm512_srlv_epi32(w, _mm512_slli_epi32(_mm512_sub_epi32(p, a), 3));
  }
  void pair(M m, I p, V& lo, V& hi) const {
    const I w = read(m, p);
    lo = _mm512_cvtepi32_ps(_mm512_and_si512(w, splati(0xff)));
    hi = _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(w, 8), splati(0xff)));
  }
  V one_lo(M m, I p) const { return _mm512_cvtepi32_ps(_mm512_and_si512(read(m, p), splati(0xff))); }
  V one_hi(M m, I p) const { return one_lo(m, p); }
};

template <>
struct Loader<float> {
  static constexpr bool kQuad = false;
  void quad(M, I, M, M, V&, V&, V&, V&) const {}
  const float* d;
  explicit Loader(const Frame& f) : d(static_cast<const float*>(f.data)) {}
  void pair(M m, I p, V& lo, V& hi) const {
    lo = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, p, d, 4);
    hi = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, p, d + 1, 4);
  }
  V one_lo(M m, I p) const { return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, p, d, 4); }
  V one_hi(M m, I p) const { return one_lo(m, p); }
};

inline V lerp(V a, V b, V t) { return _mm512_fmadd_ps(t, _mm512_sub_ps(b, a), a); }

template <class T, Mode MODE, bool SHADE>
struct Packet {
  const Frame& f;
  Loader<T> ld;
  explicit Packet(const Frame& fr) : f(fr), ld(fr) {}

  // Central differences of the tri-linear field at +-1 voxel with positions clamped to
  // the box (conventions.md). Clamping a position by one voxel is the same as clamping
  // the neighbour's index, so one formula serves the interior and the faces:
  // G_x = sum over the cell's 4 x-rows of w_y w_z [lerp(v1, v2, fx) - lerp(v-1, v0, fx)].
  // xe (or null): the row values at x - 1 and x + 2 (clamped), xe[z][y][0 / 1], from Loader::quad.
  void gradient(M m, const I ix, const I iy, const I iz, V fx, V fy, V fz, const V c[2][2][2], const V (*xe)[2][2],
                V G[3]) const {
    const I nx1 = splati(f.n[0] - 1), ny1 = splati(f.n[1] - 1), nz1 = splati(f.n[2] - 1);
    const I py = splati(int(f.pitch[1])), pz = splati(int(f.pitch[2]));
    const I zero = _mm512_setzero_si512(), one = splati(1), two = splati(2);
    const I xm = _mm512_max_epi32(_mm512_sub_epi32(ix, one), zero);
    const I xp = _mm512_min_epi32(_mm512_add_epi32(ix, two), nx1);
    const I y[4] = {_mm512_max_epi32(_mm512_sub_epi32(iy, one), zero), iy,
                    _mm512_min_epi32(_mm512_add_epi32(iy, one), ny1), _mm512_min_epi32(_mm512_add_epi32(iy, two), ny1)};
    const I z[4] = {_mm512_max_epi32(_mm512_sub_epi32(iz, one), zero), iz,
                    _mm512_min_epi32(_mm512_add_epi32(iz, one), nz1), _mm512_min_epi32(_mm512_add_epi32(iz, two), nz1)};
    I yo[4], zo[4];
    for (int j = 0; j < 4; ++j) yo[j] = _mm512_mullo_epi32(y[j], py), zo[j] = _mm512_mullo_epi32(z[j], pz);
    const V one_f = splat(1.f);
    const V wx[2] = {_mm512_sub_ps(one_f, fx), fx}, wy[2] = {_mm512_sub_ps(one_f, fy), fy},
            wz[2] = {_mm512_sub_ps(one_f, fz), fz};
    V gx = _mm512_setzero_ps(), gy = gx, gz = gx;
    for (int b = 0; b < 2; ++b)
      for (int cc = 0; cc < 2; ++cc) {
        // x-row at (y_b, z_cc): c[cc][b][0..1] are v0, v1.
        V vm, vp;
        if (xe) {
          vm = xe[cc][b][0], vp = xe[cc][b][1];
        } else {
          const I row = _mm512_add_epi32(yo[1 + b], zo[1 + cc]);
          vm = ld.one_lo(m, _mm512_add_epi32(row, xm));
          vp = ld.one_hi(m, _mm512_add_epi32(row, xp));
        }
        const V d = _mm512_sub_ps(lerp(c[cc][b][1], vp, fx), lerp(vm, c[cc][b][0], fx));
        gx = _mm512_fmadd_ps(_mm512_mul_ps(wy[b], wz[cc]), d, gx);
      }
    for (int cc = 0; cc < 2; ++cc) {
      // y-columns at z_cc for x0 and x1 (one pair read each at y-1 and y+2).
      V m0, m1, p0, p1;
      ld.pair(m, _mm512_add_epi32(_mm512_add_epi32(yo[0], zo[1 + cc]), ix), m0, m1);
      ld.pair(m, _mm512_add_epi32(_mm512_add_epi32(yo[3], zo[1 + cc]), ix), p0, p1);
      const V vm[2] = {m0, m1}, vp[2] = {p0, p1};
      for (int a = 0; a < 2; ++a) {
        const V d = _mm512_sub_ps(lerp(c[cc][1][a], vp[a], fy), lerp(vm[a], c[cc][0][a], fy));
        gy = _mm512_fmadd_ps(_mm512_mul_ps(wx[a], wz[cc]), d, gy);
      }
    }
    for (int b = 0; b < 2; ++b) {
      V m0, m1, p0, p1;
      ld.pair(m, _mm512_add_epi32(_mm512_add_epi32(yo[1 + b], zo[0]), ix), m0, m1);
      ld.pair(m, _mm512_add_epi32(_mm512_add_epi32(yo[1 + b], zo[3]), ix), p0, p1);
      const V vm[2] = {m0, m1}, vp[2] = {p0, p1};
      for (int a = 0; a < 2; ++a) {
        const V d = _mm512_sub_ps(lerp(c[1][b][a], vp[a], fz), lerp(vm[a], c[0][b][a], fz));
        gz = _mm512_fmadd_ps(_mm512_mul_ps(wx[a], wy[b]), d, gz);
      }
    }
    G[0] = gx, G[1] = gy, G[2] = gz;
  }

  void shade(M m, const I ix, const I iy, const I iz, V fx, V fy, V fz, const V c[2][2][2], const V (*xe)[2][2],
             V rgb[3]) const {
    V G[3];
    gradient(m, ix, iy, iz, fx, fy, fz, c, xe, G);
    const V wx = _mm512_mul_ps(G[0], splat(float(f.inv_spacing.x)));
    const V wy = _mm512_mul_ps(G[1], splat(float(f.inv_spacing.y)));
    const V wz = _mm512_mul_ps(G[2], splat(float(f.inv_spacing.z)));
    const V m2 = _mm512_fmadd_ps(wx, wx, _mm512_fmadd_ps(wy, wy, _mm512_mul_ps(wz, wz)));
    const M nz = _mm512_mask_cmp_ps_mask(m, m2, _mm512_setzero_ps(), _CMP_GT_OQ);
    const V dotv = _mm512_fmadd_ps(wx, splat(f.view_dir[0]),
                                   _mm512_fmadd_ps(wy, splat(f.view_dir[1]), _mm512_mul_ps(wz, splat(f.view_dir[2]))));
    // |N.L| = |G.d| / |G| by a reciprocal square root and one Newton step (relative error
    // about 1e-7, as the division; a zmm division and square root cost 4x as long).
    const V r0 = _mm512_maskz_rsqrt14_ps(nz, m2);
    const V r = _mm512_mul_ps(_mm512_mul_ps(splat(0.5f), r0), _mm512_fnmadd_ps(_mm512_mul_ps(m2, r0), r0, splat(3.f)));
    V nl = _mm512_maskz_mul_ps(nz, _mm512_abs_ps(dotv), r);
    nl = _mm512_min_ps(nl, splat(1.f));
    const V x = _mm512_mul_ps(nl, splat(float(kSpecLut)));
    const I s = _mm512_min_epi32(_mm512_cvttps_epi32(x), splati(kSpecLut - 1));
    const V s0 = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), nz, s, f.spec.data(), 4);
    const V s1 = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), nz, s, f.spec.data() + 1, 4);
    const V spec = _mm512_maskz_mov_ps(nz, lerp(s0, s1, _mm512_sub_ps(x, _mm512_cvtepi32_ps(s))));
    const V k = _mm512_fmadd_ps(splat(f.kd), nl, splat(f.ka)), sp = _mm512_mul_ps(splat(f.ks), spec);
    for (int ch = 0; ch < 3; ++ch)
      rgb[ch] = _mm512_min_ps(_mm512_max_ps(_mm512_fmadd_ps(rgb[ch], k, sp), _mm512_setzero_ps()), splat(1.f));
  }

  // Rays of one tile, as a stream: only rays that meet the box are queued, and a lane
  // whose ray ends (exit, early termination) takes the next queued ray as soon as kRefill
  // lanes are free, so the lanes stay busy however unequal the rays are. Returns the samples taken.
  static constexpr int kMaxRays = 16 * 16;
  // Set-up of 8 rays of row r from column c in double precision, CameraRays' and
  // intersect_box's arithmetic lane by lane. Rays parallel to a face or grazing the box
  // go to the scalar set-up, which applies the face tolerance.
  template <class Scalar>
  void enqueue8(int r, int c, int c1, int& n, float (*q_g0)[kMaxRays + 16], float (*q_dg)[kMaxRays + 16], int* q_k,
                int* q_pix, Scalar& scalar) const {
    using D = __m512d;
    const __mmask8 valid = __mmask8((1u << (c1 - c < 8 ? c1 - c : 8)) - 1);
    const D col = _mm512_add_pd(_mm512_set1_pd(double(c)), _mm512_setr_pd(0, 1, 2, 3, 4, 5, 6, 7));
    const double w = f.width, sy = 1.0 - 2.0 * (double(r) + 0.5) / double(f.height);
    const D sx = _mm512_mul_pd(
        _mm512_sub_pd(_mm512_div_pd(_mm512_mul_pd(_mm512_set1_pd(2.0), _mm512_add_pd(col, _mm512_set1_pd(0.5))),
                                    _mm512_set1_pd(w)),
                      _mm512_set1_pd(1.0)),
        _mm512_set1_pd(f.aspect));
    D o[3], d[3];
    if (f.parallel) {
      const D ssx = _mm512_mul_pd(_mm512_set1_pd(f.parallel_scale), sx);
      const double ssy = f.parallel_scale * sy;
      for (int a = 0; a < 3; ++a) {
        o[a] = _mm512_add_pd(_mm512_add_pd(_mm512_set1_pd(f.cam_pos[a]),
                                           _mm512_mul_pd(ssx, _mm512_set1_pd(f.cam_r[a]))),
                             _mm512_set1_pd(ssy * f.cam_u[a]));
        d[a] = _mm512_set1_pd(f.cam_d[a]);
      }
    } else {
      const D tsx = _mm512_mul_pd(_mm512_set1_pd(f.tan_half), sx);
      const double tsy = f.tan_half * sy;
      for (int a = 0; a < 3; ++a) {
        o[a] = _mm512_set1_pd(f.cam_pos[a]);
        d[a] = _mm512_add_pd(_mm512_add_pd(_mm512_set1_pd(f.cam_d[a]), _mm512_mul_pd(tsx, _mm512_set1_pd(f.cam_r[a]))),
                             _mm512_set1_pd(tsy * f.cam_u[a]));
      }
      const D nn = _mm512_sqrt_pd(_mm512_fmadd_pd(d[0], d[0], _mm512_fmadd_pd(d[1], d[1], _mm512_mul_pd(d[2], d[2]))));
      const D inv = _mm512_div_pd(_mm512_set1_pd(1.0), nn);
      for (int a = 0; a < 3; ++a) d[a] = _mm512_mul_pd(inv, d[a]);
    }
    D t0 = _mm512_set1_pd(-__builtin_inf()), t1 = _mm512_set1_pd(__builtin_inf());
    __mmask8 odd = 0;
    for (int a = 0; a < 3; ++a) {
      odd |= _mm512_cmp_pd_mask(d[a], _mm512_setzero_pd(), _CMP_EQ_OQ);
      const D ta = _mm512_div_pd(_mm512_sub_pd(_mm512_set1_pd(f.box_lo[a]), o[a]), d[a]);
      const D tb = _mm512_div_pd(_mm512_sub_pd(_mm512_set1_pd(f.box_hi[a]), o[a]), d[a]);
      t0 = _mm512_max_pd(t0, _mm512_min_pd(ta, tb));
      t1 = _mm512_min_pd(t1, _mm512_max_pd(ta, tb));
    }
    // Near misses (a gap within about the face tolerance) are decided by the scalar test.
    const D gap = _mm512_sub_pd(t0, t1);
    const D lim = _mm512_mul_pd(_mm512_set1_pd(1e-5), _mm512_add_pd(_mm512_set1_pd(1.0), _mm512_abs_pd(t0)));
    odd |= _mm512_cmp_pd_mask(gap, _mm512_setzero_pd(), _CMP_GT_OQ) & _mm512_cmp_pd_mask(gap, lim, _CMP_LE_OQ);
    odd &= valid;
    t0 = _mm512_max_pd(t0, _mm512_setzero_pd());
    const __mmask8 hit = _mm512_cmp_pd_mask(t1, t0, _CMP_GE_OQ) & valid & __mmask8(~odd);
    if (hit) {
      D kf = _mm512_roundscale_pd(_mm512_add_pd(_mm512_div_pd(_mm512_sub_pd(t1, t0), _mm512_set1_pd(f.dt)),
                                                _mm512_set1_pd(1e-9)),
                                  _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC);
      kf = _mm512_min_pd(kf, _mm512_set1_pd(1e9));
      _mm256_mask_compressstoreu_epi32(q_k + n, hit, _mm512_cvttpd_epi32(kf));
      const __m256i pix = _mm256_add_epi32(_mm256_set1_epi32(r * f.width + c),
                                           _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
      _mm256_mask_compressstoreu_epi32(q_pix + n, hit, pix);
      for (int a = 0; a < 3; ++a) {
        const D is = _mm512_set1_pd(f.inv_spacing[a]);
        const D g0 =
            _mm512_mul_pd(_mm512_sub_pd(_mm512_add_pd(o[a], _mm512_mul_pd(t0, d[a])), _mm512_set1_pd(f.origin[a])), is);
        const D dg = _mm512_mul_pd(_mm512_mul_pd(d[a], _mm512_set1_pd(f.dt)), is);
        _mm256_mask_compressstoreu_ps(q_g0[a] + n, hit, _mm512_cvtpd_ps(g0));
        _mm256_mask_compressstoreu_ps(q_dg[a] + n, hit, _mm512_cvtpd_ps(dg));
      }
      n += __builtin_popcount(unsigned(hit));
    }
    for (unsigned m = odd; m; m &= m - 1) scalar(r, c + __builtin_ctz(m));
  }

  double tile(int r0, int r1, int c0, int c1, float* rgba) const {
    alignas(64) float q_g0[3][kMaxRays + 16], q_dg[3][kMaxRays + 16];
    alignas(64) int q_k[kMaxRays + 16], q_pix[kMaxRays + 16];
    int n = 0;
    // The scalar set-up of one ray (conventions' box test with its face tolerance).
    auto enqueue_scalar = [&](int r, int c) {
      const Ray ray = f.rays->ray(double(r), double(c));
      double t0, t1;
      if (!intersect_box(ray, f.box_lo, f.box_hi, t0, t1, f.tol)) return;
      t0 = t0 > 0.0 ? t0 : 0.0;
      if (t1 < t0) return;
      const double kf = __builtin_floor((t1 - t0) / f.dt + 1e-9);
      q_k[n] = int(kf < 1e9 ? kf : 1e9);
      q_pix[n] = r * f.width + c;
      for (int a = 0; a < 3; ++a) {
        q_g0[a][n] = float((ray.origin[a] + t0 * ray.dir[a] - f.origin[a]) * f.inv_spacing[a]);
        q_dg[a][n] = float(ray.dir[a] * f.dt * f.inv_spacing[a]);
      }
      ++n;
    };
    for (int r = r0; r < r1; ++r) {
      __builtin_memset(rgba + (size_t(r) * f.width + c0) * 4, 0, sizeof(float) * 4 * size_t(c1 - c0));
      for (int c = c0; c < c1; c += 8) enqueue8(r, c, c1, n, q_g0, q_dg, q_k, q_pix, enqueue_scalar);
    }
    for (int l = n; l < n + 16; ++l) {  // padding read by the last refill: dead rays
      q_k[l] = -1, q_pix[l] = 0;
      for (int a = 0; a < 3; ++a) q_g0[a][l] = 0.f, q_dg[a][l] = 1.f;
    }

    const V zero = _mm512_setzero_ps(), onef = splat(1.f);
    const V inf = splat(__builtin_inff());
    const float best0 = MODE == Mode::Mip ? -1.f : 2.f;
    V G0[3] = {zero, zero, zero}, DG[3] = {onef, onef, onef}, IDG[3] = {onef, onef, onef}, GMAX[3];
    I CMAX[3];
    for (int a = 0; a < 3; ++a) GMAX[a] = splat(f.gmax[a]), CMAX[a] = splati(f.cmax[a]);
    I K = splati(-1), k = _mm512_setzero_si512(), pix = _mm512_setzero_si512();
    const I nbx = splati(f.nb[0]), nby = splati(f.nb[1]), ncbx = splati(f.ncb[0]), ncby = splati(f.ncb[1]);
    const I py = splati(int(f.pitch[1])), pz = splati(int(f.pitch[2]));
    const I sy = splati(int(f.stride[1])), sz = splati(int(f.stride[2]));
    const V lo = splat(f.lo), inv = splat(f.inv);
    const I even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
    const I odd = _mm512_add_epi32(even, splati(1));
    V C[3] = {zero, zero, zero}, A = zero, best = splat(best0);
    M any = 0, live = 0;
    const bool has_clip = !f.clip.empty();
    // Shading reads whole x-rows (Loader::quad) where the loader has them and nx >= 4.
    const bool use_quad = SHADE && Loader<T>::kQuad && f.n[0] >= 4;
    const bool check_bricks = f.any_skip || MODE == Mode::Mip || MODE == Mode::Minip;
    int next = 0;
    double ns = 0;
    M pending = 0;  // lanes whose ray ended and whose pixel is not written yet
    const V PD = splat(float(kPrefetch));
    // Software prefetch, lane by lane, of the 4 x-rows of the cell kPrefetch samples ahead:
    // gathers are not prefetched by the hardware and the rows of one cell are far apart in
    // memory (dense 512^3 uint16 composite: about 25% less CPU time per frame).
    auto prefetch = [&](M m, V kf0, I Kl) {
      const V kp = _mm512_min_ps(_mm512_add_ps(kf0, PD), _mm512_cvtepi32_ps(Kl));
      I base = _mm512_setzero_si512();
      for (int a = 0; a < 3; ++a) {
        const V ga = _mm512_min_ps(_mm512_max_ps(_mm512_fmadd_ps(kp, DG[a], G0[a]), zero), GMAX[a]);
        const I ia = _mm512_min_epi32(_mm512_cvttps_epi32(ga), CMAX[a]);
        base = _mm512_add_epi32(base, a == 0 ? ia : _mm512_mullo_epi32(ia, a == 1 ? py : pz));
      }
      alignas(64) int idx[16];
      _mm512_store_si512(idx, base);
      // Addresses as integers: a row of the gradient's stencil may lie outside the volume,
      // which a prefetch ignores.
      const uintptr_t d = reinterpret_cast<uintptr_t>(f.data);
      const intptr_t esz = sizeof(T), oy = intptr_t(f.stride[1]) * esz, oz = intptr_t(f.stride[2]) * esz;
      auto pf = [](uintptr_t a) { _mm_prefetch(reinterpret_cast<const char*>(a), _MM_HINT_T0); };
      for (unsigned mm = m; mm; mm &= mm - 1) {
        const uintptr_t q = d + uintptr_t(intptr_t(idx[__builtin_ctz(mm)]) * esz);
        pf(q), pf(q + oy), pf(q + oz), pf(q + oy + oz);
        if constexpr (SHADE) {  // the gradient's rows at y - 1, y + 2 (z0, z1) and z - 1, z + 2 (y0, y1)
          pf(q - oy), pf(q - oy + oz), pf(q + 2 * oy), pf(q + 2 * oy + oz);
          pf(q - oz), pf(q - oz + oy), pf(q + 2 * oz), pf(q + 2 * oz + oy);
        }
      }
    };
    for (;;) {
      const M free = M(~live);
      if (next < n && __builtin_popcount(unsigned(free)) >= kRefill) {
        if (pending) write(pending, pix, C, A, best, any, rgba), pending = 0;
        for (int a = 0; a < 3; ++a) {
          G0[a] = _mm512_mask_expandloadu_ps(G0[a], free, &q_g0[a][next]);
          DG[a] = _mm512_mask_expandloadu_ps(DG[a], free, &q_dg[a][next]);
          IDG[a] = _mm512_mask_div_ps(IDG[a], free, onef, _mm512_abs_ps(DG[a]));
        }
        K = _mm512_mask_expandloadu_epi32(K, free, &q_k[next]);
        pix = _mm512_mask_expandloadu_epi32(pix, free, &q_pix[next]);
        k = _mm512_mask_mov_epi32(k, free, _mm512_setzero_si512());
        for (int ch = 0; ch < 3; ++ch) C[ch] = _mm512_mask_mov_ps(C[ch], free, zero);
        A = _mm512_mask_mov_ps(A, free, zero);
        best = _mm512_mask_mov_ps(best, free, splat(best0));
        any &= M(~free);
        next += __builtin_popcount(unsigned(free));
        live = _mm512_cmple_epi32_mask(k, K);
      }
      if (!live) {
        if (pending) write(pending, pix, C, A, best, any, rgba);
        break;
      }
      // Sample k of each lane: unclamped grid point gu, clamped g, cell ii, fractions fr.
      auto position = [&](V kf, V (&gu)[3], V (&g)[3], I (&ii)[3], V (&fr)[3]) {
        for (int a = 0; a < 3; ++a) {
          gu[a] = _mm512_fmadd_ps(kf, DG[a], G0[a]);
          g[a] = _mm512_min_ps(_mm512_max_ps(gu[a], zero), GMAX[a]);
          ii[a] = _mm512_min_epi32(_mm512_cvttps_epi32(g[a]), CMAX[a]);
          fr[a] = _mm512_sub_ps(g[a], _mm512_cvtepi32_ps(ii[a]));
        }
      };
      const V kf = _mm512_cvtepi32_ps(k);
      V gu[3], g[3], fr[3];
      I ii[3];
      position(kf, gu, g, ii, fr);
      M sk = 0;
      I step = splati(1);
      if (check_bricks) {
        const I bx = _mm512_srai_epi32(ii[0], kBrickShift), by = _mm512_srai_epi32(ii[1], kBrickShift),
                bz = _mm512_srai_epi32(ii[2], kBrickShift);
        const I b = _mm512_add_epi32(_mm512_mullo_epi32(_mm512_add_epi32(_mm512_mullo_epi32(bz, nby), by), nbx), bx);
        if constexpr (MODE == Mode::Mip) {
          const V um = _mm512_mask_i32gather_ps(zero, live, b, f.umax.data(), 4);
          sk = _mm512_mask_cmp_ps_mask(live, um, best, _CMP_LE_OQ);
        } else if constexpr (MODE == Mode::Minip) {
          const V um = _mm512_mask_i32gather_ps(zero, live, b, f.umin.data(), 4);
          sk = _mm512_mask_cmp_ps_mask(live, um, best, _CMP_GE_OQ);
        } else {
          const I s = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), live, b, f.skip.data(), 1);
          sk = _mm512_mask_test_epi32_mask(live, s, splati(0xff));
        }
        if (sk) {
          // Lanes whose coarse brick is skipped too leave the coarse brick.
          const int cs = kBrickShift + kCoarseShift;
          const I cb = _mm512_add_epi32(
              _mm512_mullo_epi32(_mm512_add_epi32(_mm512_mullo_epi32(_mm512_srai_epi32(ii[2], cs), ncby),
                                                  _mm512_srai_epi32(ii[1], cs)),
                                 ncbx),
              _mm512_srai_epi32(ii[0], cs));
          M sk2;
          if constexpr (MODE == Mode::Mip) {
            sk2 = _mm512_mask_cmp_ps_mask(sk, _mm512_mask_i32gather_ps(zero, sk, cb, f.umax2.data(), 4), best,
                                          _CMP_LE_OQ);
          } else if constexpr (MODE == Mode::Minip) {
            sk2 = _mm512_mask_cmp_ps_mask(sk, _mm512_mask_i32gather_ps(zero, sk, cb, f.umin2.data(), 4), best,
                                          _CMP_GE_OQ);
          } else {
            const I s2 = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), sk, cb, f.skip2.data(), 1);
            sk2 = _mm512_mask_test_epi32_mask(sk, s2, splati(0xff));
          }
          const I sh = _mm512_mask_mov_epi32(splati(kBrickShift), sk2, splati(cs));
          const V size = _mm512_mask_mov_ps(splat(float(kBrick)), sk2, splat(float(1 << cs)));
          // Steps to the first sample outside the (coarse) brick (as the scalar kernel's exit_steps).
          V s = inf;
          for (int a = 0; a < 3; ++a) {
            const V b0 = _mm512_cvtepi32_ps(_mm512_sllv_epi32(_mm512_srav_epi32(ii[a], sh), sh));
            const V up = _mm512_mul_ps(_mm512_sub_ps(_mm512_add_ps(b0, size), g[a]), IDG[a]);
            const V dn = _mm512_mul_ps(_mm512_sub_ps(g[a], b0), IDG[a]);
            s = _mm512_mask_min_ps(s, _mm512_cmp_ps_mask(DG[a], zero, _CMP_GT_OQ), s, up);
            s = _mm512_mask_min_ps(s, _mm512_cmp_ps_mask(DG[a], zero, _CMP_LT_OQ), s, dn);
          }
          s = _mm512_sub_ps(_mm512_min_ps(s, splat(1e9f)), splat(1e-3f));
          const I st = _mm512_add_epi32(
              _mm512_cvttps_epi32(_mm512_roundscale_ps(s, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC)), splati(1));
          step = _mm512_mask_max_epi32(step, sk, st, splati(1));
        }
      }
      // Two samples per lane per pass (k and k + 1, the second one only if the first did
      // not end the ray): twice the independent gathers in flight. A sample in an empty
      // brick changes nothing, so the brick test at k serves both.
      const M s0 = live & M(~sk);
      if (s0) prefetch(s0, kf, K);
      const M two = _mm512_mask_cmple_epi32_mask(s0, _mm512_add_epi32(k, splati(1)), K);
      step = _mm512_mask_mov_epi32(step, two, splati(2));
      k = _mm512_mask_add_epi32(k, live, k, step);
      auto clipped_out = [&](const V (&p)[3], M m) {
        for (const auto& cp : f.clip) {
          const V dv = _mm512_fmadd_ps(p[0], splat(float(cp.normal.x)),
                                       _mm512_fmadd_ps(p[1], splat(float(cp.normal.y)),
                                                       _mm512_fmadd_ps(p[2], splat(float(cp.normal.z)),
                                                                       splat(float(cp.origin.x)))));
          m &= _mm512_cmp_ps_mask(dv, zero, _CMP_GE_OQ);
        }
        return m;
      };
      // One sample at (g, cell ii, fractions fr) for the lanes in `sample`; returns the lanes it ended.
      auto process = [&](const V (&g)[3], const I (&ii)[3], const V (&fr)[3], M sample) -> M {
        (void)g;
        M d = 0;
        ns += __builtin_popcount(unsigned(sample));
        const I base = _mm512_add_epi32(_mm512_add_epi32(ii[0], _mm512_mullo_epi32(ii[1], py)),
                                        _mm512_mullo_epi32(ii[2], pz));
        V c[2][2][2];   // [z][y][x]
        V xe[2][2][2];  // with quad reads: [z][y][x - 1, x + 2]
        const I rows[2][2] = {{base, _mm512_add_epi32(base, sy)},
                              {_mm512_add_epi32(base, sz), _mm512_add_epi32(base, _mm512_add_epi32(sy, sz))}};
        if (use_quad) {
          const M first = _mm512_cmpeq_epi32_mask(ii[0], _mm512_setzero_si512());
          const M last = _mm512_cmpeq_epi32_mask(ii[0], CMAX[0]);
          for (int cc = 0; cc < 2; ++cc)
            for (int b = 0; b < 2; ++b)
              ld.quad(sample, rows[cc][b], first, last, xe[cc][b][0], c[cc][b][0], c[cc][b][1], xe[cc][b][1]);
        } else {
          for (int cc = 0; cc < 2; ++cc)
            for (int b = 0; b < 2; ++b) ld.pair(sample, rows[cc][b], c[cc][b][0], c[cc][b][1]);
        }
        const V c00 = lerp(c[0][0][0], c[0][0][1], fr[0]), c10 = lerp(c[0][1][0], c[0][1][1], fr[0]);
        const V c01 = lerp(c[1][0][0], c[1][0][1], fr[0]), c11 = lerp(c[1][1][0], c[1][1][1], fr[0]);
        const V v = lerp(lerp(c00, c10, fr[1]), lerp(c01, c11, fr[1]), fr[2]);
        const V u = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(_mm512_sub_ps(v, lo), inv), zero), onef);
        if constexpr (MODE == Mode::Mip) {
          any |= sample;
          best = _mm512_mask_max_ps(best, sample, best, u);
          d = _mm512_mask_cmp_ps_mask(sample, best, onef, _CMP_GE_OQ);
        } else if constexpr (MODE == Mode::Minip) {
          any |= sample;
          best = _mm512_mask_min_ps(best, sample, best, u);
          d = _mm512_mask_cmp_ps_mask(sample, best, zero, _CMP_LE_OQ);
        } else {
          const V x = _mm512_mul_ps(u, splat(float(kLut)));
          const I li = _mm512_min_epi32(_mm512_cvttps_epi32(x), splati(kLut - 1));
          // Entry i of lut_alpha2 is the pair (a_i, a_i+1): one 64-bit read per lane.
          const I plo = _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), __mmask8(sample),
                                                    _mm512_castsi512_si256(li), f.lut_alpha2.data(), 8);
          const I phi = _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), __mmask8(sample >> 8),
                                                    _mm512_extracti64x4_epi64(li, 1), f.lut_alpha2.data(), 8);
          const V a0 = _mm512_castsi512_ps(_mm512_permutex2var_epi32(plo, even, phi));
          const V a1 = _mm512_castsi512_ps(_mm512_permutex2var_epi32(plo, odd, phi));
          const V alpha = lerp(a0, a1, _mm512_sub_ps(x, _mm512_cvtepi32_ps(li)));
          const M am = _mm512_mask_cmp_ps_mask(sample, alpha, zero, _CMP_GT_OQ);
          if (am) {
            const I ni = _mm512_cvtps_epi32(x);  // nearest entry (round to nearest even)
            const I q = _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), am, ni, f.lut_rgb10.data(), 4);
            const I m10 = splati(1023);
            const V sc = splat(1.f / 1023.f);
            V rgb[3] = {_mm512_mul_ps(_mm512_cvtepi32_ps(_mm512_and_si512(q, m10)), sc),
                        _mm512_mul_ps(_mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(q, 10), m10)), sc),
                        _mm512_mul_ps(_mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(q, 20), m10)), sc)};
            if constexpr (SHADE) shade(am, ii[0], ii[1], ii[2], fr[0], fr[1], fr[2], c, use_quad ? xe : nullptr, rgb);
            if constexpr (MODE == Mode::Composite) {
              const V wt = _mm512_mul_ps(_mm512_sub_ps(onef, A), alpha);
              for (int ch = 0; ch < 3; ++ch) C[ch] = _mm512_mask3_fmadd_ps(wt, rgb[ch], C[ch], am);
              A = _mm512_mask_add_ps(A, am, A, wt);
              d = _mm512_mask_cmp_ps_mask(am, A, splat(kOpaque), _CMP_GE_OQ);
            } else {  // x-ray
              for (int ch = 0; ch < 3; ++ch) C[ch] = _mm512_mask3_fmadd_ps(alpha, rgb[ch], C[ch], am);
              A = _mm512_mask_add_ps(A, am, A, alpha);
              d = _mm512_mask_cmp_ps_mask(am, A, onef, _CMP_GE_OQ) & _mm512_cmp_ps_mask(C[0], onef, _CMP_GE_OQ) &
                  _mm512_cmp_ps_mask(C[1], onef, _CMP_GE_OQ) & _mm512_cmp_ps_mask(C[2], onef, _CMP_GE_OQ);
            }
          }
        }
        return d;
      };
      const M sample0 = has_clip ? clipped_out(gu, s0) : s0;
      M done = sample0 ? process(g, ii, fr, sample0) : M(0);
      if (const M s1 = two & M(~done)) {
        V gu1[3], g1[3], fr1[3];
        I ii1[3];
        position(_mm512_add_ps(kf, onef), gu1, g1, ii1, fr1);
        const M sample1 = has_clip ? clipped_out(gu1, s1) : s1;
        if (sample1) done |= process(g1, ii1, fr1, sample1);
      }
      const M still = _mm512_mask_cmple_epi32_mask(live, k, K) & M(~done);
      const M finished = live & M(~still);
      pending |= finished;
      live = still;
    }
    return ns;
  }

  void write(M finished, I pix, const V C[3], V A, V best, M any, float* rgba) const {
    alignas(64) float out[4][16], bl[16];
    alignas(64) int px[16];
    const V onef = splat(1.f);
    for (int ch = 0; ch < 3; ++ch) _mm512_store_ps(out[ch], _mm512_min_ps(C[ch], onef));
    _mm512_store_ps(out[3], _mm512_min_ps(A, onef));
    _mm512_store_ps(bl, best);
    _mm512_store_si512(px, pix);
    for (unsigned m = finished; m; m &= m - 1) {
      const int l = __builtin_ctz(m);
      float* o = rgba + size_t(px[l]) * 4;
      if constexpr (MODE == Mode::Mip || MODE == Mode::Minip) {
        if (!(any >> l & 1)) continue;
        const auto col = f.tf->eval_color(bl[l]);
        const double a = f.tf->eval_opacity(bl[l]);
        o[0] = float(col[0] * a), o[1] = float(col[1] * a), o[2] = float(col[2] * a), o[3] = float(a);
      } else {
        for (int ch = 0; ch < 4; ++ch) o[ch] = out[ch][l];
      }
    }
  }
};

}  // namespace

double render_tile_avx512(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  return dispatch<PacketTile<Packet>::template Of>(f, r0, r1, c0, c1, rgba);
}

}  // namespace cube3::fast
