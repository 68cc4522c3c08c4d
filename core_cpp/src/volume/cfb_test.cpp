// CFB [Cube-3 §3.1]: every beam along every axis touches each module at most once,
// for several module counts and for non-cubic volumes; words round-trip.
#include "volume/cfb.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <memory>
#include <random>
#include <set>
#include <vector>

using namespace cube3;
using namespace cube3::sim;

namespace {
std::shared_ptr<const VolumeData> make_volume(int nx, int ny, int nz, std::vector<uint16_t>& data) {
  VolumeDesc d;
  d.nx = nx, d.ny = ny, d.nz = nz, d.dtype = DType::U16;
  Volume v(d);
  std::mt19937 rng(std::random_device{}());
  data.resize(d.voxels());
  for (auto& w : data) w = uint16_t(rng());
  v.write(data.data(), data.size() * 2);
  v.commit();
  return v.snapshot();
}
}  // namespace

TEST(CFB, ModuleFormulaIsThePapers) {
  EXPECT_EQ(CFB::module_of(1, 2, 3, 4), 2);
  EXPECT_EQ(CFB::module_of(511, 511, 511, 512), (3 * 511) % 512);
}

TEST(CFB, BeamsAreConflictFreeForSeveralN) {
  // Cubic volumes n^3 with m = 1 (n modules exactly) and with the bus rounding m = 16.
  for (int n : {1, 2, 3, 5, 8, 13, 16}) {
    for (int m : {1, 16}) {
      std::vector<uint16_t> data;
      auto snap = make_volume(n, n, n, data);
      CFB cfb(*snap, m);
      std::vector<uint16_t> beam(n);
      std::vector<int> mods(n);
      for (int axis = 0; axis < 3; ++axis)
        for (int p = 0; p < n; ++p)
          for (int q = 0; q < n; ++q) {
            cfb.fetch_beam(axis, p, q, beam.data(), mods.data());
            std::set<int> seen(mods.begin(), mods.end());
            ASSERT_EQ(int(seen.size()), n) << "n=" << n << " axis=" << axis;
            if (m == 1) {
              ASSERT_EQ(cfb.modules(), n);  // exactly once: every module
            }
          }
      EXPECT_EQ(cfb.beams_fetched(), uint64_t(3 * n * n));
    }
  }
}

TEST(CFB, NonCubicVolumesRoundTripAndStayConflictFree) {
  const int shapes[][3] = {{7, 3, 12}, {16, 5, 2}, {1, 9, 4}, {20, 17, 33}};
  for (auto& s : shapes) {
    std::vector<uint16_t> data;
    auto snap = make_volume(s[0], s[1], s[2], data);
    CFB cfb(*snap, 16);
    EXPECT_EQ(cfb.modules() % 16, 0);
    EXPECT_GE(cfb.modules(), std::max({s[0], s[1], s[2]}));
    for (int z = 0; z < s[2]; ++z)
      for (int y = 0; y < s[1]; ++y)
        for (int x = 0; x < s[0]; ++x) ASSERT_EQ(cfb.word(x, y, z), data[(size_t(z) * s[1] + y) * s[0] + x]);
    for (int axis = 0; axis < 3; ++axis) {
      const int o1 = axis == 0 ? 1 : 0, o2 = axis == 2 ? 1 : 2;
      std::vector<uint16_t> beam(s[axis]);
      std::vector<int> mods(s[axis]);
      for (int p = 0; p < s[o1]; ++p)
        for (int q = 0; q < s[o2]; ++q) {
          cfb.fetch_beam(axis, p, q, beam.data(), mods.data());
          ASSERT_EQ(std::set<int>(mods.begin(), mods.end()).size(), size_t(s[axis]));
          int c[3];
          c[o1] = p, c[o2] = q;
          for (int t = 0; t < s[axis]; ++t) {
            c[axis] = t;
            ASSERT_EQ(beam[t], data[(size_t(c[2]) * s[1] + c[1]) * s[0] + c[0]]);
          }
        }
    }
  }
}

TEST(CFB, BadBeamIsAnError) {
  std::vector<uint16_t> data;
  auto snap = make_volume(4, 4, 4, data);
  CFB cfb(*snap);
  uint16_t out[4];
  EXPECT_THROW(cfb.fetch_beam(3, 0, 0, out), std::invalid_argument);
  EXPECT_THROW(cfb.fetch_beam(0, 4, 0, out), std::invalid_argument);
}

TEST(CFB, FlatVolumesDoNotWasteModuleMemory) {
  // A 64 x 48 x 2 volume: n = 64 modules; addressing by (y, z) keeps each module at
  // 48 * 2 words, so the CFB holds 64 * 96 words for 6144 voxels (no n / nz blow-up).
  std::vector<uint16_t> data;
  auto snap = make_volume(64, 48, 2, data);
  CFB cfb(*snap, 16);
  EXPECT_EQ(cfb.modules(), 64);
  for (int z = 0; z < 2; ++z)
    for (int y = 0; y < 48; ++y)
      for (int x = 0; x < 64; ++x) {
        ASSERT_LT(cfb.address(x, y, z), size_t(96));
        ASSERT_EQ(cfb.word(x, y, z), data[(size_t(z) * 48 + y) * 64 + x]);
      }
}

TEST(CFB, ReadPortsCountSeparatelyAndReadTheSameWords) {
  // The sim's threads read the CFB through ports (conflict bookkeeping and counters each).
  std::vector<uint16_t> data;
  auto snap = make_volume(20, 12, 9, data);
  CFB cfb(*snap, 16);
  CFB::Port p1, p2;
  std::vector<uint16_t> a(20), b(20), c(20);
  for (int z = 0; z < 9; ++z)
    for (int y = 0; y < 12; ++y) {
      cfb.fetch_beam(0, y, z, a.data());
      cfb.fetch_beam(p1, 0, y, z, b.data());
      if (z % 2) {
        cfb.fetch_beam(p2, 0, y, z, c.data());
        EXPECT_EQ(a, c);
      }
      ASSERT_EQ(a, b);
      for (int x = 0; x < 20; ++x) ASSERT_EQ(a[x], data[(size_t(z) * 12 + y) * 20 + x]);
    }
  EXPECT_EQ(cfb.beams_fetched(), 108u);
  EXPECT_EQ(p1.beams, 108u);
  EXPECT_EQ(p1.voxels, 108u * 20);
  EXPECT_EQ(p2.beams, 48u);
  EXPECT_THROW(cfb.fetch_beam(p1, 1, 20, 0, b.data()), std::invalid_argument);
}
