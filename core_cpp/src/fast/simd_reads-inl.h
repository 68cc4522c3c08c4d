// The SIMD kernels' reads of one value per lane from lane offsets, for every instruction set
// (included once per Highway target by raycast_simd.cpp): the only code of the march that
// differs by ISA. Each lane reads from its own offset idx[l] (elements of S bytes from p).
//
// x86 (AVX2, AVX-512): scalar loads inserted into 128-bit pieces, not gathers. AVX2-only
// CPUs are mostly AMD Zen 1-3, where a ymm gather is 39 uops with a reciprocal throughput of
// 8 cycles (Zen 3) against about 2 uops per element for vpinsrd from memory; AVX-512 runs the
// same reads twice as wide. Elsewhere (NEON, SVE) the lanes are read one by one into a buffer
// and loaded as a vector (what Highway's GatherIndex emulation does on NEON).
//
// Every caller's offsets are clamped into its table or the volume, so all lanes read (no
// masks): a dead lane reads a valid element and its value is never used.
// The targets the march is compiled for: not Highway's one-lane fallbacks (the scalar kernel).
#ifndef CUBE3_SIMD_TARGET
#define CUBE3_SIMD_TARGET (HWY_TARGET != HWY_SCALAR && HWY_TARGET != HWY_EMU128)
#endif

// For the march's lambdas (after the parameter list): inlined as Highway's HWY_INLINE functions.
#ifndef CUBE3_INLINE
#define CUBE3_INLINE __attribute__((always_inline))
#endif

#if defined(CUBE3_FAST_SIMD_READS_INL_H_) == defined(HWY_TARGET_TOGGLE)
#ifdef CUBE3_FAST_SIMD_READS_INL_H_
#undef CUBE3_FAST_SIMD_READS_INL_H_
#else
#define CUBE3_FAST_SIMD_READS_INL_H_
#endif

#include <cstdint>

#include "hwy/highway.h"

HWY_BEFORE_NAMESPACE();
namespace cube3::fast::HWY_NAMESPACE {
#if CUBE3_SIMD_TARGET
namespace hn = hwy::HWY_NAMESPACE;

using D = hn::ScalableTag<float>;
using DI = hn::ScalableTag<int32_t>;
using V = hn::Vec<D>;
using VI = hn::Vec<DI>;
using M = hn::Mask<DI>;  // lane masks; float comparisons are rebound to it (free on every target)
constexpr size_t kMaxLanes = HWY_MAX_BYTES / 4;

#undef CUBE3_X86_READS
#if HWY_TARGET == HWY_AVX2 || HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL
#define CUBE3_X86_READS 1
#else
#define CUBE3_X86_READS 0
#endif

// Lane offsets for the reads: stored once and read back by scalar loads (the empty asm keeps
// the compiler from extracting them lane by lane, 2 uops each on Zen 3, instead).
HWY_INLINE void put(int32_t* out, VI v) {
  hn::Store(v, DI(), out);
  asm("" : "+m"(*reinterpret_cast<int32_t (*)[kMaxLanes]>(out)));
}

// Truncation to int of values known to fit (cell indices, table entries, step counts): the
// conversion instruction alone, without Highway's fix-up for out-of-range values.
HWY_INLINE VI to_int(V v) {
#if HWY_TARGET == HWY_AVX2
  return VI{_mm256_cvttps_epi32(v.raw)};
#elif HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL
  return VI{_mm512_cvttps_epi32(v.raw)};
#else
  return hn::ConvertTo(DI(), v);
#endif
}

template <int S, class E>
HWY_INLINE E at(const void* p, const int32_t* idx, size_t l) {
  E v;
  __builtin_memcpy(&v, static_cast<const char*>(p) + intptr_t(idx[l]) * S, sizeof(E));
  return v;
}

// Lane bits of a mask (lane l = bit l; at most 64 lanes).
template <class DX>
HWY_INLINE uint64_t bits(DX dx, hn::Mask<DX> m) {
#if HWY_TARGET == HWY_AVX2
  if constexpr (sizeof(hn::TFromD<DX>) == 8) {
    return unsigned(
        _mm256_movemask_pd(_mm256_castsi256_pd(hn::BitCast(hn::RebindToSigned<DX>(), hn::VecFromMask(dx, m)).raw)));
  } else {
    return unsigned(
        _mm256_movemask_ps(_mm256_castsi256_ps(hn::BitCast(hn::RebindToSigned<DX>(), hn::VecFromMask(dx, m)).raw)));
  }
#elif HWY_TARGET == HWY_AVX3 || HWY_TARGET == HWY_AVX3_DL
  return uint64_t(m.raw);
#else
  uint8_t b[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  hn::StoreMaskBits(dx, m, b);
  uint64_t x;
  __builtin_memcpy(&x, b, 8);
  return x;
#endif
}
HWY_INLINE uint64_t bits(M m) { return bits(DI(), m); }

#if CUBE3_X86_READS
// Vectors of the target's width from 128-bit pieces of 4 lanes: piece(j) gives lanes 4j..4j+3.
template <class Piece>
HWY_INLINE VI from_pieces(Piece piece) {
#if HWY_TARGET == HWY_AVX2
  return VI{_mm256_inserti128_si256(_mm256_castsi128_si256(piece(0)), piece(1), 1)};
#else
  const __m256i lo = _mm256_inserti128_si256(_mm256_castsi128_si256(piece(0)), piece(1), 1);
  const __m256i hi = _mm256_inserti128_si256(_mm256_castsi128_si256(piece(2)), piece(3), 1);
  return VI{_mm512_inserti64x4(_mm512_castsi256_si512(lo), hi, 1)};
#endif
}
#endif

// 32 bits at each lane's offset.
template <int S>
HWY_INLINE VI words32(const void* p, const int32_t* idx) {
#if CUBE3_X86_READS
  return from_pieces([&](int j) {
    const int32_t* q = idx + 4 * j;
    __m128i a = _mm_cvtsi32_si128(at<S, int>(p, q, 0));
    a = _mm_insert_epi32(a, at<S, int>(p, q, 1), 1);
    a = _mm_insert_epi32(a, at<S, int>(p, q, 2), 2);
    return _mm_insert_epi32(a, at<S, int>(p, q, 3), 3);
  });
#else
  const DI di;
  HWY_ALIGN int32_t b[kMaxLanes];
  for (size_t l = 0; l < hn::Lanes(di); ++l) b[l] = at<S, int32_t>(p, idx, l);
  return hn::Load(di, b);
#endif
}

// 16 bits, zero-extended.
template <int S>
HWY_INLINE VI words16(const void* p, const int32_t* idx) {
#if HWY_TARGET == HWY_AVX2
  __m128i a = _mm_cvtsi32_si128(at<S, uint16_t>(p, idx, 0));
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 1), 1), a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 2), 2);
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 3), 3), a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 4), 4);
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 5), 5), a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 6), 6);
  a = _mm_insert_epi16(a, at<S, uint16_t>(p, idx, 7), 7);
  return VI{_mm256_cvtepu16_epi32(a)};
#elif CUBE3_X86_READS
  return from_pieces([&](int j) {
    const int32_t* q = idx + 4 * j;
    __m128i a = _mm_cvtsi32_si128(at<S, uint16_t>(p, q, 0));
    a = _mm_insert_epi16(a, at<S, uint16_t>(p, q, 1), 1), a = _mm_insert_epi16(a, at<S, uint16_t>(p, q, 2), 2);
    a = _mm_insert_epi16(a, at<S, uint16_t>(p, q, 3), 3);
    return _mm_cvtepu16_epi32(a);
  });
#else
  const DI di;
  HWY_ALIGN int32_t b[kMaxLanes];
  for (size_t l = 0; l < hn::Lanes(di); ++l) b[l] = at<S, uint16_t>(p, idx, l);
  return hn::Load(di, b);
#endif
}

// 8 bits, zero-extended.
HWY_INLINE VI words8(const void* p, const int32_t* idx) {
#if HWY_TARGET == HWY_AVX2
  __m128i a = _mm_cvtsi32_si128(at<1, uint8_t>(p, idx, 0));
  // The lane is an immediate: written out, not a loop (a loop compiles only where it is unrolled).
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 1), 1), a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 2), 2);
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 3), 3), a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 4), 4);
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 5), 5), a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 6), 6);
  a = _mm_insert_epi8(a, at<1, uint8_t>(p, idx, 7), 7);
  return VI{_mm256_cvtepu8_epi32(a)};
#elif CUBE3_X86_READS
  return from_pieces([&](int j) {
    const int32_t* q = idx + 4 * j;
    __m128i a = _mm_cvtsi32_si128(at<1, uint8_t>(p, q, 0));
    a = _mm_insert_epi8(a, at<1, uint8_t>(p, q, 1), 1), a = _mm_insert_epi8(a, at<1, uint8_t>(p, q, 2), 2);
    a = _mm_insert_epi8(a, at<1, uint8_t>(p, q, 3), 3);
    return _mm_cvtepu8_epi32(a);
  });
#else
  const DI di;
  HWY_ALIGN int32_t b[kMaxLanes];
  for (size_t l = 0; l < hn::Lanes(di); ++l) b[l] = at<1, uint8_t>(p, idx, l);
  return hn::Load(di, b);
#endif
}

// 64 bits at each lane's offset, as their low and high 32-bit halves.
template <int S>
HWY_INLINE void words64(const void* p, const int32_t* idx, VI& lo, VI& hi) {
#if CUBE3_X86_READS
  auto q = [&](int l0, int l1) {
    return _mm_insert_epi64(_mm_cvtsi64_si128(at<S, long long>(p, idx, l0)), at<S, long long>(p, idx, l1), 1);
  };
#endif
#if HWY_TARGET == HWY_AVX2
  // a = lanes (0, 1 | 4, 5), b = (2, 3 | 6, 7): the in-block shuffles then give lanes 0..7 in order.
  const __m256 a = _mm256_castsi256_ps(_mm256_inserti128_si256(_mm256_castsi128_si256(q(0, 1)), q(4, 5), 1));
  const __m256 b = _mm256_castsi256_ps(_mm256_inserti128_si256(_mm256_castsi128_si256(q(2, 3)), q(6, 7), 1));
  lo = VI{_mm256_castps_si256(_mm256_shuffle_ps(a, b, 0x88))};
  hi = VI{_mm256_castps_si256(_mm256_shuffle_ps(a, b, 0xdd))};
#elif CUBE3_X86_READS
  // The same over four blocks: a = lanes (0, 1 | 4, 5 | 8, 9 | 12, 13), b = the odd pairs.
  auto vec = [&](int o) {
    const __m256i x = _mm256_inserti128_si256(_mm256_castsi128_si256(q(o, o + 1)), q(o + 4, o + 5), 1);
    const __m256i y = _mm256_inserti128_si256(_mm256_castsi128_si256(q(o + 8, o + 9)), q(o + 12, o + 13), 1);
    return _mm512_castsi512_ps(_mm512_inserti64x4(_mm512_castsi256_si512(x), y, 1));
  };
  const __m512 a = vec(0), b = vec(2);
  lo = VI{_mm512_castps_si512(_mm512_shuffle_ps(a, b, 0x88))};
  hi = VI{_mm512_castps_si512(_mm512_shuffle_ps(a, b, 0xdd))};
#else
  const DI di;
  HWY_ALIGN int32_t bl[kMaxLanes], bh[kMaxLanes];
  for (size_t l = 0; l < hn::Lanes(di); ++l) {
    const uint64_t w = at<S, uint64_t>(p, idx, l);
    bl[l] = int32_t(uint32_t(w)), bh[l] = int32_t(uint32_t(w >> 32));
  }
  lo = hn::Load(di, bl), hi = hn::Load(di, bh);
#endif
}

HWY_INLINE V floats(const float* t, const int32_t* idx) { return hn::BitCast(D(), words32<4>(t, idx)); }
HWY_INLINE void float_pairs(const float* t, const int32_t* idx, V& a0, V& a1) {  // t[i], t[i + 1]
  VI lo, hi;
  words64<4>(t, idx, lo, hi);
  a0 = hn::BitCast(D(), lo), a1 = hn::BitCast(D(), hi);
}

// Entries i and i + 1 of Frame::lut_argb in one 128-bit read per lane: alpha a0, a1 and the
// packed colours c0, c1. Block j of rd(l) holds lane 4j + l's (a0, c0, a1, c1); a 4 x 4
// transpose per 128-bit block then puts every lane in place.
HWY_INLINE void argb_pairs(const uint64_t* t, const int32_t* idx, V& a0, VI& c0, V& a1, VI& c1) {
  const D d;
  const float* p = reinterpret_cast<const float*>(t);
  auto rd = [&](int l) {
#if HWY_TARGET == HWY_AVX2
    return V{_mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p + 2 * intptr_t(idx[l]))),
                                  _mm_loadu_ps(p + 2 * intptr_t(idx[l + 4])), 1)};
#elif CUBE3_X86_READS
    const __m256 x = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p + 2 * intptr_t(idx[l]))),
                                          _mm_loadu_ps(p + 2 * intptr_t(idx[l + 4])), 1);
    const __m256 y = _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(p + 2 * intptr_t(idx[l + 8]))),
                                          _mm_loadu_ps(p + 2 * intptr_t(idx[l + 12])), 1);
    return V{_mm512_insertf32x8(_mm512_castps256_ps512(x), y, 1)};
#else
    HWY_ALIGN float b[kMaxLanes];
    for (size_t j = 0; j < hn::Lanes(d) / 4; ++j) __builtin_memcpy(b + 4 * j, p + 2 * intptr_t(idx[4 * j + l]), 16);
    return hn::Load(d, b);
#endif
  };
  const V r0 = rd(0), r1 = rd(1), r2 = rd(2), r3 = rd(3);
  const V t0 = hn::InterleaveLower(d, r0, r1), t1 = hn::InterleaveUpper(d, r0, r1);  // (a0 a0 c0 c0), (a1 a1 c1 c1)
  const V t2 = hn::InterleaveLower(d, r2, r3), t3 = hn::InterleaveUpper(d, r2, r3);
  const hn::Repartition<double, D> dd;
  auto lo = [&](V a, V b) { return hn::BitCast(d, hn::InterleaveLower(dd, hn::BitCast(dd, a), hn::BitCast(dd, b))); };
  auto hi = [&](V a, V b) { return hn::BitCast(d, hn::InterleaveUpper(dd, hn::BitCast(dd, a), hn::BitCast(dd, b))); };
  a0 = lo(t0, t2), c0 = hn::BitCast(DI(), hi(t0, t2));
  a1 = lo(t1, t3), c1 = hn::BitCast(DI(), hi(t1, t3));
}

#endif  // CUBE3_SIMD_TARGET
}  // namespace cube3::fast::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#endif  // CUBE3_FAST_SIMD_READS_INL_H_
