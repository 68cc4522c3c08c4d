// The projected-tetrahedra AVX2 kernel: the portable float kernel (draw_rec in
// projected_tetra.cpp) with 8 pixels of a row in the lanes of one vector: the face
// planes by multiply-add, the ray length, the end scalars and their table positions;
// then, for the lanes in the tetrahedron, the colour table and the 1D opacity /
// Williams-Max tables and the compositing, one pixel's (r, g, b, a) in a 128-bit
// vector. Constant tau only (the renderer uses the scalar kernel otherwise). Compiled
// with AVX2/FMA flags only and reached after the renderer checked the CPU; internal
// linkage and no std:: inline function, so no AVX2 copy of shared inline code can reach
// other units.
#include <immintrin.h>

#include "mesh/raster.hpp"

namespace cube3::mesh::raster {
namespace {

using V = __m256;
using I = __m256i;

inline V splat(float x) { return _mm256_set1_ps(x); }

// Table position of u in [0, 1] over n intervals (as Tables::at): entry i, fraction f.
inline void table_pos(V u, V n, I last, I& i, V& f) {
  u = _mm256_mul_ps(_mm256_min_ps(_mm256_max_ps(u, _mm256_setzero_ps()), splat(1.0f)), n);  // NaN -> 0
  i = _mm256_min_epi32(_mm256_cvttps_epi32(u), last);
  f = _mm256_sub_ps(u, _mm256_cvtepi32_ps(i));
}

// The colour table's (r, g, b, 1) at entry i + fraction f (one 16-byte load per entry).
inline __m128 lut_at(const float* lut, int i, float f) {
  const __m128 a = _mm_loadu_ps(lut + 4 * i), b = _mm_loadu_ps(lut + 4 * i + 4);
  return _mm_blend_ps(_mm_fmadd_ps(_mm_set1_ps(f), _mm_sub_ps(b, a), a), _mm_set1_ps(1.0f), 8);
}

template <bool Persp>
int64_t draw(const Tile& C, const Tabs& T, const TetRec& r) {
  const int ya = r.py0 > C.y0 ? r.py0 : C.y0, yb = r.py1 < C.y1 - 1 ? r.py1 : C.y1 - 1;
  const int xa = r.px0 > C.x0 ? r.px0 : C.x0, xb = r.px1 < C.x1 - 1 ? r.px1 : C.x1 - 1;
  if (ya > yb || xa > xb) return 0;
  const Slots P = plane_slots(r);
  const float *fc0 = P.fc0, *fcx = P.fcx, *fcy = P.fcy, *bc0 = P.bc0, *bcx = P.bcx, *bcy = P.bcy;
  const V fx0 = splat(fcx[0]), fx1 = splat(fcx[1]), fx2 = splat(fcx[2]);
  const V bx0 = splat(bcx[0]), bx1 = splat(bcx[1]), bx2 = splat(bcx[2]);
  const V sx = splat(r.sx), sz = splat(r.sz), zref = splat(r.zref), zero = _mm256_setzero_ps(), one = splat(1.0f);
  const V kk = splat(Persp ? C.k : 1.0f / C.k), tau0 = splat(T.tau0);
  const V lanes = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
  const V xscale = splat(float(kExp / double(kExpMax))), xmax = splat(kExpMax);
  int64_t frags = 0;
  for (int y = ya; y <= yb; ++y) {
    const float j = float(y - r.py0);
    const V fr0 = splat(fc0[0] + fcy[0] * j), fr1 = splat(fc0[1] + fcy[1] * j), fr2 = splat(fc0[2] + fcy[2] * j);
    const V br0 = splat(bc0[0] + bcy[0] * j), br1 = splat(bc0[1] + bcy[1] * j), br2 = splat(bc0[2] + bcy[2] * j);
    const V srow = splat(r.s0 + r.sy * j);
    for (int x = xa; x <= xb; x += 8) {
      const V i = _mm256_add_ps(splat(float(x - r.px0)), lanes);
      const V zf = _mm256_min_ps(_mm256_min_ps(_mm256_fmadd_ps(fx0, i, fr0), _mm256_fmadd_ps(fx1, i, fr1)),
                                 _mm256_fmadd_ps(fx2, i, fr2));
      const V zb = _mm256_max_ps(_mm256_max_ps(_mm256_fmadd_ps(bx0, i, br0), _mm256_fmadd_ps(bx1, i, br1)),
                                 _mm256_fmadd_ps(bx2, i, br2));
      const V dz = _mm256_sub_ps(zf, zb);
      const V live = _mm256_cmp_ps(lanes, splat(float(xb - x)), _CMP_LE_OQ);
      const V m = _mm256_and_ps(live, _mm256_cmp_ps(dz, zero, _CMP_GT_OQ));
      const int bits = _mm256_movemask_ps(m);
      if (!bits) continue;
      const V sxy = _mm256_fmadd_ps(sx, i, srow);
      const V sf = _mm256_fmadd_ps(sz, zf, sxy), sb = _mm256_fmadd_ps(sz, zb, sxy);
      V len, uf, ub;
      if constexpr (Persp) {
        const V Zf = _mm256_add_ps(zref, zf), Zb = _mm256_add_ps(zref, zb);
        const V q = _mm256_div_ps(one, _mm256_mul_ps(Zf, Zb));
        const V rk = _mm256_loadu_ps(C.rk + (y - C.y0) * kTile + (x - C.x0));
        len = _mm256_mul_ps(_mm256_mul_ps(_mm256_mul_ps(kk, dz), q), rk);
        uf = _mm256_mul_ps(_mm256_mul_ps(sf, Zb), q), ub = _mm256_mul_ps(_mm256_mul_ps(sb, Zf), q);
      } else {
        len = _mm256_mul_ps(dz, kk);
        uf = sf, ub = sb;
      }
      // Table positions for the 8 lanes, then the tables and the compositing lane by
      // lane: a colour entry (r, g, b, tau) and an opacity pair (1 - e^-x, beta) are
      // 16 bytes each, one load, where gathers would load every lane's every channel.
      alignas(32) int fi[8], bi[8], ei[8];
      alignas(32) float ff[8], bf[8], ef[8], xs[8];
      I ii;
      V ft;
      table_pos(uf, splat(float(kLut)), _mm256_set1_epi32(kLut - 1), ii, ft);
      _mm256_store_si256(reinterpret_cast<I*>(fi), ii), _mm256_store_ps(ff, ft);
      table_pos(ub, splat(float(kLut)), _mm256_set1_epi32(kLut - 1), ii, ft);
      _mm256_store_si256(reinterpret_cast<I*>(bi), ii), _mm256_store_ps(bf, ft);
      const V xo = _mm256_mul_ps(tau0, _mm256_and_ps(len, m));  // tau l (as Tables::exp_tables)
      const V s = _mm256_mul_ps(_mm256_min_ps(xo, xmax), xscale);
      ii = _mm256_min_epi32(_mm256_cvttps_epi32(s), _mm256_set1_epi32(kExp));
      _mm256_store_si256(reinterpret_cast<I*>(ei), ii);
      _mm256_store_ps(ef, _mm256_sub_ps(s, _mm256_cvtepi32_ps(ii)));
      _mm256_store_ps(xs, xo);
      float* px = C.buf + ((y - C.y0) * kRow + (x - C.x0)) * 4;
      for (unsigned b = unsigned(bits); b; b &= b - 1) {
        const int t = __builtin_ctz(b);
        const __m128 F = lut_at(T.lut, fi[t], ff[t]), B = lut_at(T.lut, bi[t], bf[t]);
        float al, be;
        if (xs[t] < kExpMax) {
          const __m128 e = _mm_loadu_ps(T.ab + 2 * ei[t]);  // al_i, be_i, al_i+1, be_i+1
          const __m128 ab = _mm_fmadd_ps(_mm_set1_ps(ef[t]), _mm_sub_ps(_mm_movehl_ps(e, e), e), e);
          al = _mm_cvtss_f32(ab), be = _mm_cvtss_f32(_mm_shuffle_ps(ab, ab, 1));
        } else {
          al = 1.0f, be = 1.0f / xs[t];
        }
        const __m128 o = _mm_loadu_ps(px + 4 * t);
        const __m128 nw = _mm_fmadd_ps(_mm_set1_ps(1.0f - al), o,
                                       _mm_fmadd_ps(_mm_sub_ps(B, F), _mm_set1_ps(be), _mm_mul_ps(F, _mm_set1_ps(al))));
        _mm_storeu_ps(px + 4 * t, nw);
      }
      frags += __builtin_popcount(unsigned(bits));
    }
  }
  return frags;
}

}  // namespace

int64_t draw_avx2(const Tile& t, const Tabs& T, const TetRec& r, bool perspective) {
  return perspective ? draw<true>(t, T, r) : draw<false>(t, T, r);
}

}  // namespace cube3::mesh::raster
