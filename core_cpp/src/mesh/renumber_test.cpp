// The internal numbering (mesh/renumber.hpp, Mesh's "Ids"), on fresh random meshes: the
// orders are bijections, the caller's ids map back (the split, the points, the sort's
// and the renderer's orders), and the face adjacency of a renumbered mesh is the
// caller's under the permutation.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>
#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/mesh_render.hpp"
#include "cube3/mesh_sort.hpp"
#include "mesh/built_mesh.hpp"
#include "mesh/renumber.hpp"

namespace cube3::mesh {
namespace {

unsigned fresh_seed() {
  const unsigned s = std::random_device{}();
  testing::Test::RecordProperty("seed", int(s & 0x7fffffff));
  return s;
}

bool same(const Vec3& p, const Vec3& q) { return p.x == q.x && p.y == q.y && p.z == q.z; }

bool is_permutation_of_iota(const std::vector<int32_t>& v) {
  std::vector<uint8_t> seen(v.size(), 0);
  for (int32_t x : v) {
    if (x < 0 || size_t(x) >= v.size() || seen[size_t(x)]) return false;
    seen[size_t(x)] = 1;
  }
  return true;
}

TEST(Renumber, MortonCodeInterleavesTheAxes) {
  EXPECT_EQ(detail::morton3(1, 0, 0), 1u);
  EXPECT_EQ(detail::morton3(0, 1, 0), 2u);
  EXPECT_EQ(detail::morton3(0, 0, 1), 4u);
  EXPECT_EQ(detail::morton3(2, 0, 0), 8u);
  EXPECT_EQ(detail::morton3(0xffff, 0xffff, 0xffff), (uint64_t(1) << 48) - 1);
  EXPECT_EQ(detail::morton3(0xffff, 0, 0), 0x249249249249ull);
}

TEST(Renumber, OrdersAreBijectionsAndFollowTheCurve) {
  const unsigned seed = fresh_seed();
  SCOPED_TRACE(testing::Message() << "seed " << seed);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-3, 5);
  for (int trial = 0; trial < 5; ++trial) {
    const size_t np = 50 + rng() % 2000, n = 1 + rng() % 3000;
    std::vector<Vec3> pts(np);
    for (Vec3& p : pts) p = {u(rng), u(rng), 0.25 * u(rng)};
    std::vector<int64_t> offs{0};
    std::vector<int32_t> conn;
    for (size_t c = 0; c < n; ++c) {
      const int k = 4 + int(rng() % 5);
      for (int i = 0; i < k; ++i) conn.push_back(int32_t(rng() % (np / 2)));  // half the points unused
      offs.push_back(int64_t(conn.size()));
    }
    const auto cells = detail::morton_cell_order(pts, offs, conn);
    ASSERT_EQ(cells.size(), n);
    ASSERT_TRUE(is_permutation_of_iota(cells));
    const auto inv = detail::inverse_permutation(cells);
    for (size_t i = 0; i < n; ++i) ASSERT_EQ(inv[size_t(cells[i])], int32_t(i));
    const detail::FirstUse f = detail::first_use_renumbering(np, offs, conn, cells);
    const auto& points = f.point_order;
    ASSERT_EQ(points.size(), np);
    ASSERT_TRUE(is_permutation_of_iota(points));
    // First use: the new ids of a cell's points never exceed one past the largest new id
    // of the cells before it; the points no cell uses come last, in their input order.
    const auto pinv = detail::inverse_permutation(points);
    int32_t next = 0;
    for (int32_t c : cells)
      for (int64_t i = offs[size_t(c)]; i < offs[size_t(c) + 1]; ++i) {
        const int32_t q = pinv[size_t(conn[size_t(i)])];
        ASSERT_LE(q, next);
        next = std::max(next, q + 1);
      }
    for (size_t i = size_t(next) + 1; i < np; ++i) ASSERT_LT(points[i - 1], points[i]);
    // The new connectivity is the cells in their new order, their points renamed.
    ASSERT_EQ(f.offsets.size(), n + 1);
    ASSERT_EQ(f.conn.size(), conn.size());
    for (size_t c = 0; c < n; ++c) {
      const size_t in = size_t(cells[c]);
      ASSERT_EQ(f.offsets[c + 1] - f.offsets[c], offs[in + 1] - offs[in]);
      for (int64_t i = 0; i < offs[in + 1] - offs[in]; ++i)
        ASSERT_EQ(points[size_t(f.conn[size_t(f.offsets[c] + i)])], conn[size_t(offs[in] + i)]);
    }
  }
  // The curve: cells at the corners of a 2 x 2 x 2 block come in Morton order.
  std::vector<Vec3> pts;
  std::vector<int64_t> offs{0};
  std::vector<int32_t> conn;
  const int order[8] = {5, 2, 7, 0, 3, 6, 1, 4};  // input cell i at corner order[i]
  for (int i = 0; i < 8; ++i) {
    const int m = order[i];
    pts.push_back({double(m & 1), double((m >> 1) & 1), double((m >> 2) & 1)});
    conn.push_back(int32_t(i));
    offs.push_back(int64_t(conn.size()));
  }
  const auto cells = detail::morton_cell_order(pts, offs, conn);
  for (int i = 0; i < 8; ++i) EXPECT_EQ(order[size_t(cells[size_t(i)])], i);
}

TEST(Renumber, ALexicographicGridIsKeptAShuffledOneRenumbered) {
  const unsigned seed = fresh_seed();
  SCOPED_TRACE(testing::Message() << "seed " << seed);
  std::mt19937 rng(seed);
  const int m = 12 + int(rng() % 12), q = m + 1;
  Built lex;  // points and hexahedra in x-fastest order, as a structured grid's
  for (int k = 0; k < q; ++k)
    for (int j = 0; j < q; ++j)
      for (int i = 0; i < q; ++i) lex.point(i, j, k);
  auto id = [q](int i, int j, int k) { return int64_t((k * q + j) * q + i); };
  for (int k = 0; k < m; ++k)
    for (int j = 0; j < m; ++j)
      for (int i = 0; i < m; ++i)
        lex.cell(12, {id(i, j, k), id(i + 1, j, k), id(i + 1, j + 1, k), id(i, j + 1, k), id(i, j, k + 1),
                      id(i + 1, j, k + 1), id(i + 1, j + 1, k + 1), id(i, j + 1, k + 1)});
  EXPECT_FALSE(lex.make().renumbered());
  EXPECT_TRUE(lex.make(MeshOrder::Morton).renumbered());
  const Built shuffled = grid_mesh(m, GridCells::Hexahedra, 0.0, unsigned(rng()));
  EXPECT_TRUE(shuffled.make().renumbered());
  EXPECT_FALSE(shuffled.make(MeshOrder::Input).renumbered());
  // Its renumbering is local.
  const Mesh r = shuffled.make();
  std::vector<int64_t> offs(r.n_cells() + 1);
  std::vector<int32_t> conn;
  for (size_t c = 0; c < r.n_cells(); ++c) {
    conn.insert(conn.end(), r.cell_points(c), r.cell_points(c) + r.cell_size(c));
    offs[c + 1] = int64_t(conn.size());
  }
  EXPECT_TRUE(detail::numbering_is_local(r.n_points(), offs, conn));
}

// Every way a mesh is seen from outside its numbering is the caller's.
void expect_maps_back(const Mesh& a, const Mesh& b) {  // a renumbered, b in the input order
  ASSERT_TRUE(a.renumbered());
  ASSERT_FALSE(b.renumbered());
  ASSERT_EQ(a.n_cells(), b.n_cells());
  ASSERT_TRUE(is_permutation_of_iota(a.cell_user()));
  ASSERT_TRUE(is_permutation_of_iota(a.point_user()));
  for (size_t c = 0; c < a.n_cells(); ++c) {
    const size_t u = size_t(a.cell_user()[c]);
    ASSERT_EQ(size_t(a.cell_internal()[u]), c);
    ASSERT_EQ(a.type(c), b.type(u));
    ASSERT_EQ(a.cell_size(c), b.cell_size(u));
    for (int k = 0; k < a.cell_size(c); ++k) {
      const int32_t p = a.cell_points(c)[k];
      ASSERT_EQ(a.point_user()[size_t(p)], b.cell_points(u)[k]);
      ASSERT_TRUE(same(a.points()[size_t(p)], b.points()[size_t(b.cell_points(u)[k])]));
      ASSERT_EQ(a.scalars()[size_t(p)], b.scalars()[size_t(b.cell_points(u)[k])]);
    }
  }
  // The split in the caller's numbering is the input order's split (same diagonals).
  EXPECT_EQ(a.user_tets(), b.tets());
  std::vector<int64_t> offs(b.n_cells() + 1);
  for (size_t u = 0; u <= b.n_cells(); ++u) offs[u] = b.tet_begin(u);
  EXPECT_EQ(a.user_tet_offsets(), offs);
  const auto pa = a.user_all_points();
  ASSERT_EQ(pa.size(), b.all_points().size());
  for (size_t i = 0; i < pa.size(); ++i) ASSERT_TRUE(same(pa[i], b.all_points()[i])) << "point " << i;
  EXPECT_EQ(a.user_all_scalars(), b.all_scalars());
  EXPECT_EQ(a.n_degenerate(), b.n_degenerate());
  EXPECT_EQ(a.n_inverted(), b.n_inverted());
  // Orders both ways.
  std::vector<int64_t> ids(a.n_cells());
  for (size_t c = 0; c < ids.size(); ++c) ids[c] = int64_t(c);
  std::shuffle(ids.begin(), ids.end(), std::mt19937(unsigned(ids.size())));
  std::vector<int64_t> back = a.to_internal(ids);
  a.to_user(back);
  EXPECT_EQ(back, ids);
  std::vector<int64_t> bad = ids;
  bad.back() = bad.front();
  EXPECT_THROW(a.to_internal(bad), std::invalid_argument);
  bad.back() = int64_t(a.n_cells());
  EXPECT_THROW(a.to_internal(bad), std::invalid_argument);
}

// The face adjacency of a renumbered mesh is the input order's under the permutation:
// slot by slot (a cell keeps its faces' order), the same neighbour, kind and plane.
void expect_same_adjacency(const Mesh& a, const Mesh& b, ThreadPool& pool) {
  const FaceAdjacency& A = a.adjacency(pool);
  const FaceAdjacency& B = b.adjacency(pool);
  ASSERT_EQ(A.interior.size(), B.interior.size());
  EXPECT_EQ(A.boundary_cells, B.boundary_cells);
  // Per slot: its shared face's index in `interior` and whether the slot is the lower one.
  auto faces_of = [](const FaceAdjacency& F) {
    std::vector<int64_t> face(F.cell_of_slot.size(), -1);
    for (size_t i = 0; i < F.interior.size(); ++i) {
      face[size_t(F.interior[i])] = int64_t(2 * i);
      face[size_t(F.partner[size_t(F.interior[i])])] = int64_t(2 * i + 1);
    }
    return face;
  };
  const auto fa = faces_of(A), fb = faces_of(B);
  for (size_t c = 0; c < a.n_cells(); ++c) {
    const size_t u = size_t(a.cell_user()[c]);
    ASSERT_EQ(A.slot_begin[c + 1] - A.slot_begin[c], B.slot_begin[u + 1] - B.slot_begin[u]);
    for (int32_t k = 0; k < A.slot_begin[c + 1] - A.slot_begin[c]; ++k) {
      const size_t sa = size_t(A.slot_begin[c] + k), sb = size_t(B.slot_begin[u] + k);
      ASSERT_EQ(A.nbr[sa] < 0 ? -1 : a.cell_user()[size_t(A.nbr[sa])], B.nbr[sb]);
      if (A.nbr[sa] < 0) continue;
      ASSERT_EQ(B.cell_of_slot[size_t(B.partner[sb])], B.nbr[sb]);
      const size_t ia = size_t(fa[sa] / 2), ib = size_t(fb[sb] / 2);
      ASSERT_EQ(A.kind[ia], B.kind[ib]);
      if (A.kind[ia] != FaceAdjacency::kTriangle) continue;
      // The plane, its normal pointing out of this slot's cell.
      const double ga = fa[sa] % 2 ? -1.0 : 1.0, gb = fb[sb] % 2 ? -1.0 : 1.0;
      const auto &P = A.plane[ia], &Q = B.plane[ib];
      EXPECT_NEAR(ga * P.nx, gb * Q.nx, 1e-12);
      EXPECT_NEAR(ga * P.ny, gb * Q.ny, 1e-12);
      EXPECT_NEAR(ga * P.nz, gb * Q.nz, 1e-12);
      EXPECT_NEAR(ga * P.d, gb * Q.d, 1e-9);
    }
  }
}

TEST(Renumber, RandomMeshesMapBackAndKeepTheirAdjacency) {
  const unsigned seed = fresh_seed();
  SCOPED_TRACE(testing::Message() << "seed " << seed);
  std::mt19937 rng(seed);
  ThreadPool pool(2);
  for (GridCells kind : {GridCells::Tetrahedra, GridCells::Hexahedra, GridCells::Mixed})
    for (double holes : {0.0, 0.3}) {
      SCOPED_TRACE(testing::Message() << "kind " << int(kind) << " holes " << holes);
      const Built g = grid_mesh(4 + int(rng() % 5), kind, holes, unsigned(rng()));
      const Mesh a = g.make(MeshOrder::Morton), b = g.make(MeshOrder::Input);
      expect_maps_back(a, b);
      expect_same_adjacency(a, b, pool);
    }
}

TEST(Renumber, SortAndRenderTakeAndGiveTheCallersIds) {
  const unsigned seed = fresh_seed();
  SCOPED_TRACE(testing::Message() << "seed " << seed);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(-1, 1);
  ThreadPool pool(2);
  for (GridCells kind : {GridCells::Tetrahedra, GridCells::Mixed}) {
    const int m = 5 + int(rng() % 3);
    const Built g = grid_mesh(m, kind, 0.2, unsigned(rng()));
    const Mesh a = g.make(MeshOrder::Morton), b = g.make(MeshOrder::Input);
    Camera cam;
    cam.position = {0.5 * m + 3 * m * u(rng), 0.5 * m + 3 * m * u(rng), 4.0 * m};
    cam.focal_point = {0.5 * m, 0.5 * m, 0.5 * m};
    SortStats st;
    const auto ids = visibility_sort(a, cam, pool, st, 128, 128, SortMethod::Adjacency);
    ASSERT_EQ(ids.size(), b.n_cells());
    // The caller's ids: every shared triangle of the input-order mesh puts the cell on
    // the eye's side of its plane after the other one.
    std::vector<int64_t> at(ids.size(), -1);
    for (size_t i = 0; i < ids.size(); ++i) {
      ASSERT_TRUE(ids[i] >= 0 && size_t(ids[i]) < ids.size() && at[size_t(ids[i])] < 0);
      at[size_t(ids[i])] = int64_t(i);
    }
    const FaceAdjacency& B = b.adjacency(pool);
    const FaceOrderCheck fc = shared_triangles_order(B, cam.position, at);
    EXPECT_EQ(fc.violated, 0);
    EXPECT_GT(fc.checked, int64_t(B.interior.size() / 2));
    // The same order of the caller's ids draws the same picture on both numberings.
    TransferFunction tf;
    tf.range_lo = a.scalar_range()[0], tf.range_hi = a.scalar_range()[1];
    tf.opacity = {{0, 0.05}, {1, 0.3}};
    tf.color = {{0, 1, 0, 0}, {0.5, 0, 1, 0}, {1, 0, 0, 1}};
    const int W = 96, H = 80;
    std::vector<float> ia(size_t(W * H * 4)), ib(ia.size());
    MeshRenderStats ra, rb;
    render_mesh(a, cam, W, H, tf, ids, pool, ia.data(), ra);
    render_mesh(b, cam, W, H, tf, ids, pool, ib.data(), rb);
    EXPECT_GT(ra.fragments, 0);
    EXPECT_EQ(ra.fragments, rb.fragments);
    double diff = 0;
    for (size_t i = 0; i < ia.size(); ++i) diff = std::max(diff, double(std::abs(ia[i] - ib[i])));
    EXPECT_LE(diff, 1e-6);
  }
}

}  // namespace
}  // namespace cube3::mesh
