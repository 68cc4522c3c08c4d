#include "fast/brick_grid.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

namespace cube3::fast {
namespace {

int bricks_for(int n) { return (std::max(n - 1, 1) + kBrick - 1) / kBrick; }

// Integers for the differences of integer data (exact; their max reductions vectorise), float
// for float data.
template <class T>
using Diff = std::conditional_t<std::is_integral_v<T>, int32_t, float>;

// The bricks bx0 .. bx1 - 1 of brick row (by, bz): each one's raw value range and the largest first
// and second differences of its voxels (BrickGrid::d1, d2). Elementwise over the x-rows of the
// bricks' voxels (the long loops vectorise), reduced per brick at the end. The rows beside one in
// y and z are those at y +- 1, z +- 1, or the row itself at a face (its differences are then 0
// and its second differences not counted); the row's end voxels x = 0 and nx - 1 likewise.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define CUBE3_SCAN_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define CUBE3_SCAN_CLONES
#endif
template <class T>
CUBE3_SCAN_CLONES void scan_bricks(const VolumeData& v, int bx0, int bx1, int by, int bz, BrickGrid& g) {
  using W = Diff<T>;
  const auto& d = v.desc;
  const T* p = v.as<T>();
  const int xs = bx0 * kBrick, xe = std::min(bx1 * kBrick, d.nx - 1), n = xe - xs + 1;
  const int y0 = by * kBrick, y1 = std::min(y0 + kBrick, d.ny - 1);
  const int z0 = bz * kBrick, z1 = std::min(z0 + kBrick, d.nz - 1);
  const size_t py = size_t(d.nx), pz = size_t(d.nx) * d.ny;
  std::vector<W> lo(size_t(n), W(std::numeric_limits<T>::max())), hi(size_t(n), W(std::numeric_limits<T>::lowest()));
  std::vector<W> m1(size_t(n), W(0)), m2(size_t(n), W(0));
  // Voxels xa .. xb have both x neighbours in the volume.
  const int xa = std::max(xs, 1), xb = std::min(xe, d.nx - 2);
  for (int z = z0; z <= z1; ++z) {
    const size_t zm = z > 0 ? pz : 0, zp = z + 1 < d.nz ? pz : 0;
    const W iz = zm && zp;
    for (int y = y0; y <= y1; ++y) {
      const size_t ym = y > 0 ? py : 0, yp = y + 1 < d.ny ? py : 0;
      const W iy = ym && yp;
      const T* r = p + size_t(z) * pz + size_t(y) * py;
      const T *rym = r - ym, *ryp = r + yp, *rzm = r - zm, *rzp = r + zp, *ryzp = r + yp + zp;
      auto voxel = [&](int x, W ix, int xl, int xr) __attribute__((always_inline)) {
        const W c = W(r[x]), l = W(r[xl]), h = W(r[xr]), ya = W(rym[x]), yb = W(ryp[x]), za = W(rzm[x]), zb = W(rzp[x]);
        const W f = std::max(std::abs(h - c), std::abs(c - l)) + std::max(std::abs(yb - c), std::abs(c - ya)) +
                    std::max(std::abs(zb - c), std::abs(c - za));
        // Second differences along the axes, and twice the cell's cross differences (a ray's
        // curvature s^T H s counts each pair of axes twice; 0 at a face, where a neighbour is the
        // voxel itself).
        const W cxy = W(ryp[xr]) - yb - h + c, cxz = W(rzp[xr]) - zb - h + c, cyz = W(ryzp[x]) - zb - yb + c;
        const W q = ix * std::abs(h + l - c - c) + iy * std::abs(yb + ya - c - c) + iz * std::abs(zb + za - c - c) +
                    2 * (std::abs(cxy) + std::abs(cxz) + std::abs(cyz));
        const size_t i = size_t(x - xs);
        m1[i] = std::max(m1[i], f), m2[i] = std::max(m2[i], q);
        lo[i] = std::min(lo[i], c), hi[i] = std::max(hi[i], c);
      };
      if (xs < xa) voxel(xs, 0, xs, std::min(xs + 1, d.nx - 1));  // x = 0
      for (int x = xa; x <= xb; ++x) voxel(x, 1, x - 1, x + 1);
      if (xe > xb && xe >= xa) voxel(xe, 0, std::max(xe - 1, 0), xe);  // x = nx - 1
    }
  }
  for (int bx = bx0; bx < bx1; ++bx) {
    const size_t b = (size_t(bz) * g.nb[1] + by) * g.nb[0] + bx;
    W a = W(std::numeric_limits<T>::max()), z = W(std::numeric_limits<T>::lowest()), f = 0, q = 0;
    for (int x = bx * kBrick; x <= std::min(bx * kBrick + kBrick, xe); ++x) {
      const size_t i = size_t(x - xs);
      a = std::min(a, lo[i]), z = std::max(z, hi[i]), f = std::max(f, m1[i]), q = std::max(q, m2[i]);
    }
    g.vmin[b] = float(a), g.vmax[b] = float(z), g.d1[b] = float(f), g.d2[b] = float(q);
  }
}

}  // namespace

void BrickGrid::rebuild(const VolumeData& v, int bx0, int bx1, int by0, int by1, int bz0, int bz1, ThreadPool& pool) {
  const int nyz = (bz1 - bz0) * (by1 - by0);
  if (nyz <= 0 || bx1 <= bx0) return;
  pool.parallel_for(size_t(nyz), 1, [&](size_t a, size_t b, int) {
    for (size_t r = a; r < b; ++r) {
      const int bz = bz0 + int(r) / (by1 - by0), by = by0 + int(r) % (by1 - by0);
      switch (v.desc.dtype) {
        case DType::U8: scan_bricks<uint8_t>(v, bx0, bx1, by, bz, *this); break;
        case DType::U16: scan_bricks<uint16_t>(v, bx0, bx1, by, bz, *this); break;
        case DType::F32: scan_bricks<float>(v, bx0, bx1, by, bz, *this); break;
      }
    }
  });
}

void BrickGrid::build(const VolumeData& v, ThreadPool& pool) {
  nb[0] = bricks_for(v.desc.nx), nb[1] = bricks_for(v.desc.ny), nb[2] = bricks_for(v.desc.nz);
  const size_t n = size_t(nb[0]) * nb[1] * nb[2];
  vmin.assign(n, 0.f);
  vmax.assign(n, 0.f);
  d1.assign(n, 0.f);
  d2.assign(n, 0.f);
  rebuild(v, 0, nb[0], 0, nb[1], 0, nb[2], pool);
}

size_t BrickGrid::update(const VolumeData& v, const std::vector<Box>& dirty, ThreadPool& pool) {
  size_t count = 0;
  // Voxel x lies in bricks (x - 1) / kBrick .. x / kBrick (the overlap voxel is shared), and the
  // differences (d1, d2) of bricks (x - 2) / kBrick .. (x + 1) / kBrick read it.
  auto first = [](int x0) { return std::max(0, (x0 - 2) >> kBrickShift); };
  auto last = [](int x1, int n) { return std::min(n, (x1 >> kBrickShift) + 1); };  // exclusive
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
  for (const auto& e : entries_)
    n += (e.grid.vmin.capacity() + e.grid.vmax.capacity() + e.grid.d1.capacity() + e.grid.d2.capacity()) *
         sizeof(float);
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
