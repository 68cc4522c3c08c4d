#include "cube3/crc32c.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <vector>

#include "crc32c_tables.hpp"

using namespace cube3;

namespace {
uint32_t reference(const unsigned char* p, size_t n, uint32_t crc = 0) {  // bit at a time
  uint32_t c = ~crc;
  for (size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = c & 1 ? (c >> 1) ^ crc::kPoly : c >> 1;
  }
  return ~c;
}
}  // namespace

TEST(Crc32c, KnownValue) {
  const char* s = "123456789";
  EXPECT_EQ(crc32c(s, 9), 0xe3069283u);  // the CRC-32C check value
  EXPECT_EQ(crc32c(s, 0), 0u);
}

TEST(Crc32c, RandomLengthsOffsetsAndContinuationsMatchTheBitwiseReference) {
  std::mt19937_64 rng(std::random_device{}());
  std::vector<unsigned char> src(5 * crc::kLong + 333), dst(src.size() + 16);
  for (auto& b : src) b = static_cast<unsigned char>(rng());
  const size_t sizes[] = {
      0, 1, 7, 8, 9, 100, 3 * crc::kLong - 1, 3 * crc::kLong, 3 * crc::kLong + 5, 4 * crc::kLong + 17};
  for (int round = 0; round < 40; ++round) {
    const size_t n = round < 10 ? sizes[round] : size_t(rng() % (src.size() - 8));
    const size_t off = size_t(rng() % 8), doff = size_t(rng() % 8);
    const uint32_t start = round % 3 ? uint32_t(rng()) : 0u;
    const uint32_t want = reference(src.data() + off, n, start);
    EXPECT_EQ(crc32c(src.data() + off, n, start), want) << "n " << n;
    std::fill(dst.begin(), dst.end(), 0xAB);
    EXPECT_EQ(copy_crc32c(dst.data() + doff, src.data() + off, n, start), want) << "n " << n;
    EXPECT_EQ(std::memcmp(dst.data() + doff, src.data() + off, n), 0);
    EXPECT_EQ(dst[doff + n], 0xAB);  // nothing written past the end
    if (doff) {
      EXPECT_EQ(dst[doff - 1], 0xAB);
    }
    const size_t cut = n ? size_t(rng() % n) : 0;  // in two parts
    EXPECT_EQ(crc32c(src.data() + off + cut, n - cut, crc32c(src.data() + off, cut, start)), want);
  }
}
