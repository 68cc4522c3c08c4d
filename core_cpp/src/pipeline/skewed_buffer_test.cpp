// 2DSB and Fast Bus [Cube-3 §3.2-3.3]: beam writes and ray reads are conflict-free.
#include "pipeline/skewed_buffer.hpp"

#include <gtest/gtest.h>

#include <random>
#include <set>
#include <vector>

#include "pipeline/fastbus.hpp"

using namespace cube3::sim;

TEST(SkewedBuffer, EveryModuleOncePerRowAndColumn) {
  for (int n : {1, 3, 8, 16, 17}) {
    for (int j = 0; j < n; ++j) {
      std::set<int> row;
      for (int i = 0; i < n; ++i) row.insert(SkewedBuffer::module_of(i + j, j, n));
      EXPECT_EQ(int(row.size()), n);
    }
    for (int i = 0; i < 2 * n; ++i) {
      std::set<int> col;
      for (int j = 0; j < n; ++j) col.insert(SkewedBuffer::module_of(i, j, n));
      EXPECT_EQ(int(col.size()), n);
    }
  }
}

TEST(SkewedBuffer, ShearedBeamsBecomeVerticalRays) {
  // A parallel PRP: beam j (slice j) is sheared by s_j = j (a 45 degree ray); ray r reads
  // column r + ... vertical. Writes and reads go through the conflict-checked accesses.
  std::mt19937 rng(std::random_device{}());
  for (int n : {4, 16, 32}) {
    SkewedBuffer buf(n, 2 * n);
    FastBus bus(n % 16 ? n : n, n % 16 ? 1 : 16);
    std::vector<std::vector<uint16_t>> beams(n, std::vector<uint16_t>(n));
    std::vector<int> shift(n);
    for (int j = 0; j < n; ++j) {
      for (auto& w : beams[j]) w = uint16_t(rng());
      shift[j] = n - 1 - j;  // the ray that starts at a = 0 on slice 0 moves +1 per slice
      bus.transfer(beams[j].data(), n, j, buf, j, shift[j]);
    }
    EXPECT_EQ(bus.beams(), uint64_t(n));
    EXPECT_EQ(buf.row_writes(), uint64_t(n));
    // Discrete ray with a = a0 + j on slice j sits in column a0 + n - 1.
    std::vector<uint16_t> col(n);
    for (int a0 = 0; a0 < n; ++a0) {
      const int i = a0 + n - 1;
      buf.read_column(i, 0, n, col.data());
      for (int j = 0; j < n; ++j) {
        const int a = a0 + j;
        if (a < n) {
          ASSERT_EQ(col[j], beams[j][a]);
        }
      }
    }
  }
}

TEST(SkewedBuffer, OutOfRangeIsAnError) {
  SkewedBuffer buf(4, 8);
  uint16_t w[5] = {0, 0, 0, 0, 0};
  EXPECT_THROW(buf.write_row(4, 0, w, 4), std::out_of_range);
  EXPECT_THROW(buf.write_row(0, 5, w, 4), std::out_of_range);
  EXPECT_THROW(buf.write_row(0, 0, w, 5), std::out_of_range);
  EXPECT_THROW(SkewedBuffer(4, 2), std::invalid_argument);
  EXPECT_THROW(FastBus(20, 16), std::invalid_argument);
}
