// Voxel reads of the SIMD march by data type (included once per Highway target): a cell's
// eight corners for the tri-linear sample, and for shading the x-rows around it.
#if defined(CUBE3_FAST_VOXELS_INL_H_) == defined(HWY_TARGET_TOGGLE)
#ifdef CUBE3_FAST_VOXELS_INL_H_
#undef CUBE3_FAST_VOXELS_INL_H_
#else
#define CUBE3_FAST_VOXELS_INL_H_
#endif

#include <cstdint>

#include "fast/frame.hpp"
#include "fast/simd_reads-inl.h"
#include "hwy/highway.h"

HWY_BEFORE_NAMESPACE();
namespace cube3::fast::HWY_NAMESPACE {
#if CUBE3_SIMD_TARGET

HWY_INLINE V lerp(V a, V b, V t) { return hn::MulAdd(t, hn::Sub(b, a), a); }
// The high 16 bits of each lane, zero-extended (a logical shift: values reach 65535).
HWY_INLINE VI high16(VI w) {
  const hn::RebindToUnsigned<DI> du;
  return hn::BitCast(DI(), hn::ShiftRight<16>(hn::BitCast(du, w)));
}

// The eight corners of each lane's cell, c[z][y][x]; with whole x-rows read (shading),
// also the row values at x - 1 and x + 2, xe[z][y][0 / 1] (clamped to the row).
template <bool SHADE>
struct Cell {
  // Constructors written out, so that they are compiled for the target (NEON's implicit
  // one would not be, and could not inline the vectors' constructors).
  HWY_INLINE Cell() {}
  V c[2][2][2];
  V xe[2][2][2];  // used with SHADE only
  V trilinear(const V (&fr)[3]) const {
    const V c00 = lerp(c[0][0][0], c[0][0][1], fr[0]), c10 = lerp(c[0][1][0], c[0][1][1], fr[0]);
    const V c01 = lerp(c[1][0][0], c[1][0][1], fr[0]), c11 = lerp(c[1][1][0], c[1][1][1], fr[0]);
    return lerp(lerp(c00, c10, fr[1]), lerp(c01, c11, fr[1]), fr[2]);
  }
};

// `pair` gives the values at idx and idx + 1 (same x-row), `one` at idx, both at element
// offset `off` from each lane's idx. For uint16 one 32-bit read gives the x pair of a cell row.
template <class T>
struct Loader;

template <class T, class Self>
struct LoaderBase {
  // The cell's four x-rows, from each lane's first corner bi.
  template <bool SHADE>
  void pairs(const Frame& f, const int32_t* bi, Cell<SHADE>& cl) const {
    const intptr_t rows[2][2] = {{0, f.stride[1]}, {f.stride[2], f.stride[1] + f.stride[2]}};
    for (int z = 0; z < 2; ++z)
      for (int y = 0; y < 2; ++y) static_cast<const Self*>(this)->pair(bi, rows[z][y], cl.c[z][y][0], cl.c[z][y][1]);
  }
};

template <>
struct Loader<uint16_t> : LoaderBase<uint16_t, Loader<uint16_t>> {
  const uint16_t* d;
  explicit Loader(const Frame& f) : d(static_cast<const uint16_t*>(f.data)) {}
  void pair(const int32_t* idx, intptr_t off, V& lo, V& hi) const {
    const VI w = words32<2>(d + off, idx);
    lo = hn::ConvertTo(D(), hn::And(w, hn::Set(DI(), 0xffff)));
    hi = hn::ConvertTo(D(), high16(w));
  }
  V one(const int32_t* idx, intptr_t off) const { return hn::ConvertTo(D(), words16<2>(d + off, idx)); }
  // The x-row around a cell in one 64-bit read per lane: the values at x - 1, x, x + 1, x + 2
  // of the row whose cell starts at idx, the outer two clamped to the row. q = idx - 1 inside,
  // idx at x = 0 (lanes `first`), idx - 2 at x = nx - 2 (`last`); needs nx >= 4. Costs as many
  // reads as `pair` and gives the x-gradient's neighbours too.
  static constexpr bool kQuad = true;
  void quad(const int32_t* q, intptr_t off, M first, M last, bool edge, V& xm, V& v0, V& v1, V& xp) const {
    const D df;
    VI lo, hi;
    words64<2>(d + off, q, lo, hi);
    const VI m16 = hn::Set(DI(), 0xffff);
    const V f0 = hn::ConvertTo(df, hn::And(lo, m16)), f1 = hn::ConvertTo(df, high16(lo));
    const V f2 = hn::ConvertTo(df, hn::And(hi, m16)), f3 = hn::ConvertTo(df, high16(hi));
    if (!edge) {
      xm = f0, v0 = f1, v1 = f2, xp = f3;
      return;
    }
    // first read (v0, v1, v2, v3) -> (v0, v0, v1, v2); last read (v-2, v-1, v0, v1) -> (v-1, v0, v1, v1).
    const auto mf = hn::RebindMask(df, first), ml = hn::RebindMask(df, last);
    xm = hn::IfThenElse(ml, f1, f0);
    v0 = hn::IfThenElse(ml, f2, hn::IfThenElse(mf, f0, f1));
    v1 = hn::IfThenElse(ml, f3, hn::IfThenElse(mf, f1, f2));
    xp = hn::IfThenElse(mf, f2, f3);
  }
  template <bool SHADE>
  void quads(const Frame& f, const int32_t* q, M first, M last, bool edge, Cell<SHADE>& cl) const {
    if constexpr (SHADE) {
      const intptr_t rows[2][2] = {{0, f.stride[1]}, {f.stride[2], f.stride[1] + f.stride[2]}};
      for (int z = 0; z < 2; ++z)
        for (int y = 0; y < 2; ++y)
          quad(q, rows[z][y], first, last, edge, cl.xe[z][y][0], cl.c[z][y][0], cl.c[z][y][1], cl.xe[z][y][1]);
    }
  }
};

template <>
struct Loader<uint8_t> : LoaderBase<uint8_t, Loader<uint8_t>> {
  static constexpr bool kQuad = false;
  const uint8_t* d;
  explicit Loader(const Frame& f) : d(static_cast<const uint8_t*>(f.data)) {}
  void pair(const int32_t* idx, intptr_t off, V& lo, V& hi) const {
    const VI w = words16<1>(d + off, idx);
    lo = hn::ConvertTo(D(), hn::And(w, hn::Set(DI(), 0xff)));
    hi = hn::ConvertTo(D(), hn::ShiftRight<8>(w));
  }
  V one(const int32_t* idx, intptr_t off) const { return hn::ConvertTo(D(), words8(d + off, idx)); }
  template <bool SHADE>
  void quads(const Frame&, const int32_t*, M, M, bool, Cell<SHADE>&) const {}
};

template <>
struct Loader<float> : LoaderBase<float, Loader<float>> {
  static constexpr bool kQuad = false;
  const float* d;
  explicit Loader(const Frame& f) : d(static_cast<const float*>(f.data)) {}
  void pair(const int32_t* idx, intptr_t off, V& lo, V& hi) const { float_pairs(d + off, idx, lo, hi); }
  V one(const int32_t* idx, intptr_t off) const { return floats(d + off, idx); }
  template <bool SHADE>
  void quads(const Frame&, const int32_t*, M, M, bool, Cell<SHADE>&) const {}
};

#endif  // CUBE3_SIMD_TARGET
}  // namespace cube3::fast::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#endif  // CUBE3_FAST_VOXELS_INL_H_
