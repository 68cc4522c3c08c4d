// The mesh field on a regular grid against the field itself (the test meshes carry the
// linear scalar x + 2y + 3z, which barycentric interpolation reproduces exactly) and against
// a brute-force search over every tetrahedron for which grid points are inside.
#include <gtest/gtest.h>

#include <random>
#include <vector>

#include "cube3/mesh_resample.hpp"
#include "mesh/built_mesh.hpp"

namespace cube3::mesh {
namespace {

constexpr float kOutside = -1000.0f;

// A lattice of n^3 hexahedra over [0, 1]^3, interior points jittered by up to `jitter` of a cell.
Built jittered_hexes(int n, double jitter, std::mt19937& rng) {
  std::uniform_real_distribution<double> u(-jitter, jitter);
  Built b;
  auto id = [n](int i, int j, int k) { return int64_t((k * (n + 1) + j) * (n + 1) + i); };
  for (int k = 0; k <= n; ++k)
    for (int j = 0; j <= n; ++j)
      for (int i = 0; i <= n; ++i) {
        auto jit = [&](int q) { return q == 0 || q == n ? 0.0 : u(rng) / n; };
        b.point(double(i) / n + jit(i), double(j) / n + jit(j), double(k) / n + jit(k));
      }
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i)
        b.cell(12, {id(i, j, k), id(i + 1, j, k), id(i + 1, j + 1, k), id(i, j + 1, k), id(i, j, k + 1),
                    id(i + 1, j, k + 1), id(i + 1, j + 1, k + 1), id(i, j + 1, k + 1)});
  return b;
}

bool inside_some_tet(const Mesh& m, Vec3 p, double tol) {
  const auto& P = m.all_points();
  for (const auto& t : m.tets()) {
    const Vec3 a = P[size_t(t[0])], e1 = P[size_t(t[1])] - a, e2 = P[size_t(t[2])] - a, e3 = P[size_t(t[3])] - a;
    const double det = dot(e1, cross(e2, e3));
    if (std::abs(det) < 1e-15) continue;
    const Vec3 q = p - a;
    const double l1 = dot(q, cross(e2, e3)) / det, l2 = dot(e1, cross(q, e3)) / det, l3 = dot(e1, cross(e2, q)) / det;
    if (l1 >= -tol && l2 >= -tol && l3 >= -tol && 1 - l1 - l2 - l3 >= -tol) return true;
  }
  return false;
}

}  // namespace

TEST(MeshResample, UnitCubeHoldsTheLinearFieldInsideAndOutsideElsewhere) {
  Built b;
  for (auto [x, y, z] : std::vector<std::array<double, 3>>{
           {0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}})
    b.point(x, y, z);
  b.cell(12, {0, 1, 2, 3, 4, 5, 6, 7});
  const Mesh m = b.make();
  const std::array<int, 3> dims = {13, 11, 9};
  const Vec3 o{-0.25, -0.25, -0.25}, s{0.125, 0.15, 0.1875};
  std::vector<float> out(static_cast<size_t>(dims[0]) * dims[1] * dims[2]);
  ThreadPool pool(2);
  resample_to_grid(m, dims, o, s, kOutside, out.data(), pool);
  int inside = 0;
  for (int k = 0; k < dims[2]; ++k)
    for (int j = 0; j < dims[1]; ++j)
      for (int i = 0; i < dims[0]; ++i) {
        const double x = o.x + s.x * i, y = o.y + s.y * j, z = o.z + s.z * k;
        const float v = out[(size_t(k) * dims[1] + j) * dims[0] + i];
        const bool in = x >= -1e-12 && x <= 1 + 1e-12 && y >= -1e-12 && y <= 1 + 1e-12 && z >= -1e-12 && z <= 1 + 1e-12;
        if (in) {
          ++inside;
          EXPECT_NEAR(v, x + 2 * y + 3 * z, 1e-5) << i << " " << j << " " << k;
        } else {
          EXPECT_EQ(v, kOutside) << i << " " << j << " " << k;
        }
      }
  EXPECT_EQ(inside, 9 * 7 * 5);  // x = 0 and 1 are grid points: the faces count as inside
}

TEST(MeshResample, JitteredMeshesMatchABruteForceSearchOnFreshRandomGrids) {
  std::random_device seed;
  std::mt19937 rng(seed());
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int trial = 0; trial < 4; ++trial) {
    const Mesh m = jittered_hexes(3, 0.2, rng).make();
    const std::array<int, 3> dims = {5 + int(rng() % 9), 5 + int(rng() % 9), 5 + int(rng() % 9)};
    const Vec3 o{-0.3 * u(rng), -0.3 * u(rng), -0.3 * u(rng)};
    const Vec3 s{(1.4 + 0.3 * u(rng)) / (dims[0] - 1), (1.4 + 0.3 * u(rng)) / (dims[1] - 1),
                 (1.4 + 0.3 * u(rng)) / (dims[2] - 1)};
    std::vector<float> out(static_cast<size_t>(dims[0]) * dims[1] * dims[2]);
    ThreadPool pool(1 + trial % 3);
    resample_to_grid(m, dims, o, s, kOutside, out.data(), pool);
    for (int k = 0; k < dims[2]; ++k)
      for (int j = 0; j < dims[1]; ++j)
        for (int i = 0; i < dims[0]; ++i) {
          const Vec3 p{o.x + s.x * i, o.y + s.y * j, o.z + s.z * k};
          const float v = out[(size_t(k) * dims[1] + j) * dims[0] + i];
          if (v != kOutside) {
            EXPECT_TRUE(inside_some_tet(m, p, 1e-7)) << "trial " << trial << " point " << i << " " << j << " " << k;
            EXPECT_NEAR(v, p.x + 2 * p.y + 3 * p.z, 1e-5);
          } else {
            EXPECT_FALSE(inside_some_tet(m, p, -1e-7)) << "trial " << trial << " point " << i << " " << j << " " << k;
          }
        }
  }
}

TEST(MeshResample, RefusesEmptyGridsAndNonPositiveSpacing) {
  Built b;
  b.point(0, 0, 0), b.point(1, 0, 0), b.point(0, 1, 0), b.point(0, 0, 1);
  b.cell(10, {0, 1, 2, 3});
  const Mesh m = b.make();
  ThreadPool pool(1);
  float out[8];
  EXPECT_THROW(resample_to_grid(m, {0, 2, 2}, {0, 0, 0}, {1, 1, 1}, 0, out, pool), std::invalid_argument);
  EXPECT_THROW(resample_to_grid(m, {2, 2, 2}, {0, 0, 0}, {1, 0, 1}, 0, out, pool), std::invalid_argument);
}

}  // namespace cube3::mesh
