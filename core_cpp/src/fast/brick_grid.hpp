// Min-max bricks for empty-space skipping (fast engine, issue 4).
//
// The volume's cells (a cell is the 2x2x2 voxels a tri-linear sample reads) are
// grouped into bricks of kBrick^3 cells. Brick b along an axis covers cells
// [kBrick b, kBrick (b + 1)) and therefore voxels [kBrick b, kBrick (b + 1)]
// (one voxel of overlap with the next brick), so every sample whose cell lies in
// the brick interpolates values within the brick's [vmin, vmax]. The grid depends
// only on the data, not on the view or the transfer function, so it is cached per
// volume and, after a 4D update, only the bricks touching the dirty boxes of the
// new snapshot are rebuilt (VolumeData::dirty relative to parent_version).
#pragma once

#include <cstdint>
#include <memory>
#include <vector>

#include "cube3/thread_pool.hpp"
#include "cube3/types.hpp"
#include "cube3/volume.hpp"

namespace cube3::fast {

constexpr int kBrickShift = 3;
constexpr int kBrick = 1 << kBrickShift;  // cells per brick side

struct BrickGrid {
  int nb[3] = {0, 0, 0};          // bricks per axis (x, y, z)
  std::vector<float> vmin, vmax;  // raw voxel values per brick, index (bz * nby + by) * nbx + bx
  // How fast the data vary in the brick (the double step's estimate, fast/frame.cpp): over its
  // voxels, the largest sum over the axes of |first differences| (d1), and of |second
  // differences| along the axes plus twice the |cross differences| of the cell there (d2; terms
  // reaching out of the volume count 0), in raw units per voxel.
  std::vector<float> d1, d2;
  size_t size() const { return vmin.size(); }
  // Full build from the data.
  void build(const VolumeData& v, ThreadPool& pool);
  // Rebuilds the bricks whose voxels intersect `dirty`; returns how many were rebuilt.
  size_t update(const VolumeData& v, const std::vector<Box>& dirty, ThreadPool& pool);

 private:
  void rebuild(const VolumeData& v, int bx0, int bx1, int by0, int by1, int bz0, int bz1, ThreadPool& pool);
};

// The engine's cache of brick grids, one per volume (by VolumeData::volume_id), each
// for the newest version seen. A device renders one frame at a time, so no locking.
class BrickCache {
 public:
  size_t bytes() const;  // memory held by the cached grids
  // The grid for this snapshot; counters get "bricks_rebuilt".
  const BrickGrid& get(const VolumeData& v, ThreadPool& pool, Counters& counters);

 private:
  struct Entry {
    uint64_t volume_id = 0, version = 0;
    VolumeDesc desc;
    BrickGrid grid;
    uint64_t last_use = 0;
  };
  std::vector<Entry> entries_;
  uint64_t clock_ = 0;
  static constexpr size_t kMaxEntries = 8;
};

}  // namespace cube3::fast
