// Volume memory on the device: the Cubic Frame Buffer as seen by the host.
//
// A Volume is double-buffered [DESIGN §3]: writes (whole volume, a slab of
// cross-sections, or a brick) go to a back buffer and become visible only at
// commit(), so a frame never sees a half-written time step. Renders take a
// snapshot (a shared_ptr to immutable data) that stays valid while they run.
// Each snapshot records the boxes that changed since the previous one, so an
// engine can rebuild only the dirty parts of its acceleration structures.
#pragma once

#include <condition_variable>
#include <cstddef>
#include <memory>
#include <mutex>
#include <vector>

#include "cube3/types.hpp"

namespace cube3 {

struct Box {  // voxel index box [x0, x1) x [y0, y1) x [z0, z1)
  int x0 = 0, y0 = 0, z0 = 0, x1 = 0, y1 = 0, z1 = 0;
  bool empty() const { return x1 <= x0 || y1 <= y0 || z1 <= z0; }
};

struct VolumeDesc {
  int nx = 0, ny = 0, nz = 0;
  DType dtype = DType::U8;
  Vec3 spacing{1, 1, 1};
  Vec3 origin{0, 0, 0};
  size_t voxels() const { return size_t(nx) * size_t(ny) * size_t(nz); }
  size_t bytes() const { return voxels() * dtype_size(dtype); }
  void validate() const;  // throws std::invalid_argument
};

// Largest volume the device accepts (bytes of voxel data).
constexpr size_t kMaxVolumeBytes = size_t(8) << 30;

// One committed, immutable state of the volume memory.
struct VolumeData {
  VolumeDesc desc;
  uint64_t volume_id = 0;       // which Volume this is a state of (unique in the process)
  uint64_t version = 0;         // increases with every commit
  uint64_t parent_version = 0;  // the version `dirty` is relative to
  std::vector<Box> dirty;       // boxes changed since parent_version (all of it for a full write)
  const void* data() const { return storage.get(); }
  template <class T> const T* as() const { return static_cast<const T*>(data()); }
  // Value at voxel (x, y, z) as double, any dtype.
  double at(int x, int y, int z) const;

  std::shared_ptr<std::byte[]> storage;  // 64-byte aligned, desc.bytes()
};

class Volume {
 public:
  explicit Volume(const VolumeDesc& desc);  // all zeros
  // Holding `data` (the volume's dtype, C order (z, y, x), `bytes` long) as its first state:
  // one buffer, no back buffer or spare until the first write.
  Volume(const VolumeDesc& desc, const void* data, size_t bytes);
  const VolumeDesc& desc() const { return desc_; }

  // Writes land in the back buffer. `data` has the volume's dtype, C order (z, y, x).
  void write(const void* data, size_t bytes);
  void write_slab(int z0, int nz, const void* data, size_t bytes);  // cross-sections z0..z0+nz
  void write_brick(const Box& box, const void* data, size_t bytes);
  // Makes all writes since the last commit visible at once.
  void commit();
  // A whole time step without the copy into the back buffer: take_buffer() gives memory for
  // one volume (desc().bytes(), page-aligned) to fill, commit_buffer() makes it the visible
  // state, as write() + commit() would (writes pending in the back buffer are dropped). The
  // buffer is the memory of an earlier state once nothing else holds it (no render, no
  // caller), else fresh memory; after commit_buffer() the caller must not change it.
  std::shared_ptr<std::byte[]> take_buffer();
  void commit_buffer(std::shared_ptr<std::byte[]> buf);
  // The visible state; valid for as long as the caller holds it.
  std::shared_ptr<const VolumeData> snapshot() const;
  bool has_pending_writes() const;
  // Voxel memory held: the front, a back buffer being written, and the previous front kept
  // for reuse by the next step (double buffering of a time series).
  size_t bytes_held() const;

 private:
  void prepare_back_locked(std::unique_lock<std::mutex>& lock);
  void init_front();
  VolumeDesc desc_;
  uint64_t id_;
  mutable std::mutex mu_;
  std::shared_ptr<VolumeData> front_;
  std::shared_ptr<VolumeData> back_;   // null until the first write after a commit
  std::shared_ptr<VolumeData> spare_;  // the previous front, reused once renders release it
  std::vector<Box> pending_;           // boxes written into back_
  std::vector<Box> spare_stale_;       // boxes in which spare_ lags the front
  std::vector<Box> back_stale_;        // boxes in which back_ lags the front (filled at commit)
};

}  // namespace cube3
