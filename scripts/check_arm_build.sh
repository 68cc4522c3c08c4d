#!/usr/bin/env bash
# Compiles the SIMD kernels of Google Highway (core_cpp/src/fast/raycast_simd.cpp, the fast
# engine's march; core_cpp/src/mesh/raster_simd.cpp, the projected tetrahedra's spans) for
# 64-bit Arm with Debian's cross compiler, so that the NEON kernels, which no x86 machine
# runs, keep compiling from the tested source (`make cpp-arm`, part of `make test`). Compile
# only: nothing is linked or run. Highway is header-only for this (its headers do not depend
# on the architecture), so the x86 package's headers serve.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cxx="${ARM_CXX:-aarch64-linux-gnu-g++}"
out=build/arm
mkdir -p "$out/include"
ln -sfn /usr/include/hwy "$out/include/hwy"  # not the whole /usr/include: that is x86's libc
# Each Highway source (the volume march and the projected tetrahedra's span kernel) and the
# symbol its NEON kernel must have.
for unit in "fast/raycast_simd:N_NEON::render_tile" "mesh/raster_simd:N_NEON::draw_run"; do
  src="${unit%%:*}" sym="${unit#*:}"
  obj="$out/$(basename "$src").o"
  "$cxx" -std=gnu++20 -O2 -DNDEBUG -Wall -Wextra -Wpedantic -Wno-unused-parameter \
    -Icore_cpp/include -Icore_cpp/src -I"$out/include" -c "core_cpp/src/$src.cpp" -o "$obj"
  syms="$(aarch64-linux-gnu-nm -C "$obj")"  # whole, then grep: no SIGPIPE under pipefail
  if ! grep -q "$sym" <<<"$syms"; then
    echo "check_arm_build: no NEON kernel ($sym) in $obj" >&2
    exit 1
  fi
  echo "check_arm_build: $src.cpp compiles for aarch64 with the NEON kernel ($("$cxx" -dumpfullversion))"
done
