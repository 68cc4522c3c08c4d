// The mesh field on a regular grid (cube3/mesh_resample.hpp). Each tetrahedron visits the
// grid points of its bounding box and keeps those whose barycentric coordinates are all
// >= -kInsideTol. Threads own disjoint z-slabs of the grid (every thread scans every
// tetrahedron's z-range, which is cheap next to the points), so no grid point is written by
// two threads.
#include "cube3/mesh_resample.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace cube3::mesh {
namespace {

constexpr double kInsideTol = 1e-9;  // barycentric slack: a point on a face is inside both tets

// The grid index range [lo, hi] of points with lo_w <= origin + spacing * i <= hi_w, in [0, n).
inline void index_range(double lo_w, double hi_w, double origin, double spacing, int n, int& lo, int& hi) {
  lo = std::max(0, int(std::ceil((lo_w - origin) / spacing - 1e-9)));
  hi = std::min(n - 1, int(std::floor((hi_w - origin) / spacing + 1e-9)));
}

}  // namespace

void resample_to_grid(const Mesh& mesh, std::array<int, 3> dims, Vec3 origin, Vec3 spacing, float outside, float* out,
                      ThreadPool& pool) {
  if (dims[0] < 1 || dims[1] < 1 || dims[2] < 1)
    throw std::invalid_argument("resample_to_grid: dims must be >= 1, not " + std::to_string(dims[0]) + " x " +
                                std::to_string(dims[1]) + " x " + std::to_string(dims[2]));
  if (!(spacing.x > 0 && spacing.y > 0 && spacing.z > 0))
    throw std::invalid_argument("resample_to_grid: spacing must be > 0 on every axis");
  const size_t nx = size_t(dims[0]), ny = size_t(dims[1]), nz = size_t(dims[2]);
  std::fill(out, out + nx * ny * nz, outside);
  const auto& tets = mesh.tets();
  const auto& pts = mesh.all_points();
  const auto& val = mesh.all_scalars();
  const size_t slabs = std::min<size_t>(nz, size_t(std::max(1, pool.size())) * 4);
  pool.parallel_for(slabs, 1, [&](size_t s0, size_t s1, int) {
    const int k_begin = int(nz * s0 / slabs), k_end = int(nz * s1 / slabs);  // this chunk's z-slab
    for (const auto& t : tets) {
      const Vec3 a = pts[size_t(t[0])], b = pts[size_t(t[1])], c = pts[size_t(t[2])], d = pts[size_t(t[3])];
      int k0, k1;
      index_range(std::min({a.z, b.z, c.z, d.z}), std::max({a.z, b.z, c.z, d.z}), origin.z, spacing.z, int(nz), k0, k1);
      k0 = std::max(k0, k_begin);
      k1 = std::min(k1, k_end - 1);
      if (k0 > k1) continue;
      // Barycentric (l1, l2, l3) = M^-1 (p - a) for M = [b - a, c - a, d - a]: the rows of M^-1
      // are the cross products of the other two columns over det M.
      const Vec3 e1 = b - a, e2 = c - a, e3 = d - a;
      const Vec3 c23 = cross(e2, e3);
      const double det = dot(e1, c23);
      const double len = std::max({norm(e1), norm(e2), norm(e3)});
      if (!(std::abs(det) > 1e-12 * len * len * len)) continue;  // degenerate: holds no point
      const Vec3 r1 = c23 * (1.0 / det), r2 = cross(e3, e1) * (1.0 / det), r3 = cross(e1, e2) * (1.0 / det);
      const double s0v = val[size_t(t[0])], s1v = val[size_t(t[1])], s2v = val[size_t(t[2])], s3v = val[size_t(t[3])];
      int j0, j1, i0, i1;
      index_range(std::min({a.y, b.y, c.y, d.y}), std::max({a.y, b.y, c.y, d.y}), origin.y, spacing.y, int(ny), j0, j1);
      index_range(std::min({a.x, b.x, c.x, d.x}), std::max({a.x, b.x, c.x, d.x}), origin.x, spacing.x, int(nx), i0, i1);
      for (int k = k0; k <= k1; ++k) {
        const double pz = origin.z + spacing.z * k - a.z;
        for (int j = j0; j <= j1; ++j) {
          const double py = origin.y + spacing.y * j - a.y;
          float* row = out + (size_t(k) * ny + size_t(j)) * nx;
          for (int i = i0; i <= i1; ++i) {
            const double px = origin.x + spacing.x * i - a.x;
            const double l1 = r1.x * px + r1.y * py + r1.z * pz;
            const double l2 = r2.x * px + r2.y * py + r2.z * pz;
            const double l3 = r3.x * px + r3.y * py + r3.z * pz;
            const double l0 = 1.0 - l1 - l2 - l3;
            if (l0 < -kInsideTol || l1 < -kInsideTol || l2 < -kInsideTol || l3 < -kInsideTol) continue;
            row[i] = float(l0 * s0v + l1 * s1v + l2 * s2v + l3 * s3v);
          }
        }
      }
    }
  });
}

}  // namespace cube3::mesh
