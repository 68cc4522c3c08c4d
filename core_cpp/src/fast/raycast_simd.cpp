// The fast engine's SIMD kernels: the ray march of fast/march-inl.h compiled once per
// instruction set by Google Highway (this file includes itself through hwy/foreach_target.h,
// once per target), and the table of the targets built (fast/simd_kernels.hpp). Not built:
// SSSE3 and SSE4 (x86 CPUs without AVX2 take the scalar kernel) and SVE / SVE2, whose
// vectors are sizeless types that cannot be array elements or members, as the march's lane
// state and cell corners are (Arm CPUs with SVE have NEON, which runs the march there).
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#pragma GCC diagnostic ignored "-Wuninitialized"
#ifndef HWY_DISABLED_TARGETS
#define HWY_DISABLED_TARGETS (HWY_SSSE3 | HWY_SSE4 | HWY_SVE | HWY_SVE2 | HWY_SVE_256 | HWY_SVE2_128)
#endif

#include <cstring>
#include <vector>

#include "fast/dispatch.hpp"
#include "fast/frame.hpp"
#include "fast/simd_kernels.hpp"

#undef HWY_TARGET_INCLUDE
#define HWY_TARGET_INCLUDE "fast/raycast_simd.cpp"
#include "hwy/foreach_target.h"  // IWYU pragma: keep
#include "hwy/highway.h"

// After Highway's headers: compiled once per target (foreach_target.h includes this file again).
#include "fast/march-inl.h"

HWY_BEFORE_NAMESPACE();
namespace cube3::fast::HWY_NAMESPACE {
#if CUBE3_SIMD_TARGET

// The modes the march covers (simd_covers), whole frames and sort-last brick frames; depth
// cue and first opaque are the scalar kernel's (never reached: the engine checks coverage first).
template <class T, Mode MODE, bool SHADE>
struct Tile {
  static double run(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
    if constexpr (MODE == Mode::DepthCue || MODE == Mode::FirstOpaque) {
      return 0;
    } else {
      return f.bounded ? Packet<T, MODE, SHADE, true>(f).tile(r0, r1, c0, c1, rgba)
                       : Packet<T, MODE, SHADE, false>(f).tile(r0, r1, c0, c1, rgba);
    }
  }
};

double render_tile(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  return dispatch<Tile>(f, r0, r1, c0, c1, rgba);
}
int lanes() { return int(hn::Lanes(D())); }

#endif
}  // namespace cube3::fast::HWY_NAMESPACE
HWY_AFTER_NAMESPACE();

#if HWY_ONCE
namespace cube3::fast {

const std::vector<SimdKernel>& simd_kernels_built() {
  static const std::vector<SimdKernel> kernels = {
#if HWY_TARGETS & HWY_AVX3_DL
      {"avx512", HWY_AVX3_DL, N_AVX3_DL::render_tile, N_AVX3_DL::lanes},
#endif
#if HWY_TARGETS & HWY_AVX3
      {"avx512", HWY_AVX3, N_AVX3::render_tile, N_AVX3::lanes},
#endif
#if HWY_TARGETS & HWY_AVX2
      {"avx2", HWY_AVX2, N_AVX2::render_tile, N_AVX2::lanes},
#endif
#if HWY_TARGETS & HWY_NEON
      {"neon", HWY_NEON, N_NEON::render_tile, N_NEON::lanes},
#endif
  };
  return kernels;
}

bool cpu_runs(const SimdKernel& k) { return (hwy::SupportedTargets() & k.target) != 0; }

const SimdKernel* choose_simd_kernel(const char* want) {
  int64_t limit = 0;  // the requested target's bit: kernels at or below it (same or narrower)
  if (want) {
    for (const auto& k : simd_kernels_built())
      if (!std::strcmp(k.name, want)) limit = limit ? limit : k.target;
    if (!limit) return nullptr;  // not built for this architecture
  }
  for (const auto& k : simd_kernels_built())
    if (k.target >= limit && cpu_runs(k)) return &k;
  return nullptr;
}

}  // namespace cube3::fast
#endif  // HWY_ONCE
