#include "cube3/volume.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <numeric>
#include <vector>

using namespace cube3;

namespace {
VolumeDesc desc16(int nx, int ny, int nz) {
  VolumeDesc d;
  d.nx = nx, d.ny = ny, d.nz = nz, d.dtype = DType::U16;
  return d;
}

// A random non-empty box inside (nx, ny, nz); rnd(k) gives 0..k-1.
template <class Rnd>
Box random_box(Rnd& rnd, int nx, int ny, int nz) {
  Box b;
  b.x0 = rnd(nx), b.x1 = b.x0 + 1 + rnd(nx - b.x0);
  b.y0 = rnd(ny), b.y1 = b.y0 + 1 + rnd(ny - b.y0);
  b.z0 = rnd(nz), b.z1 = b.z0 + 1 + rnd(nz - b.z0);
  return b;
}

// The brick's data: consecutive values from `value`, also written into the full-volume model.
std::vector<uint16_t> fill_box(const Box& b, int nx, int ny, uint16_t& value, std::vector<uint16_t>& model) {
  std::vector<uint16_t> data;
  for (int z = b.z0; z < b.z1; ++z)
    for (int y = b.y0; y < b.y1; ++y)
      for (int x = b.x0; x < b.x1; ++x) {
        data.push_back(value);
        model[(size_t(z) * ny + y) * nx + x] = value++;
      }
  return data;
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

// Random box writes and commits, with snapshots held now and then (so commits alternate
// between fresh back buffers and the reused spare), against a plain copy of what the
// volume must hold: the back buffer is filled from the front only where no write covers it.
TEST(Volume, RandomWritesMatchAModelWithAndWithoutHeldSnapshots) {
  const int nx = 7, ny = 5, nz = 6;
  Volume v(desc16(nx, ny, nz));
  std::vector<uint16_t> model(size_t(nx) * ny * nz, 0);
  uint32_t state = 12345;
  auto rnd = [&state](int n) {
    state = state * 1664525u + 1013904223u;
    return int((state >> 8) % uint32_t(n));
  };
  std::vector<std::shared_ptr<const VolumeData>> held;
  uint16_t value = 1;
  for (int round = 0; round < 200; ++round) {
    std::vector<uint16_t> next = model;
    const int writes = rnd(4);  // 0 writes: a commit with nothing pending
    for (int w = 0; w < writes; ++w) {
      Box b = random_box(rnd, nx, ny, nz);
      if (rnd(5) == 0) b = Box{0, 0, 0, nx, ny, nz};
      const auto data = fill_box(b, nx, ny, value, next);
      v.write_brick(b, data.data(), data.size() * 2);
    }
    auto before = v.snapshot();
    v.commit();
    if (writes) model = next;
    auto s = v.snapshot();
    for (int z = 0; z < nz; ++z)
      for (int y = 0; y < ny; ++y)
        for (int x = 0; x < nx; ++x)
          ASSERT_EQ(s->at(x, y, z), double(model[(size_t(z) * ny + y) * nx + x]))
              << "round " << round << " voxel " << x << "," << y << "," << z;
    if (rnd(3) == 0) held.push_back(before);  // a render still holding the previous step
    if (held.size() > 2 || rnd(4) == 0) held.clear();
  }
}

TEST(Volume, ConstructedWithDataHoldsOneBuffer) {
  std::vector<uint16_t> data(4 * 3 * 2);
  std::iota(data.begin(), data.end(), 1);
  Volume v(desc16(4, 3, 2), data.data(), data.size() * 2);
  EXPECT_EQ(v.bytes_held(), data.size() * 2);  // no zeroed first state kept as a spare
  auto s = v.snapshot();
  EXPECT_EQ(s->at(3, 2, 1), 24.0);
  ASSERT_EQ(s->dirty.size(), 1u);
  EXPECT_THROW(Volume(desc16(4, 3, 2), data.data(), 47), std::invalid_argument);
  // A time series: the previous front is kept for the next step (two buffers), and a slab
  // write fills the rest of the back buffer from the front.
  std::vector<uint16_t> slab(12, 99);
  v.write_slab(1, 1, slab.data(), slab.size() * 2);
  v.commit();
  s.reset();
  EXPECT_EQ(v.bytes_held(), 2 * data.size() * 2);
  EXPECT_EQ(v.snapshot()->at(3, 2, 0), 12.0);
  EXPECT_EQ(v.snapshot()->at(3, 2, 1), 99.0);
}

TEST(Volume, CommittedBuffersMatchAModelMixedWithBrickWrites) {
  const int nx = 6, ny = 4, nz = 5;
  const size_t n = size_t(nx) * ny * nz;
  Volume v(desc16(nx, ny, nz));
  std::vector<uint16_t> model(n, 0);
  uint32_t state = 777;
  auto rnd = [&state](int k) {
    state = state * 1664525u + 1013904223u;
    return int((state >> 8) % uint32_t(k));
  };
  std::vector<std::shared_ptr<const VolumeData>> held;                               // renders
  std::vector<std::pair<std::shared_ptr<std::byte[]>, std::vector<uint16_t>>> kept;  // callers' buffers
  uint16_t value = 1;
  for (int round = 0; round < 300; ++round) {
    auto before = v.snapshot();
    if (rnd(2) == 0) {    // a whole step through take_buffer / commit_buffer
      if (rnd(4) == 0) {  // a brick written but superseded: commit_buffer drops it
        std::vector<uint16_t> one(1, 60000);
        v.write_brick(Box{0, 0, 0, 1, 1, 1}, one.data(), 2);
      }
      auto buf = v.take_buffer();
      ASSERT_EQ(reinterpret_cast<uintptr_t>(buf.get()) % 4096, 0u);
      for (const auto& k : kept) ASSERT_NE(k.first.get(), buf.get()) << "a held buffer was handed out again";
      for (const auto& h : held) ASSERT_NE(static_cast<const void*>(h->data()), static_cast<const void*>(buf.get()));
      auto* p = reinterpret_cast<uint16_t*>(buf.get());
      for (size_t i = 0; i < n; ++i) model[i] = p[i] = value++;
      const uint64_t version = v.snapshot()->version;
      v.commit_buffer(buf);
      EXPECT_EQ(v.snapshot()->version, version + 1);
      if (rnd(3) == 0) kept.emplace_back(buf, model);  // the caller still reads it (a recorder)
    } else {
      const Box b = random_box(rnd, nx, ny, nz);
      const auto data = fill_box(b, nx, ny, value, model);
      v.write_brick(b, data.data(), data.size() * 2);
      v.commit();
    }
    auto s = v.snapshot();
    for (size_t i = 0; i < n; ++i) ASSERT_EQ(s->as<uint16_t>()[i], model[i]) << "round " << round << " voxel " << i;
    for (const auto& k : kept)
      ASSERT_EQ(std::memcmp(k.first.get(), k.second.data(), n * 2), 0) << "a held buffer changed, round " << round;
    if (rnd(3) == 0) held.push_back(before);
    if (held.size() > 2 || rnd(4) == 0) held.clear();
    if (kept.size() > 2 || rnd(3) == 0) kept.clear();
  }
  EXPECT_THROW(v.commit_buffer(nullptr), std::invalid_argument);
}
