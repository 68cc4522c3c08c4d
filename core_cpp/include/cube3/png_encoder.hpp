// The PNG encoder of lossless frames: 8-bit straight-alpha RGBA, every row Up-filtered (the
// difference to the row above: rendered frames are smooth vertically and mostly empty),
// one zlib stream compressed by libdeflate. A frame of the renderers (premultiplied float
// RGBA) is converted to straight alpha in the same pass that filters it.
#pragma once

#include <cstdint>
#include <string>

namespace cube3 {

// libdeflate's levels: 1 is the fastest (a dense 512^2 frame in ~4 ms), 12 the smallest.
constexpr int kPngDefaultLevel = 1;

// An (height x width) image of premultiplied float RGBA (4 floats a pixel, rows top to
// bottom) as a PNG of straight alpha: alpha a = clamp(A, 0, 1), colour c = clamp(C / a, 0, 1)
// (0 where a = 0), each stored as round-half-up(255 x). NaN counts as 0.
std::string encode_png_premultiplied(const float* rgba, int width, int height, int level = kPngDefaultLevel);
// The same of 8-bit straight-alpha RGBA (4 bytes a pixel), stored as it is.
std::string encode_png_rgba8(const uint8_t* rgba, int width, int height, int level = kPngDefaultLevel);

}  // namespace cube3
