// Runtime (dtype, mode, shading) -> compile-time kernel instance, shared by the
// scalar and SIMD kernels: Tile<T, M, SHADE>::run(frame, r0, r1, c0, c1, rgba).
#pragma once

#include <cstdint>

#include "fast/frame.hpp"

namespace cube3::fast {

template <template <class, Mode, bool> class Tile, class T>
double dispatch_mode(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  switch (f.mode) {
    case Mode::Composite:
      return f.shade ? Tile<T, Mode::Composite, true>::run(f, r0, r1, c0, c1, rgba)
                     : Tile<T, Mode::Composite, false>::run(f, r0, r1, c0, c1, rgba);
    case Mode::Mip: return Tile<T, Mode::Mip, false>::run(f, r0, r1, c0, c1, rgba);
    case Mode::Minip: return Tile<T, Mode::Minip, false>::run(f, r0, r1, c0, c1, rgba);
    case Mode::Xray: return Tile<T, Mode::Xray, false>::run(f, r0, r1, c0, c1, rgba);
    case Mode::DepthCue: return Tile<T, Mode::DepthCue, false>::run(f, r0, r1, c0, c1, rgba);
    case Mode::FirstOpaque:
      return f.shade ? Tile<T, Mode::FirstOpaque, true>::run(f, r0, r1, c0, c1, rgba)
                     : Tile<T, Mode::FirstOpaque, false>::run(f, r0, r1, c0, c1, rgba);
  }
  return 0;
}

template <template <class, Mode, bool> class Tile>
double dispatch(const Frame& f, int r0, int r1, int c0, int c1, float* rgba) {
  switch (f.dtype) {
    case DType::U8: return dispatch_mode<Tile, uint8_t>(f, r0, r1, c0, c1, rgba);
    case DType::U16: return dispatch_mode<Tile, uint16_t>(f, r0, r1, c0, c1, rgba);
    case DType::F32: return dispatch_mode<Tile, float>(f, r0, r1, c0, c1, rgba);
  }
  return 0;
}

}  // namespace cube3::fast
