#include "fast/brick_grid.hpp"

#include <algorithm>
#include <limits>

namespace cube3::fast {
namespace {

int bricks_for(int n) { return (std::max(n - 1, 1) + kBrick - 1) / kBrick; }

template <class T>
void minmax_brick(const VolumeData& v, int bx, int by, int bz, float& lo, float& hi) {
  const auto& d = v.desc;
  const T* p = v.as<T>();
  const int x0 = bx * kBrick, x1 = std::min(x0 + kBrick, d.nx - 1);
  const int y0 = by * kBrick, y1 = std::min(y0 + kBrick, d.ny - 1);
  const int z0 = bz * kBrick, z1 = std::min(z0 + kBrick, d.nz - 1);
  T mn = std::numeric_limits<T>::max(), mx = std::numeric_limits<T>::lowest();
  for (int z = z0; z <= z1; ++z)
    for (int y = y0; y <= y1; ++y) {
      const T* row = p + (size_t(z) * d.ny + y) * d.nx;
      for (int x = x0; x <= x1; ++x) {
        mn = std::min(mn, row[x]);
        mx = std::max(mx, row[x]);
      }
    }
  lo = float(mn), hi = float(mx);
}

}  // namespace

void BrickGrid::rebuild(const VolumeData& v, int bx0, int bx1, int by0, int by1, int bz0, int bz1, ThreadPool& pool) {
  const int nyz = (bz1 - bz0) * (by1 - by0);
  if (nyz <= 0 || bx1 <= bx0) return;
  pool.parallel_for(size_t(nyz), 1, [&](size_t a, size_t b, int) {
    for (size_t r = a; r < b; ++r) {
      const int bz = bz0 + int(r) / (by1 - by0), by = by0 + int(r) % (by1 - by0);
      for (int bx = bx0; bx < bx1; ++bx) {
        const size_t i = (size_t(bz) * nb[1] + by) * nb[0] + bx;
        switch (v.desc.dtype) {
          case DType::U8: minmax_brick<uint8_t>(v, bx, by, bz, vmin[i], vmax[i]); break;
          case DType::U16: minmax_brick<uint16_t>(v, bx, by, bz, vmin[i], vmax[i]); break;
          case DType::F32: minmax_brick<float>(v, bx, by, bz, vmin[i], vmax[i]); break;
        }
      }
    }
  });
}

void BrickGrid::build(const VolumeData& v, ThreadPool& pool) {
  nb[0] = bricks_for(v.desc.nx), nb[1] = bricks_for(v.desc.ny), nb[2] = bricks_for(v.desc.nz);
  const size_t n = size_t(nb[0]) * nb[1] * nb[2];
  vmin.assign(n, 0.f);
  vmax.assign(n, 0.f);
  rebuild(v, 0, nb[0], 0, nb[1], 0, nb[2], pool);
}

size_t BrickGrid::update(const VolumeData& v, const std::vector<Box>& dirty, ThreadPool& pool) {
  size_t count = 0;
  // Voxel x lies in bricks (x - 1) / kBrick .. x / kBrick (the overlap voxel is shared).
  auto first = [](int x0) { return std::max(0, (x0 - 1) >> kBrickShift); };
  auto last = [](int x1, int n) { return std::min(n, ((x1 - 1) >> kBrickShift) + 1); };  // exclusive
  for (const Box& b : dirty) {
    if (b.empty()) continue;
    const int bx0 = first(b.x0), bx1 = last(b.x1, nb[0]);
    const int by0 = first(b.y0), by1 = last(b.y1, nb[1]);
    const int bz0 = first(b.z0), bz1 = last(b.z1, nb[2]);
    rebuild(v, bx0, bx1, by0, by1, bz0, bz1, pool);
    count += size_t(std::max(0, bx1 - bx0)) * std::max(0, by1 - by0) * std::max(0, bz1 - bz0);
  }
  return count;
}

size_t BrickCache::bytes() const {
  size_t n = 0;
  for (const auto& e : entries_) n += (e.grid.vmin.capacity() + e.grid.vmax.capacity()) * sizeof(float);
  return n;
}

const BrickGrid& BrickCache::get(const VolumeData& v, ThreadPool& pool, Counters& counters) {
  ++clock_;
  auto same_desc = [&](const VolumeDesc& a) {
    return a.nx == v.desc.nx && a.ny == v.desc.ny && a.nz == v.desc.nz && a.dtype == v.desc.dtype;
  };
  for (auto& e : entries_) {
    if (e.volume_id != v.volume_id || !same_desc(e.desc)) continue;
    e.last_use = clock_;
    if (e.version == v.version) {
      counters["bricks_rebuilt"] = 0;
      return e.grid;
    }
    if (e.version == v.parent_version) {
      counters["bricks_rebuilt"] = double(e.grid.update(v, v.dirty, pool));
    } else {
      e.grid.build(v, pool);
      counters["bricks_rebuilt"] = double(e.grid.size());
    }
    e.version = v.version;
    return e.grid;
  }
  if (entries_.size() >= kMaxEntries) {
    auto lru = std::min_element(entries_.begin(), entries_.end(),
                                [](const Entry& a, const Entry& b) { return a.last_use < b.last_use; });
    entries_.erase(lru);
  }
  Entry e;
  e.volume_id = v.volume_id;
  e.version = v.version;
  e.desc = v.desc;
  e.last_use = clock_;
  e.grid.build(v, pool);
  counters["bricks_rebuilt"] = double(e.grid.size());
  entries_.push_back(std::move(e));
  return entries_.back().grid;
}

}  // namespace cube3::fast
