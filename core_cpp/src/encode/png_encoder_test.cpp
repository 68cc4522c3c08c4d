// The PNG encoder against a decoder written here from the PNG specification (chunks and
// their CRC-32, the zlib stream through libdeflate's decompressor, the Up filter undone),
// and the straight-alpha conversion against its definition in double precision.
#include "cube3/png_encoder.hpp"

#include <gtest/gtest.h>
#include <libdeflate.h>

#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

using namespace cube3;

namespace {

uint32_t be32(const std::string& s, size_t at) {
  auto b = [&](size_t i) { return uint32_t(uint8_t(s[at + i])); };
  return b(0) << 24 | b(1) << 16 | b(2) << 8 | b(3);
}

struct Decoded {
  int width = 0, height = 0;
  std::vector<uint8_t> rgba;
};

// Chunks in order IHDR, IDAT, IEND, each CRC checked; rows unfiltered (any of the five
// filters, so the test does not assume which one the encoder chose).
Decoded decode(const std::string& png) {
  EXPECT_EQ(png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  Decoded d;
  std::string idat;
  std::vector<std::string> types;
  for (size_t at = 8; at < png.size();) {
    uint32_t n = be32(png, at);
    std::string type = png.substr(at + 4, 4);
    types.push_back(type);
    const auto* body = reinterpret_cast<const uint8_t*>(png.data() + at + 8);
    uint32_t crc = libdeflate_crc32(libdeflate_crc32(0, type.data(), 4), body, n);
    EXPECT_EQ(be32(png, at + 8 + n), crc) << type;
    if (type == "IHDR") {
      d.width = int(be32(png, at + 8));
      d.height = int(be32(png, at + 12));
      EXPECT_EQ(body[8], 8);   // bit depth
      EXPECT_EQ(body[9], 6);   // RGBA
      EXPECT_EQ(body[12], 0);  // no interlace
    } else if (type == "IDAT") {
      idat.append(reinterpret_cast<const char*>(body), n);
    }
    at += 12 + n;
  }
  EXPECT_EQ(types.front(), "IHDR");
  EXPECT_EQ(types.back(), "IEND");
  const size_t row = size_t(d.width) * 4, stride = row + 1;
  std::vector<uint8_t> raw(stride * size_t(d.height));
  libdeflate_decompressor* z = libdeflate_alloc_decompressor();
  size_t got = 0;
  EXPECT_EQ(libdeflate_zlib_decompress(z, idat.data(), idat.size(), raw.data(), raw.size(), &got), LIBDEFLATE_SUCCESS);
  libdeflate_free_decompressor(z);
  EXPECT_EQ(got, raw.size());
  d.rgba.assign(row * size_t(d.height), 0);
  for (int y = 0; y < d.height; ++y) {
    const uint8_t* f = raw.data() + stride * size_t(y);
    uint8_t* out = d.rgba.data() + row * size_t(y);
    const uint8_t* up = y ? out - row : nullptr;
    for (size_t i = 0; i < row; ++i) {
      int a = i >= 4 ? out[i - 4] : 0, b = up ? up[i] : 0, c = (up && i >= 4) ? up[i - 4] : 0;
      int p = a + b - c, pa = std::abs(p - a), pb = std::abs(p - b), pc = std::abs(p - c);
      int pred[5] = {0, a, b, (a + b) / 2, pa <= pb && pa <= pc ? a : (pb <= pc ? b : c)};
      EXPECT_LE(f[0], 4);
      out[i] = uint8_t(f[1 + i] + pred[f[0] <= 4 ? f[0] : 0]);
    }
  }
  return d;
}

// The definition: straight colour C / A of the clamped alpha, in double.
int expected_byte(double premultiplied, double alpha, bool is_alpha) {
  if (std::isnan(alpha)) alpha = 0;
  double a = std::min(1.0, std::max(0.0, alpha));
  double v = is_alpha ? a : (a > 0 ? premultiplied / a : 0.0);
  if (std::isnan(v)) v = 0;
  return int(std::floor(std::min(1.0, std::max(0.0, v)) * 255.0 + 0.5));
}

}  // namespace

TEST(PngEncoder, Rgba8RoundTripsExactlyAtEveryLevel) {
  std::mt19937 rng(11);
  for (int trial = 0; trial < 12; ++trial) {
    int w = 1 + int(rng() % 97), h = 1 + int(rng() % 61);
    std::vector<uint8_t> img(size_t(w) * h * 4);
    for (auto& v : img) v = uint8_t(rng() % 4 ? rng() : 0);
    int level = 1 + trial % 12;
    Decoded d = decode(encode_png_rgba8(img.data(), w, h, level));
    ASSERT_EQ(d.width, w);
    ASSERT_EQ(d.height, h);
    EXPECT_EQ(d.rgba, img) << "level " << level;
  }
}

TEST(PngEncoder, PremultipliedFloatIsStoredAsStraightAlphaWithinRounding) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  const int w = 53, h = 37;
  std::vector<float> img(size_t(w) * h * 4);
  for (size_t p = 0; p < img.size(); p += 4) {
    float a = u(rng);
    for (int c = 0; c < 3; ++c) img[p + c] = u(rng) * a;
    img[p + 3] = a;
  }
  for (int x = 0; x < w; ++x) {  // transparent, opaque, out of range and NaN pixels
    float* t = &img[size_t(4) * x];
    t[0] = t[1] = t[2] = t[3] = 0.0f;
    float* o = &img[size_t(4) * (w + x)];
    o[3] = 1.0f;
    float* r = &img[size_t(4) * (2 * w + x)];
    r[0] = 2.0f, r[1] = -0.5f, r[2] = std::numeric_limits<float>::quiet_NaN(), r[3] = 1.5f;
  }
  img[size_t(4) * (3 * w) + 3] = std::numeric_limits<float>::quiet_NaN();
  Decoded d = decode(encode_png_premultiplied(img.data(), w, h));
  ASSERT_EQ(d.width, w);
  for (size_t p = 0; p < img.size(); p += 4)
    for (int c = 0; c < 4; ++c) {
      int want = expected_byte(img[p + c], img[p + 3], c == 3);
      EXPECT_NEAR(int(d.rgba[p + c]), want, c == 3 ? 0 : 1) << "pixel " << p / 4 << " channel " << c;
    }
  EXPECT_EQ(d.rgba[4 * size_t(2 * w) + 0], 255);  // colour above alpha: clamped
  EXPECT_EQ(d.rgba[4 * size_t(2 * w) + 1], 0);
  EXPECT_EQ(d.rgba[4 * size_t(2 * w) + 2], 0);  // NaN colour: 0
  EXPECT_EQ(d.rgba[4 * size_t(2 * w) + 3], 255);
  EXPECT_EQ(d.rgba[4 * size_t(3 * w) + 3], 0);  // NaN alpha: transparent
}

TEST(PngEncoder, RefusesSizesAndLevelsNamingThem) {
  uint8_t px[4] = {};
  EXPECT_THROW(encode_png_rgba8(px, 0, 1), std::invalid_argument);
  EXPECT_THROW(encode_png_rgba8(px, 1, -3), std::invalid_argument);
  EXPECT_THROW(encode_png_rgba8(px, 1 << 15, 1 << 14), std::invalid_argument);
  try {
    encode_png_rgba8(px, 1, 1, 13);
    FAIL() << "level 13 accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("level must be 1 to 12"), std::string::npos) << e.what();
  }
}
