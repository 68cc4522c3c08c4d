// A mesh built point by point and cell by cell, for the mesh units' tests.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <numeric>
#include <random>
#include <vector>

#include "cube3/mesh.hpp"

namespace cube3::mesh {

struct Built {
  std::vector<double> pts, sc;
  std::vector<uint8_t> types;
  std::vector<int64_t> offs{0}, conn;
  void point(double x, double y, double z) {
    pts.insert(pts.end(), {x, y, z});
    sc.push_back(x + 2 * y + 3 * z);
  }
  void cell(uint8_t t, std::vector<int64_t> ids) {
    types.push_back(t);
    conn.insert(conn.end(), ids.begin(), ids.end());
    offs.push_back(int64_t(conn.size()));
  }
  Mesh make(MeshOrder order = MeshOrder::Default) const {
    return Mesh({pts.data(), pts.size()}, {sc.data(), sc.size()}, {types.data(), types.size()},
                {offs.data(), offs.size()}, {conn.data(), conn.size()}, order);
  }
};

// The cells of grid_mesh's cubes: 6 Kuhn tetrahedra each, a hexahedron each, or a mix
// (per cube at random: a hexahedron, 2 wedges, 3 pyramids on a corner, 6 tetrahedra).
enum class GridCells { Tetrahedra, Hexahedra, Mixed };

// An m^3 grid of unit cubes, a fraction `holes` of its cells left out (cavities and
// boundary faces); point ids and cell order shuffled.
inline Built grid_mesh(int m, GridCells kind, double holes, unsigned seed) {
  std::mt19937 rng(seed);
  const int q = m + 1;
  std::vector<int64_t> perm(size_t(q * q * q));
  std::iota(perm.begin(), perm.end(), 0);
  std::shuffle(perm.begin(), perm.end(), rng);
  auto id = [&](int i, int j, int k) { return perm[size_t((k * q + j) * q + i)]; };
  std::vector<int64_t> grid_index(perm.size());  // of each point id
  for (size_t g = 0; g < perm.size(); ++g) grid_index[size_t(perm[g])] = int64_t(g);
  Built r;
  for (int64_t g : grid_index) r.point(double(g % q), double(g / q % q), double(g / (q * q)));
  std::vector<std::pair<uint8_t, std::vector<int64_t>>> cells;
  std::uniform_real_distribution<double> u(0, 1);
  std::uniform_int_distribution<int> pick(0, 3);
  auto keep = [&](uint8_t t, std::vector<int64_t> ids) {
    if (u(rng) >= holes) cells.push_back({t, std::move(ids)});
  };
  for (int k = 0; k < m; ++k)
    for (int j = 0; j < m; ++j)
      for (int i = 0; i < m; ++i) {
        // The cube's corners in VTK's hexahedron order.
        const int64_t h[8] = {id(i, j, k),     id(i + 1, j, k),     id(i + 1, j + 1, k),     id(i, j + 1, k),
                              id(i, j, k + 1), id(i + 1, j, k + 1), id(i + 1, j + 1, k + 1), id(i, j + 1, k + 1)};
        const int shape = kind == GridCells::Tetrahedra ? 3 : kind == GridCells::Hexahedra ? 0 : pick(rng);
        if (shape == 0) {
          keep(12, {h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7]});
        } else if (shape == 1) {
          keep(13, {h[0], h[1], h[2], h[4], h[5], h[6]});
          keep(13, {h[0], h[2], h[3], h[4], h[6], h[7]});
        } else if (shape == 2) {  // apex at corner 6, bases the three faces through corner 0
          keep(14, {h[0], h[1], h[2], h[3], h[6]});
          keep(14, {h[0], h[4], h[5], h[1], h[6]});
          keep(14, {h[0], h[3], h[7], h[4], h[6]});
        } else {
          std::array<int, 3> axes{0, 1, 2};
          do {
            std::array<int, 3> c{i, j, k};
            std::vector<int64_t> t{id(c[0], c[1], c[2])};
            for (int a : axes) ++c[size_t(a)], t.push_back(id(c[0], c[1], c[2]));
            keep(10, t);
          } while (std::next_permutation(axes.begin(), axes.end()));
        }
      }
  std::shuffle(cells.begin(), cells.end(), rng);
  for (const auto& [t, ids] : cells) r.cell(t, ids);
  return r;
}

// Against a sort's positions of the cells (position[c]: where cell c comes in the
// order), the shared triangles of the mesh whose plane puts the eye clearly on one side:
// {checked, violated} (the cell on the eye's side must come after the other).
struct FaceOrderCheck {
  int64_t checked = 0, violated = 0;
};
inline FaceOrderCheck shared_triangles_order(const FaceAdjacency& A, const Vec3& eye,
                                             const std::vector<int64_t>& position) {
  FaceOrderCheck r;
  for (size_t i = 0; i < A.interior.size(); ++i) {
    if (A.kind[i] != FaceAdjacency::kTriangle) continue;
    const auto& F = A.plane[i];
    const double side = F.nx * eye.x + F.ny * eye.y + F.nz * eye.z - F.d;
    if (side < 1e-6 && side > -1e-6) continue;
    const int32_t lo = A.cell_of_slot[size_t(A.interior[i])], hi = A.nbr[size_t(A.interior[i])];
    // The normal points from lo to hi: the eye on its positive side sees hi in front.
    ++r.checked;
    if ((side > 0) != (position[size_t(lo)] < position[size_t(hi)])) ++r.violated;
  }
  return r;
}

}  // namespace cube3::mesh
