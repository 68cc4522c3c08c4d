// The PNG encoder of lossless frames (cube3/png_encoder.hpp).
//
// Layout of the file (PNG 1.2): signature, IHDR (8-bit RGBA, no interlace), one IDAT holding
// the zlib stream of the filtered rows (a filter byte, 2 = Up, then 4 w bytes), IEND. Every
// row is Up-filtered: the first row's "row above" is zeros, so it is stored as it is.
// libdeflate compresses the whole buffer in one call (no streaming), about 2.5x faster than
// zlib at its level 1 on rendered frames, and smaller (measured in docs/service.md).
#include "cube3/png_encoder.hpp"

#include <libdeflate.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <stdexcept>
#include <vector>

namespace cube3 {
namespace {

void check_size(int width, int height) {
  if (width <= 0 || height <= 0)
    throw std::invalid_argument("a PNG needs a positive width and height, not " + std::to_string(width) + " x " +
                                std::to_string(height));
  // PNG allows 2^31 - 1 per side; one IDAT chunk holds at most 2^31 - 1 bytes.
  if (int64_t(width) * height > (int64_t(1) << 28))
    throw std::invalid_argument("a PNG frame of " + std::to_string(width) + " x " + std::to_string(height) +
                                " pixels is larger than this encoder's limit of 2^28 pixels");
}

void put_u32(std::string& out, uint32_t v) {
  const char b[4] = {char(v >> 24), char(v >> 16), char(v >> 8), char(v)};
  out.append(b, 4);
}

// A chunk: length, type, body, CRC-32 of type and body.
void put_chunk(std::string& out, const char type[4], const uint8_t* body, size_t n) {
  put_u32(out, uint32_t(n));
  out.append(type, 4);
  if (n) out.append(reinterpret_cast<const char*>(body), n);
  uint32_t crc = libdeflate_crc32(0, type, 4);
  put_u32(out, n ? libdeflate_crc32(crc, body, n) : crc);
}

struct CompressorDeleter {
  void operator()(libdeflate_compressor* c) const { libdeflate_free_compressor(c); }
};

// One compressor per thread and level: its allocation (~1 MB of tables at level 1) would
// otherwise be a fifth of a small frame's encode.
libdeflate_compressor* compressor(int level) {
  if (level < 1 || level > 12)
    throw std::invalid_argument("the PNG compression level must be 1 to 12 (libdeflate's), not " +
                                std::to_string(level));
  thread_local std::unique_ptr<libdeflate_compressor, CompressorDeleter> cached;
  thread_local int cached_level = 0;
  if (!cached || cached_level != level) {
    cached.reset(libdeflate_alloc_compressor(level));
    if (!cached) throw std::bad_alloc();
    cached_level = level;
  }
  return cached.get();
}

// The file around filtered rows `raw` (height rows of 1 + 4 width bytes).
std::string png_file(const std::vector<uint8_t>& raw, int width, int height, int level) {
  libdeflate_compressor* c = compressor(level);
  std::vector<uint8_t> z(libdeflate_zlib_compress_bound(c, raw.size()));
  size_t zn = libdeflate_zlib_compress(c, raw.data(), raw.size(), z.data(), z.size());
  if (zn == 0) throw std::runtime_error("libdeflate could not compress a PNG frame (its output bound was too small)");

  std::string out;
  out.reserve(zn + 64);
  out.append("\x89PNG\r\n\x1a\n", 8);
  uint8_t ihdr[13] = {};
  for (int i = 0; i < 4; ++i) {
    ihdr[i] = uint8_t(uint32_t(width) >> (24 - 8 * i));
    ihdr[4 + i] = uint8_t(uint32_t(height) >> (24 - 8 * i));
  }
  ihdr[8] = 8;  // bits per channel
  ihdr[9] = 6;  // colour type: RGBA; compression, filter method and interlace stay 0
  put_chunk(out, "IHDR", ihdr, sizeof ihdr);
  put_chunk(out, "IDAT", z.data(), zn);
  put_chunk(out, "IEND", nullptr, 0);
  return out;
}

// round-half-up(255 x) of x clamped to [0, 255] first; NaN -> 0. The clamp sits between the
// multiply and the add, so no compiler fuses them: the same float rounding as numpy's.
inline uint8_t to_byte(float scaled) {
  float v = scaled > 0.0f ? (scaled < 255.0f ? scaled : 255.0f) : 0.0f;
  return uint8_t(v + 0.5f);
}

}  // namespace

std::string encode_png_rgba8(const uint8_t* rgba, int width, int height, int level) {
  check_size(width, height);
  const size_t row = size_t(width) * 4, stride = row + 1;
  std::vector<uint8_t> raw(stride * size_t(height));
  for (int y = 0; y < height; ++y) {
    uint8_t* out = raw.data() + stride * size_t(y);
    const uint8_t* cur = rgba + row * size_t(y);
    out[0] = 2;  // Up
    if (y == 0) {
      std::memcpy(out + 1, cur, row);
    } else {
      const uint8_t* above = cur - row;
      for (size_t i = 0; i < row; ++i) out[1 + i] = uint8_t(cur[i] - above[i]);
    }
  }
  return png_file(raw, width, height, level);
}

std::string encode_png_premultiplied(const float* rgba, int width, int height, int level) {
  check_size(width, height);
  const size_t row = size_t(width) * 4, stride = row + 1;
  std::vector<uint8_t> raw(stride * size_t(height));
  std::vector<uint8_t> rows[2] = {std::vector<uint8_t>(row, 0), std::vector<uint8_t>(row, 0)};
  for (int y = 0; y < height; ++y) {
    const float* src = rgba + row * size_t(y);
    uint8_t* cur = rows[y & 1].data();
    const uint8_t* above = rows[(y + 1) & 1].data();  // zeros for the first row
    for (int x = 0; x < width; ++x) {
      const float* p = src + 4 * x;
      float a = p[3] > 0.0f ? (p[3] < 1.0f ? p[3] : 1.0f) : 0.0f;  // NaN -> 0
      float inv = a > 0.0f ? 255.0f / a : 0.0f;
      cur[4 * x + 0] = to_byte(p[0] * inv);
      cur[4 * x + 1] = to_byte(p[1] * inv);
      cur[4 * x + 2] = to_byte(p[2] * inv);
      cur[4 * x + 3] = to_byte(a * 255.0f);
    }
    uint8_t* out = raw.data() + stride * size_t(y);
    out[0] = 2;  // Up
    for (size_t i = 0; i < row; ++i) out[1 + i] = uint8_t(cur[i] - above[i]);
  }
  return png_file(raw, width, height, level);
}

}  // namespace cube3
