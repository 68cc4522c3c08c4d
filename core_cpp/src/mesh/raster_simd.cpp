// The projected-tetrahedra SIMD kernels: the portable float kernel (draw_rec in
// tile_raster.cpp) with a run of pixels of a row in the lanes of one vector (8 on x86,
// AVX2 and AVX-512 alike: tetrahedra are a few pixels wide; 4 on NEON): the face planes
// by multiply-add, the ray length, the end scalars and their table positions; then, for
// the lanes in the tetrahedron, the colour table and the opacity tables and the
// compositing, one pixel's (r, g, b, a) in a 128-bit vector. Constant tau takes the 1D
// tables at tau l; a varying tau the 2D table at the mean of the ends' tau (as the
// scalar kernel). One source, compiled by Google Highway for every target of the
// build's architecture (this file includes itself through hwy/foreach_target.h), chosen
// at run time (simd_kernels_built, projected_tetra.cpp). The table's kernels also set up
// the tetrahedra across vector lanes (mesh/tet_setup-inl.h).
#ifndef HWY_DISABLED_TARGETS
#define HWY_DISABLED_TARGETS (HWY_SSSE3 | HWY_SSE4 | HWY_SVE | HWY_SVE2 | HWY_SVE_256 | HWY_SVE2_128)
#endif

#include "mesh/raster.hpp"

#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "mesh/raster_simd.cpp"
#include "hwy/foreach_target.h"  // IWYU pragma: keep
#include "hwy/highway.h"

// Compiled once per target; not for Highway's one-lane fallbacks (the portable kernel).
#undef CUBE3_MESH_SIMD_TARGET
#define CUBE3_MESH_SIMD_TARGET (HWY_TARGET != HWY_SCALAR && HWY_TARGET != HWY_EMU128)

// After Highway's headers: compiled once per target (foreach_target.h includes this file again).
#include "mesh/tet_setup-inl.h"

HWY_BEFORE_NAMESPACE();
namespace cube3::mesh::raster::HWY_NAMESPACE {
#if CUBE3_MESH_SIMD_TARGET
namespace hn = hwy::HWY_NAMESPACE;

using D = hn::CappedTag<float, kRun>;
using DI = hn::RebindToSigned<D>;
using D4 = hn::FixedTag<float, 4>;  // one pixel's (r, g, b, a)
using V = hn::Vec<D>;
using V4 = hn::Vec<D4>;

// Table position of u in [0, 1] over n intervals (as Tables::at): entry i, fraction f.
HWY_INLINE void table_pos(V u, float n, int last, int32_t* i, float* f) {
  const D d;
  const DI di;
  u = hn::Mul(hn::Min(hn::Max(u, hn::Zero(d)), hn::Set(d, 1.0f)), hn::Set(d, n));  // NaN -> 0
  const auto k = hn::Min(hn::ConvertTo(di, u), hn::Set(di, last));
  hn::Store(k, di, i);
  hn::Store(hn::Sub(u, hn::ConvertTo(d, k)), d, f);
}

// The colour table's (r, g, b, tau) at entry i + fraction f (one 16-byte load per entry).
HWY_INLINE V4 lut_at(const float* lut, int i, float f) {
  const D4 d4;
  const V4 a = hn::LoadU(d4, lut + 4 * i), b = hn::LoadU(d4, lut + 4 * i + 4);
  return hn::MulAdd(hn::Set(d4, f), hn::Sub(b, a), a);
}

template <bool Persp, bool ConstTau>
int64_t draw(const Tile& C, const Tabs& T, const TetRec& r) {
  const int ya = r.py0 > C.y0 ? r.py0 : C.y0, yb = r.py1 < C.y1 - 1 ? r.py1 : C.y1 - 1;
  const int xa = r.px0 > C.x0 ? r.px0 : C.x0, xb = r.px1 < C.x1 - 1 ? r.px1 : C.x1 - 1;
  if (ya > yb || xa > xb) return 0;
  const D d;
  const D4 d4;
  constexpr int N = int(hn::MaxLanes(D()));
  const Slots P = plane_slots(r);
  const V fx0 = hn::Set(d, P.fcx[0]), fx1 = hn::Set(d, P.fcx[1]), fx2 = hn::Set(d, P.fcx[2]);
  const V bx0 = hn::Set(d, P.bcx[0]), bx1 = hn::Set(d, P.bcx[1]), bx2 = hn::Set(d, P.bcx[2]);
  const V sx = hn::Set(d, r.sx), sz = hn::Set(d, r.sz), zref = hn::Set(d, r.zref), zero = hn::Zero(d);
  const V kk = hn::Set(d, Persp ? C.k : 1.0f / C.k), tau0 = hn::Set(d, T.tau0);
  const V lanes = hn::Iota(d, 0.0f);
  const V xscale = hn::Set(d, float(kExp / double(kExpMax))), xmax = hn::Set(d, kExpMax);
  const V4 one4 = hn::Set(d4, 1.0f);
  const auto alpha_lane = hn::Eq(hn::Iota(d4, 0.0f), hn::Set(d4, 3.0f));
  int64_t frags = 0;
  for (int y = ya; y <= yb; ++y) {
    const float j = float(y - r.py0);
    const V fr0 = hn::Set(d, P.fc0[0] + P.fcy[0] * j), fr1 = hn::Set(d, P.fc0[1] + P.fcy[1] * j),
            fr2 = hn::Set(d, P.fc0[2] + P.fcy[2] * j);
    const V br0 = hn::Set(d, P.bc0[0] + P.bcy[0] * j), br1 = hn::Set(d, P.bc0[1] + P.bcy[1] * j),
            br2 = hn::Set(d, P.bc0[2] + P.bcy[2] * j);
    const V srow = hn::Set(d, r.s0 + r.sy * j);
    for (int x = xa; x <= xb; x += N) {
      const V i = hn::Add(hn::Set(d, float(x - r.px0)), lanes);
      const V zf = hn::Min(hn::Min(hn::MulAdd(fx0, i, fr0), hn::MulAdd(fx1, i, fr1)), hn::MulAdd(fx2, i, fr2));
      const V zb = hn::Max(hn::Max(hn::MulAdd(bx0, i, br0), hn::MulAdd(bx1, i, br1)), hn::MulAdd(bx2, i, br2));
      const V dz = hn::Sub(zf, zb);
      const auto m = hn::And(hn::Le(lanes, hn::Set(d, float(xb - x))), hn::Gt(dz, zero));
      uint8_t mb[8] = {0};
      hn::StoreMaskBits(d, m, mb);
      const unsigned bits = mb[0];
      if (!bits) continue;
      const V sxy = hn::MulAdd(sx, i, srow);
      const V sf = hn::MulAdd(sz, zf, sxy), sb = hn::MulAdd(sz, zb, sxy);
      V len, uf, ub;
      if constexpr (Persp) {
        const V Zf = hn::Add(zref, zf), Zb = hn::Add(zref, zb);
        const V q = hn::Div(hn::Set(d, 1.0f), hn::Mul(Zf, Zb));
        const V rk = hn::LoadU(d, C.rk + (y - C.y0) * kTile + (x - C.x0));
        len = hn::Mul(hn::Mul(hn::Mul(kk, dz), q), rk);
        uf = hn::Mul(hn::Mul(sf, Zb), q), ub = hn::Mul(hn::Mul(sb, Zf), q);
      } else {
        len = hn::Mul(dz, kk);
        uf = sf, ub = sb;
      }
      len = hn::IfThenElseZero(m, len);
      // Table positions of the lanes, then the tables and the compositing lane by lane:
      // a colour entry (r, g, b, tau) and an opacity pair (1 - e^-x, beta) are 16 bytes
      // each, one load, where gathers would load every lane's every channel.
      HWY_ALIGN int32_t fi[kRun], bi[kRun], ei[kRun];
      HWY_ALIGN float ff[kRun], bf[kRun], ef[kRun], xs[kRun], ls[kRun];
      table_pos(uf, float(kLut), kLut - 1, fi, ff);
      table_pos(ub, float(kLut), kLut - 1, bi, bf);
      if constexpr (ConstTau) {
        const V xo = hn::Mul(tau0, len);  // tau l (as exp_tables)
        const V s = hn::Mul(hn::Min(xo, xmax), xscale);
        const auto ii = hn::Min(hn::ConvertTo(DI(), s), hn::Set(DI(), kExp));
        hn::Store(ii, DI(), ei);
        hn::Store(hn::Sub(s, hn::ConvertTo(d, ii)), d, ef);
        hn::Store(xo, d, xs);
      } else {
        hn::Store(len, d, ls);
      }
      float* px = C.buf + ((y - C.y0) * kRow + (x - C.x0)) * 4;
      for (unsigned b = bits; b; b &= b - 1) {
        const int t = __builtin_ctz(b);
        V4 F = lut_at(T.lut, fi[t], ff[t]), B = lut_at(T.lut, bi[t], bf[t]);
        float al, be;
        if constexpr (ConstTau) {
          if (xs[t] < kExpMax) {
            const V4 e = hn::LoadU(d4, T.ab + 2 * ei[t]);  // al_i, be_i, al_i+1, be_i+1
            const V4 ab = hn::MulAdd(hn::Set(d4, ef[t]), hn::Sub(hn::ConcatUpperUpper(d4, e, e), e), e);
            al = hn::GetLane(ab), be = hn::ExtractLane(ab, 1);
          } else {
            al = 1.0f, be = 1.0f / xs[t];
          }
        } else {
          const float tau = 0.5f * (hn::ExtractLane(F, 3) + hn::ExtractLane(B, 3));
          al = opacity2d(T, tau, ls[t]);
          float a_unused;
          exp_tables(T, tau * ls[t], a_unused, be);
        }
        F = hn::IfThenElse(alpha_lane, one4, F), B = hn::IfThenElse(alpha_lane, one4, B);
        const V4 o = hn::LoadU(d4, px + 4 * t);
        const V4 nw = hn::MulAdd(hn::Set(d4, 1.0f - al), o,
                                 hn::MulAdd(hn::Sub(B, F), hn::Set(d4, be), hn::Mul(F, hn::Set(d4, al))));
        hn::StoreU(nw, d4, px + 4 * t);
      }
      frags += __builtin_popcount(bits);
    }
  }
  return frags;
}

int64_t draw_run(const Tile& t, const Tabs& T, const TetRec& r, bool perspective, bool constant_tau) {
  if (perspective) return constant_tau ? draw<true, true>(t, T, r) : draw<true, false>(t, T, r);
  return constant_tau ? draw<false, true>(t, T, r) : draw<false, false>(t, T, r);
}

#endif
}  // namespace cube3::mesh::raster::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace cube3::mesh::raster {

const std::vector<SimdKernel>& simd_kernels_built() {
  static const std::vector<SimdKernel> kernels = {
#if HWY_TARGETS & HWY_AVX3_DL
      {"avx512", HWY_AVX3_DL, N_AVX3_DL::draw_run, N_AVX3_DL::setup_batch},
#endif
#if HWY_TARGETS & HWY_AVX3
      {"avx512", HWY_AVX3, N_AVX3::draw_run, N_AVX3::setup_batch},
#endif
#if HWY_TARGETS & HWY_AVX2
      {"avx2", HWY_AVX2, N_AVX2::draw_run, N_AVX2::setup_batch},
#endif
#if HWY_TARGETS & HWY_NEON
      {"neon", HWY_NEON, N_NEON::draw_run, N_NEON::setup_batch},
#endif
  };
  return kernels;
}

bool cpu_runs(const SimdKernel& k) { return (hwy::SupportedTargets() & k.target) != 0; }

}  // namespace cube3::mesh::raster
#endif  // HWY_ONCE
