// The adjacency sort's walk and its buffers kept between sorts (adjacency_sort.cpp,
// sort_scratch.hpp): on grids with cavities, from views outside and inside the mesh,
// every cell once, every shared triangle's two cells in the order its plane gives, the
// same order with one thread and two (the tested pairs' edges are gathered in the order
// of their chunks, not of the workers) and with the mesh's kept buffers and new ones; a
// cycle through every cell broken, each cell once.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <numeric>
#include <random>
#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/mesh_sort.hpp"
#include "mesh/built_mesh.hpp"

namespace cube3::mesh {
namespace {

std::vector<int64_t> sort_adjacency(const Mesh& m, const Camera& cam, int threads, SortStats& st) {
  ThreadPool pool(threads);
  return visibility_sort_internal(m, cam, pool, st, 512, 512, SortMethod::Adjacency);
}

// Every cell once; across every shared triangle the cell behind its plane first.
void expect_exact_through_shared_faces(const Mesh& m, const Camera& cam, const std::vector<int64_t>& ids) {
  ASSERT_EQ(ids.size(), m.n_cells());
  std::vector<int64_t> pos(m.n_cells(), -1);
  for (size_t i = 0; i < ids.size(); ++i) {
    ASSERT_EQ(pos[size_t(ids[i])], -1) << "cell " << ids[i] << " twice";
    pos[size_t(ids[i])] = int64_t(i);
  }
  ThreadPool pool(1);
  const FaceAdjacency& A = m.adjacency(pool);
  const FaceOrderCheck fc = shared_triangles_order(A, cam.position, pos);
  EXPECT_EQ(fc.violated, 0);
  EXPECT_GT(fc.checked, 0);
}

TEST(AdjacencySort, SameExactOrderWithKeptBuffersAndAnyThreadCount) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (unsigned seed = 1; seed <= 4; ++seed) {
    const GridCells kind = seed % 2 ? GridCells::Tetrahedra : GridCells::Mixed;
    const Mesh m = grid_mesh(6 + int(seed % 3), kind, 0.25, seed).make();
    const auto b = m.bounds();
    const Vec3 centre{0.5 * (b[0] + b[1]), 0.5 * (b[2] + b[3]), 0.5 * (b[4] + b[5])};
    std::vector<Camera> cams;
    for (int k = 0; k < 3; ++k) {
      Camera c;
      c.position = centre + Vec3{25 * u(rng), 25 * u(rng), 25 * u(rng) + 30};
      c.focal_point = centre + Vec3{u(rng), u(rng), u(rng)};
      c.parallel_projection = k == 1;
      c.parallel_scale = 10;
      cams.push_back(c);
    }
    Camera inside;  // cells behind the camera
    inside.position = centre + Vec3{0.31, 0.27, 0.23};
    inside.focal_point = centre + Vec3{5, 3, 1};
    cams.insert(cams.begin() + 1, inside);
    std::vector<std::vector<int64_t>> kept;
    for (const Camera& c : cams) {
      SortStats st;
      kept.push_back(sort_adjacency(m, c, 2, st));
      EXPECT_EQ(st.cycles, 0);
      if (&c == &cams[1]) {
        EXPECT_GT(st.behind_camera, 0);
        EXPECT_EQ(kept.back().size(), m.n_cells());
      } else if (!c.parallel_projection) {
        expect_exact_through_shared_faces(m, c, kept.back());
      }
    }
    for (size_t k = 0; k < cams.size(); ++k) {
      SortStats st;
      EXPECT_EQ(sort_adjacency(m, cams[k], 1, st), kept[k]) << "one thread, seed " << seed << " view " << k;
    }
    setenv("CUBE3_SORT_SCRATCH", "fresh", 1);
    for (size_t k = 0; k < cams.size(); ++k) {
      SortStats st;
      EXPECT_EQ(sort_adjacency(m, cams[k], 2, st), kept[k]) << "new buffers, seed " << seed << " view " << k;
    }
    unsetenv("CUBE3_SORT_SCRATCH");
  }
}

// Three long boxes woven over and under each other (Figure 4 of "The Sorting Algorithm"):
// every cell of the mesh is on the cycle, as hexahedra, or as 6 tetrahedra a box.
Mesh woven_boxes(bool tetrahedra) {
  Built b;
  const double kPi = std::acos(-1.0);
  for (int k = 0; k < 3; ++k) {
    const double a = 2 * kPi * k / 3, ux = std::cos(a), uy = std::sin(a), wx = -uy, wy = ux;
    const int64_t base = int64_t(b.sc.size());
    for (const double z : {0.0, 0.2})
      for (const auto& [s, t] : {std::pair{-1.2, -0.15}, {1.2, -0.15}, {1.2, 0.15}, {-1.2, 0.15}})
        b.point(0.5 * wx + s * ux + t * wx, 0.5 * wy + s * uy + t * wy, z + 0.25 * s);  // climbing
    std::vector<int64_t> v(8);
    std::iota(v.begin(), v.end(), base);
    if (!tetrahedra) {
      b.cell(12, v);
      continue;
    }
    for (const auto& [p, q] : {std::pair{1, 2}, {2, 3}, {3, 7}, {7, 4}, {4, 5}, {5, 1}})
      b.cell(10, {v[0], v[size_t(p)], v[size_t(q)], v[6]});  // around the diagonal 0-6
  }
  return b.make();
}

TEST(AdjacencySort, BreaksACycleThroughEveryCell) {
  Camera cam;
  cam.position = {0, 0, 10};
  cam.focal_point = {0, 0, 0};
  cam.parallel_projection = true;
  for (const bool tets : {false, true}) {
    const Mesh m = woven_boxes(tets);
    for (const int threads : {1, 2}) {
      SortStats st;
      std::vector<int64_t> ids = sort_adjacency(m, cam, threads, st);
      EXPECT_GE(st.cycles, 1) << (tets ? "tetrahedra" : "hexahedra");
      std::sort(ids.begin(), ids.end());
      std::vector<int64_t> all(m.n_cells());
      std::iota(all.begin(), all.end(), 0);
      EXPECT_EQ(ids, all) << (tets ? "tetrahedra" : "hexahedra");
    }
  }
}

}  // namespace
}  // namespace cube3::mesh
