// The fast engine's SIMD kernels (fast/raycast_simd.cpp): one ray march (fast/march-inl.h)
// compiled by Google Highway for every instruction set of the build's architecture
// (x86: AVX2, AVX-512; Arm: NEON), chosen at run time from what the CPU has.
#pragma once

#include <cstdint>
#include <vector>

#include "fast/frame.hpp"

namespace cube3::fast {

using TileKernel = double (*)(const Frame& f, int r0, int r1, int c0, int c1, float* rgba);

struct SimdKernel {
  const char* name;  // CUBE3_FAST_KERNEL's name for it: avx512, avx2, neon
  int64_t target;    // its Highway target bit (HWY_AVX2, ...)
  TileKernel run;    // renders rows / columns [r0, r1) x [c0, c1); returns the samples taken
  int (*lanes)();    // rays per packet
};

// The kernels this build has, best first (a lower Highway target bit is a wider or newer ISA).
const std::vector<SimdKernel>& simd_kernels_built();

// Whether this CPU runs the kernel (Highway's runtime detection).
bool cpu_runs(const SimdKernel& k);

// The best kernel this CPU runs at or below `want` (a name above; nullptr: the best of all),
// or nullptr when there is none (the scalar kernel renders).
const SimdKernel* choose_simd_kernel(const char* want);

}  // namespace cube3::fast
