#include "cube3/volume.hpp"

#include <gtest/gtest.h>

#include <numeric>
#include <vector>

using namespace cube3;

namespace {
VolumeDesc desc16(int nx, int ny, int nz) {
  VolumeDesc d;
  d.nx = nx, d.ny = ny, d.nz = nz, d.dtype = DType::U16;
  return d;
}
}  // namespace

TEST(Volume, WritesAreInvisibleUntilCommit) {
  Volume v(desc16(4, 3, 2));
  std::vector<uint16_t> data(24);
  std::iota(data.begin(), data.end(), 1);
  auto before = v.snapshot();
  v.write(data.data(), data.size() * 2);
  EXPECT_EQ(v.snapshot()->at(3, 2, 1), 0.0);  // still the old step
  v.commit();
  auto after = v.snapshot();
  EXPECT_EQ(after->at(3, 2, 1), 24.0);
  EXPECT_EQ(after->version, before->version + 1);
  EXPECT_EQ(before->at(3, 2, 1), 0.0);  // a held snapshot never changes
}

TEST(Volume, SlabPatchKeepsTheRestAndRecordsDirtyBox) {
  Volume v(desc16(4, 3, 5));
  std::vector<uint16_t> full(60, 7);
  v.write(full.data(), 120);
  v.commit();
  std::vector<uint16_t> slab(2 * 12, 9);
  v.write_slab(2, 2, slab.data(), slab.size() * 2);
  v.commit();
  auto s = v.snapshot();
  EXPECT_EQ(s->at(0, 0, 1), 7.0);
  EXPECT_EQ(s->at(0, 0, 2), 9.0);
  EXPECT_EQ(s->at(3, 2, 3), 9.0);
  EXPECT_EQ(s->at(0, 0, 4), 7.0);
  ASSERT_EQ(s->dirty.size(), 1u);
  EXPECT_EQ(s->dirty[0].z0, 2);
  EXPECT_EQ(s->dirty[0].z1, 4);
  // A third step reuses the spare buffer and must carry the slab over.
  std::vector<uint16_t> brick(1, 5);
  v.write_brick(Box{0, 0, 0, 1, 1, 1}, brick.data(), 2);
  v.commit();
  s = v.snapshot();
  EXPECT_EQ(s->at(0, 0, 0), 5.0);
  EXPECT_EQ(s->at(0, 0, 2), 9.0);
  EXPECT_EQ(s->at(1, 0, 0), 7.0);
}

TEST(Volume, BadWritesThrowAndLoseNothing) {
  Volume v(desc16(4, 3, 2));
  std::vector<uint16_t> data(24, 3);
  v.write(data.data(), 48);
  v.commit();
  EXPECT_THROW(v.write(data.data(), 47), std::invalid_argument);
  EXPECT_THROW(v.write_slab(1, 2, data.data(), 48), std::invalid_argument);
  EXPECT_THROW(v.write_brick(Box{0, 0, 0, 5, 1, 1}, data.data(), 10), std::invalid_argument);
  v.commit();
  EXPECT_EQ(v.snapshot()->at(1, 1, 1), 3.0);
}

TEST(Volume, RejectsBadDims) {
  EXPECT_THROW(Volume(desc16(0, 3, 2)), std::invalid_argument);
  EXPECT_THROW(Volume(desc16(-1, 3, 2)), std::invalid_argument);
  EXPECT_THROW(Volume(desc16(100000, 100000, 100000)), std::invalid_argument);
}
