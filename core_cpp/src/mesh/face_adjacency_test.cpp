// The parallel face adjacency builder against a reference (a std::map of sorted face ids)
// on random meshes: Kuhn tetrahedra and hexahedra of a grid with cells taken out
// (cavities and boundary faces), the point ids and cells shuffled, a face met three times;
// the shared and boundary faces' planes.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <vector>

#include "cube3/mesh.hpp"
#include "mesh/built_mesh.hpp"

namespace cube3::mesh {
namespace {

// The reference: faces keyed by their sorted point ids in a std::map; the slots of a face
// met exactly twice, in two cells, are partners.
std::vector<int32_t> reference_partners(const Mesh& m) {
  std::map<std::array<int32_t, 4>, std::vector<std::pair<int32_t, int32_t>>> faces;  // (slot, cell)
  int32_t slot = 0;
  for (size_t c = 0; c < m.n_cells(); ++c) {
    const CellShape& sh = cell_shape(m.type(c));
    for (int f = 0; f < sh.n_faces; ++f, ++slot) {
      std::array<int32_t, 4> key{-1, -1, -1, -1};
      for (int i = 0; i < (sh.faces[size_t(f)][3] < 0 ? 3 : 4); ++i)
        key[size_t(i)] = m.cell_points(c)[sh.faces[size_t(f)][size_t(i)]];
      std::sort(key.begin(), key.end());
      faces[key].push_back({slot, int32_t(c)});
    }
  }
  std::vector<int32_t> partner(size_t(slot), -1);
  for (const auto& [key, v] : faces)
    if (v.size() == 2 && v[0].second != v[1].second)
      partner[size_t(v[0].first)] = v[1].first, partner[size_t(v[1].first)] = v[0].first;
  return partner;
}

void expect_reference(const Mesh& m, int threads) {
  ThreadPool pool(threads);
  const auto A = build_face_adjacency(m, pool);
  const std::vector<int32_t> partner = reference_partners(m);
  ASSERT_EQ(A->partner, partner);
  ASSERT_EQ(A->slot_begin.size(), m.n_cells() + 1);
  std::vector<int32_t> interior, open_faces;
  int64_t boundary = 0;
  for (size_t c = 0; c < m.n_cells(); ++c) {
    bool open = false;
    for (int32_t s = A->slot_begin[c]; s < A->slot_begin[c + 1]; ++s) {
      ASSERT_EQ(A->cell_of_slot[size_t(s)], int32_t(c));
      const int32_t p = partner[size_t(s)];
      ASSERT_EQ(A->nbr[size_t(s)], p < 0 ? -1 : A->cell_of_slot[size_t(p)]);
      open = open || p < 0;
      if (p > s) interior.push_back(s);
      if (p < 0) open_faces.push_back(s);
    }
    boundary += open;
  }
  EXPECT_EQ(A->interior, interior);
  EXPECT_EQ(A->boundary_cells, boundary);
  ASSERT_EQ(A->kind.size(), interior.size());
  ASSERT_EQ(A->plane.size(), interior.size());
  // Every shared triangle's plane points from the lower slot's cell to the other's centre.
  for (size_t i = 0; i < interior.size(); ++i) {
    const bool quad = m.type(size_t(A->cell_of_slot[size_t(interior[i])])) == CellType::Hexahedron;
    ASSERT_EQ(A->kind[i], quad ? FaceAdjacency::kQuad : FaceAdjacency::kTriangle);
    if (quad) continue;
    const size_t cb = size_t(A->nbr[size_t(interior[i])]);
    Vec3 ctr{0, 0, 0};
    for (int k = 0; k < 4; ++k) ctr = ctr + m.points()[size_t(m.cell_points(cb)[k])];
    const auto& F = A->plane[i];
    EXPECT_GT(F.nx * ctr.x / 4 + F.ny * ctr.y / 4 + F.nz * ctr.z / 4 - F.d, 0.0);
  }
  // Every boundary triangle's plane points out of its cell, through the face's corners.
  EXPECT_EQ(A->boundary, open_faces);
  ASSERT_EQ(A->boundary_kind.size(), open_faces.size());
  ASSERT_EQ(A->boundary_plane.size(), open_faces.size());
  for (size_t i = 0; i < open_faces.size(); ++i) {
    const int32_t s = open_faces[i];
    const size_t c = size_t(A->cell_of_slot[size_t(s)]);
    const bool quad = m.type(c) == CellType::Hexahedron;
    ASSERT_EQ(A->boundary_kind[i], quad ? FaceAdjacency::kQuad : FaceAdjacency::kTriangle);
    if (quad) continue;
    Vec3 ctr{0, 0, 0};
    for (int k = 0; k < 4; ++k) ctr = ctr + 0.25 * m.points()[size_t(m.cell_points(c)[k])];
    const auto& F = A->boundary_plane[i];
    EXPECT_NEAR(F.nx * F.nx + F.ny * F.ny + F.nz * F.nz, 1.0, 1e-12);
    EXPECT_LT(F.nx * ctr.x + F.ny * ctr.y + F.nz * ctr.z - F.d, 0.0);
    const auto& fv = cell_shape(m.type(c)).faces[size_t(s - A->slot_begin[c])];
    for (int k = 0; k < 3; ++k) {
      const Vec3& p = m.points()[size_t(m.cell_points(c)[fv[size_t(k)]])];
      EXPECT_NEAR(F.nx * p.x + F.ny * p.y + F.nz * p.z, F.d, 1e-12 * (1 + std::abs(F.d)));
    }
  }
}

TEST(FaceAdjacency, MatchesTheReferenceOnShuffledTetrahedraWithCavities) {
  for (unsigned seed : {1u, 2u, 3u})
    for (double holes : {0.0, 0.2, 0.6})
      for (int threads : {1, 2, 3}) {
        SCOPED_TRACE(testing::Message() << "seed " << seed << " holes " << holes << " threads " << threads);
        expect_reference(grid_mesh(5 + int(seed), GridCells::Tetrahedra, holes, seed).make(), threads);
      }
}

TEST(FaceAdjacency, MatchesTheReferenceOnHexahedraWithCavities) {
  for (double holes : {0.0, 0.3})
    for (int threads : {1, 2}) expect_reference(grid_mesh(6, GridCells::Hexahedra, holes, 7).make(), threads);
}

TEST(FaceAdjacency, AFaceMetThreeTimesHasNoPartner) {
  // Three tetrahedra on the triangle (0, 1, 2) (non-manifold), one more on (0, 1, 3).
  Built r;
  for (auto [x, y, z] : std::vector<std::array<double, 3>>{
           {0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, 0, -1}, {0.3, 0.3, 2}, {0.2, -1, 0.2}})
    r.point(x, y, z);
  for (std::vector<int64_t> t : {std::vector<int64_t>{0, 1, 2, 3}, {0, 2, 1, 4}, {0, 1, 2, 5}, {0, 1, 3, 6}})
    r.cell(10, t);
  const Mesh m = r.make();
  expect_reference(m, 2);
  ThreadPool pool(2);
  EXPECT_EQ(build_face_adjacency(m, pool)->interior.size(), 1u);  // (0, 1, 3) only
}

}  // namespace
}  // namespace cube3::mesh
