#!/usr/bin/env bash
# System packages the build and tests need (Debian). Installs only what is missing.
set -euo pipefail
need=()
command -v mpirun >/dev/null || need+=(openmpi-bin libopenmpi-dev)
command -v cmake >/dev/null || need+=(cmake)
command -v ninja >/dev/null || need+=(ninja-build)
command -v g++ >/dev/null || need+=(g++)
command -v go >/dev/null || need+=(golang-go)
command -v npm >/dev/null || need+=(nodejs npm)  # the Node.js conformance client (tests/node_conformance)
python3 -c "import venv, ensurepip" 2>/dev/null || need+=(python3-venv)
# Debian's Chromium: the browser viewer's end-to-end test drives it (playwright, never a downloaded browser).
command -v chromium >/dev/null || need+=(chromium)
[ -f /usr/include/gtest/gtest.h ] || need+=(libgtest-dev)
# Google Highway: the fast engine's SIMD kernels (one source for AVX2, AVX-512, NEON).
[ -f /usr/include/hwy/highway.h ] || need+=(libhwy-dev)
# libdeflate: the PNG encoder of lossless frames (core_cpp/src/encode).
[ -f /usr/include/libdeflate.h ] || need+=(libdeflate-dev)
# The Arm cross compiler: `make cpp-arm` compiles the NEON kernel that no x86 machine runs.
command -v aarch64-linux-gnu-g++ >/dev/null || need+=(g++-aarch64-linux-gnu)
# The gmsh wheel (meshes with cavities for the mesh tests and `cube3 bench mesh`) links these X/GL libraries.
for lib in libGLU.so.1:libglu1-mesa libXcursor.so.1:libxcursor1 libXinerama.so.1:libxinerama1 libXft.so.2:libxft2; do
  ldconfig -p 2>/dev/null | grep -q "${lib%%:*}" || need+=("${lib##*:}")
done
[ -n "$(ls /usr/lib/x86_64-linux-gnu/libgtest.a /usr/lib/*/libgtest.a 2>/dev/null)" ] || need+=(libgtest-dev)
if [ ${#need[@]} -gt 0 ]; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO=sudo
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
fi
