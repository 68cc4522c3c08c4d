#!/usr/bin/env bash
# Compiles the fast engine's SIMD kernels (core_cpp/src/fast/raycast_simd.cpp, Google Highway)
# for 64-bit Arm with Debian's cross compiler, so that the NEON kernel, which no x86 machine
# runs, keeps compiling from the tested source (`make cpp-arm`, part of `make test`). Compile
# only: nothing is linked or run. Highway is header-only for this (its headers do not depend
# on the architecture), so the x86 package's headers serve.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
cxx="${ARM_CXX:-aarch64-linux-gnu-g++}"
out=build/arm
mkdir -p "$out/include"
ln -sfn /usr/include/hwy "$out/include/hwy"  # not the whole /usr/include: that is x86's libc
"$cxx" -std=gnu++20 -O2 -DNDEBUG -Wall -Wextra -Wpedantic -Wno-unused-parameter \
  -Icore_cpp/include -Icore_cpp/src -I"$out/include" -c core_cpp/src/fast/raycast_simd.cpp -o "$out/raycast_simd.o"
# The table must hold the NEON kernel.
syms="$(aarch64-linux-gnu-nm -C "$out/raycast_simd.o")"
if ! grep -q "N_NEON::render_tile" <<<"$syms"; then
  echo "check_arm_build: no NEON kernel in $out/raycast_simd.o" >&2
  exit 1
fi
echo "check_arm_build: raycast_simd.cpp compiles for aarch64 with the NEON kernel ($("$cxx" -dumpfullversion))"
