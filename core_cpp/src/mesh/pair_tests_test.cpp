// Hand-worked pairs for the paper's five tests (pair_tests.hpp), each test deciding,
// refusing, and at its tolerance; and the face planes' per-face delta. Screen space:
// X right, Y down, Z towards the eye; "P before Q" means P is drawn first (behind).
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "cube3/mesh.hpp"
#include "mesh/face_planes.hpp"
#include "mesh/pair_tests.hpp"
#include "mesh/sort_stages.hpp"

namespace cube3::mesh::detail {
namespace {

const Tol kTol = tolerances(100.0);  // xy = z = 1e-7, plane = 1e-6

// One cell given by its screen-space points, with its faces, as the tests see it.
struct Cell {
  CellType type;
  std::vector<Vec3> v;
  std::vector<Face> f;
  Cell(CellType t, std::vector<Vec3> pts) : type(t), v(std::move(pts)) {
    std::vector<double> xyz, sc;
    std::vector<int64_t> conn;
    for (const Vec3& p : v)
      xyz.insert(xyz.end(), {p.x, p.y, p.z}), sc.push_back(0), conn.push_back(int64_t(sc.size()) - 1);
    const std::vector<uint8_t> types{uint8_t(t)};
    const std::vector<int64_t> offs{0, int64_t(v.size())};
    const Mesh m({xyz.data(), xyz.size()}, {sc.data(), sc.size()}, {types.data(), 1}, {offs.data(), 2},
                 {conn.data(), conn.size()});
    f.resize(size_t(cell_shape(t).n_faces));
    make_faces(m, 0, m.all_points(), kTol, f.data());
  }
  Poly poly() const {
    Poly P;
    P.sh = &cell_shape(type);
    P.nv = P.sh->n_points, P.nf = P.sh->n_faces, P.ne = P.sh->n_edges;
    P.v = v.data(), P.f = f.data();
    return P;
  }
  Box box() const {
    Box b{v[0].x, v[0].x, v[0].y, v[0].y, v[0].z, v[0].z, 0, 0};
    for (const Vec3& p : v) {
      b.x0 = std::min(b.x0, p.x), b.x1 = std::max(b.x1, p.x), b.y0 = std::min(b.y0, p.y), b.y1 = std::max(b.y1, p.y);
      b.rear = std::min(b.rear, p.z), b.front = std::max(b.front, p.z);
    }
    return b;
  }
};

// An axis-aligned box [x0, x1] x [y0, y1] x [z0, z1] (VTK hexahedron order).
Cell brick(double x0, double x1, double y0, double y1, double z0, double z1) {
  return Cell(
      CellType::Hexahedron,
      {{x0, y0, z0}, {x1, y0, z0}, {x1, y1, z0}, {x0, y1, z0}, {x0, y0, z1}, {x1, y0, z1}, {x1, y1, z1}, {x0, y1, z1}});
}

// A stick: a tetrahedron whose edge (v0, v1) runs along X at depth z, its other edge
// (v2, v3) 3 deeper and crosswise (along Y): its two front faces meet at the edge.
Cell stick_x(double z) { return Cell(CellType::Tetra, {{0, 5, z}, {10, 5, z}, {5, 4, z - 3}, {5, 6, z - 3}}); }
// The same along Y with its edge (v0, v1) at the back and the body towards the eye.
Cell stick_y(double z) { return Cell(CellType::Tetra, {{5, 0, z}, {5, 10, z}, {4, 5, z + 3}, {6, 5, z + 3}}); }

// --- Tests 1 and 2: extents -------------------------------------------------------

TEST(PairTests, Test1XExtents) {
  const Box p = brick(0, 1, 0, 1, 0, 1).box();
  EXPECT_TRUE(x_extents_apart(p, brick(2, 3, 0, 1, 0, 1).box(), kTol));                  // apart: decides
  EXPECT_TRUE(x_extents_apart(brick(2, 3, 0, 1, 0, 1).box(), p, kTol));                  // either way round
  EXPECT_FALSE(x_extents_apart(p, brick(0.5, 3, 0, 1, 5, 6).box(), kTol));               // overlapping: refuses
  EXPECT_TRUE(x_extents_apart(p, brick(1 - 0.5 * kTol.xy, 3, 0, 1, 0, 1).box(), kTol));  // touching within tol
  EXPECT_FALSE(x_extents_apart(p, brick(1 - 2 * kTol.xy, 3, 0, 1, 0, 1).box(), kTol));   // beyond tol
}

TEST(PairTests, Test2YExtents) {
  const Box p = brick(0, 1, 0, 1, 0, 1).box();
  EXPECT_TRUE(y_extents_apart(p, brick(0, 1, 2, 3, 0, 1).box(), kTol));
  EXPECT_FALSE(y_extents_apart(p, brick(0, 1, 0.5, 3, 0, 1).box(), kTol));
  EXPECT_FALSE(y_extents_apart(p, brick(2, 3, 0, 1, 0, 1).box(), kTol));  // apart in X only
  EXPECT_TRUE(y_extents_apart(p, brick(0, 1, 1 - 0.5 * kTol.xy, 3, 0, 1).box(), kTol));
  EXPECT_FALSE(y_extents_apart(p, brick(0, 1, 1 - 2 * kTol.xy, 3, 0, 1).box(), kTol));
}

// --- Test 3: P behind a back-facing plane of Q ------------------------------------

TEST(PairTests, Test3BehindABackFacingPlaneOfQ) {
  const Cell Q = brick(0, 10, 0, 10, 5, 6);
  EXPECT_TRUE(test_behind_back_plane(brick(2, 4, 2, 4, 0, 1).poly(), Q.poly()));   // behind Q's back face
  EXPECT_FALSE(test_behind_back_plane(brick(2, 4, 2, 4, 7, 8).poly(), Q.poly()));  // in front: refuses
  // Only back-facing planes count: P in front of Q's front face, outside it, refuses.
  EXPECT_FALSE(test_behind_back_plane(brick(2, 4, 2, 4, 6.5, 7).poly(), Q.poly()));
  // Tolerance: P reaching into Q's back plane by less than its delta (tol.plane for a
  // planar face) still passes; by more it does not.
  EXPECT_TRUE(test_behind_back_plane(brick(2, 4, 2, 4, 0, 5 + 0.5 * kTol.plane).poly(), Q.poly()));
  EXPECT_FALSE(test_behind_back_plane(brick(2, 4, 2, 4, 0, 5 + 2 * kTol.plane).poly(), Q.poly()));
}

TEST(PairTests, Test3NonPlanarBackFaceHasItsOwnDelta) {
  // Q's back face warped: one corner 0.01 deeper. Newell's plane through its centre has
  // its vertices within 0.0025 of it, so a P touching the face's mean plane passes.
  Cell Q = brick(0, 10, 0, 10, 5, 6);
  Q.v[2].z = 5.01;
  Q = Cell(CellType::Hexahedron, Q.v);
  const Face& back = Q.f[4];  // VTK hexahedron face 4: points 0, 3, 2, 1 (z = 5)
  EXPECT_LT(back.c, 0);
  EXPECT_NEAR(back.delta, 0.0025, 1e-4);
  EXPECT_TRUE(test_behind_back_plane(brick(4, 6, 4, 6, 0, 5.0035).poly(), Q.poly()));
  EXPECT_FALSE(test_behind_back_plane(brick(4, 6, 4, 6, 0, 5.01).poly(), Q.poly()));
}

// --- Test 4: Q in front of a front-facing plane of P ------------------------------

TEST(PairTests, Test4QInFrontOfAFrontFacingPlaneOfP) {
  const Cell P = brick(0, 10, 0, 10, 0, 1);
  // Q a tetrahedron pointing away from the eye: the planes of its steep back faces cut
  // through the wide P, so test 3 refuses and test 4 decides.
  const Cell Q(CellType::Tetra, {{4, 4, 4}, {6, 4, 4}, {5, 6, 4}, {5, 5, 2}});
  EXPECT_FALSE(test_behind_back_plane(P.poly(), Q.poly()));
  EXPECT_TRUE(test_front_plane(P.poly(), Q.poly()));
  int which = -1;
  EXPECT_EQ(test_planes_and_edges(P.poly(), Q.poly(), kTol, which), kBehind);
  EXPECT_EQ(which, 4);
  // Refuses: Q's apex below P's front plane.
  const Cell Qlow(CellType::Tetra, {{4, 4, 4}, {6, 4, 4}, {5, 6, 4}, {5, 5, 0.5}});
  EXPECT_FALSE(test_front_plane(P.poly(), Qlow.poly()));
  // Tolerance: the apex into P's front plane by less than its delta passes.
  const Cell Qin(CellType::Tetra, {{4, 4, 4}, {6, 4, 4}, {5, 6, 4}, {5, 5, 1 - 0.5 * kTol.plane}});
  const Cell Qout(CellType::Tetra, {{4, 4, 4}, {6, 4, 4}, {5, 6, 4}, {5, 5, 1 - 2 * kTol.plane}});
  EXPECT_TRUE(test_front_plane(P.poly(), Qin.poly()));
  EXPECT_FALSE(test_front_plane(P.poly(), Qout.poly()));
}

// --- Test 5: projected-edge intersection ------------------------------------------

TEST(PairTests, Test5CrossingEdgesDecideWhereNoFacePlaneSeparates) {
  // Two sticks crossed in projection, the X stick's front edge (z = 0) behind the Y
  // stick's back edge (z = 0.5): no face plane of either separates them (only the plane
  // through both edges does), so tests 3 and 4 refuse and test 5 decides.
  const Cell P = stick_x(0), Q = stick_y(0.5);
  EXPECT_FALSE(test_behind_back_plane(P.poly(), Q.poly()));
  EXPECT_FALSE(test_front_plane(P.poly(), Q.poly()));
  EXPECT_EQ(test_edges(P.poly(), Q.poly(), kTol), kEdgesPBehind);
  int which = -1;
  EXPECT_EQ(test_planes_and_edges(P.poly(), Q.poly(), kTol, which), kBehind);
  EXPECT_EQ(which, 5);
  // Refuses the other way round: Q may not go first (Test_Polyhedra fails, which = 0).
  EXPECT_EQ(test_edges(Q.poly(), P.poly(), kTol), kEdgesQBehind);
  EXPECT_EQ(test_planes_and_edges(Q.poly(), P.poly(), kTol, which), kFail);
  EXPECT_EQ(which, 0);
}

TEST(PairTests, Test5DepthTolerance) {
  // The first pair of edges tested is the sticks' crossing edges. Within tol.z of each
  // other their crossing decides nothing and the next crossing (the side edges, far
  // apart in depth) says P is behind; beyond tol.z the first one decides.
  EXPECT_EQ(test_edges(stick_x(0).poly(), stick_y(-0.5 * kTol.z).poly(), kTol), kEdgesPBehind);
  EXPECT_EQ(test_edges(stick_x(0).poly(), stick_y(-2 * kTol.z).poly(), kTol), kEdgesQBehind);
}

TEST(PairTests, Test5NestedAndDisjointProjections) {
  const Cell big = brick(0, 10, 0, 10, 0, 1);
  // Q's projection inside P's, no edges crossing: the screen line through Q's vertices.
  EXPECT_EQ(test_edges(big.poly(), brick(4, 6, 4, 6, 5, 6).poly(), kTol), kEdgesPBehind);
  EXPECT_EQ(test_edges(big.poly(), brick(4, 6, 4, 6, -6, -5).poly(), kTol), kEdgesQBehind);
  // P's inside Q's.
  EXPECT_EQ(test_edges(brick(4, 6, 4, 6, 5, 6).poly(), big.poly(), kTol), kEdgesQBehind);
  // Disjoint projections: either order.
  EXPECT_EQ(test_edges(big.poly(), brick(20, 30, 0, 10, 5, 6).poly(), kTol), kEdgesApart);
}

TEST(PairTests, ProjectionsOverlap) {
  const Cell a = brick(0, 1, 0, 1, 0, 1);
  EXPECT_TRUE(projections_overlap(a.poly(), brick(0.5, 2, 0.5, 2, 5, 6).poly(), kTol));
  EXPECT_FALSE(projections_overlap(a.poly(), brick(1, 2, 0, 1, 5, 6).poly(), kTol));  // sharing an edge
  EXPECT_FALSE(projections_overlap(a.poly(), brick(1 - 0.5 * kTol.xy, 2, 0, 1, 5, 6).poly(), kTol));
  EXPECT_TRUE(projections_overlap(a.poly(), brick(1 - 2 * kTol.xy, 2, 0, 1, 5, 6).poly(), kTol));
  // Bounding boxes overlapping, projections not (a tetrahedron beyond a box's corner).
  const Cell t(CellType::Tetra, {{1.2, 0.5, 0}, {2, 0.5, 0}, {1.2, 2, 0}, {1.5, 1, 1}});
  const Cell slanted(CellType::Tetra, {{0, 0, 0}, {1.1, 0, 0}, {0, 1.1, 0}, {0.2, 0.2, 1}});
  EXPECT_FALSE(projections_overlap(slanted.poly(), t.poly(), kTol));
}

// The axes' overlap test (make_axes, as the adjacency sort runs it) agrees with the
// direct one on every pair: random tetrahedra and hexahedra near each other, and pairs
// that touch or nearly touch within the tolerance (a cell and its copy shifted by a
// multiple of tol.xy along one of its own edge normals).
TEST(PairTests, ProjectionsOverlapByAxesAgrees) {
  std::mt19937_64 rng(17);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int agreed = 0, overlapping = 0;
  for (int it = 0; it < 20000; ++it) {
    const bool hex = it % 4 == 3;
    const auto cell = [&](double ox, double oy) {
      if (hex) return brick(ox, ox + 0.2 + u(rng), oy, oy + 0.2 + u(rng), 0, 1);
      std::vector<Vec3> v(4);
      for (auto& p : v) p = {ox + u(rng), oy + u(rng), u(rng)};
      return Cell(CellType::Tetra, v);
    };
    const Cell a = cell(0, 0);
    Cell b = cell(u(rng) * 1.5 - 0.5, u(rng) * 1.5 - 0.5);
    if (it % 5 == 1) {  // a's copy, shifted along a's first edge normal by -2..2 tol.xy
      const Poly pa = a.poly();
      std::vector<Axis> ax(size_t(pa.ne));
      make_axes(pa, kTol, ax.data());
      const double len = std::sqrt(ax[0].nx * ax[0].nx + ax[0].ny * ax[0].ny);
      if (len > 0) {
        const double s = (ax[0].hi - ax[0].lo) / (len * len) + (std::floor(u(rng) * 5) - 2) * kTol.xy / len;
        std::vector<Vec3> v = a.v;
        for (auto& p : v) p = {p.x + s * ax[0].nx, p.y + s * ax[0].ny, p.z + 2};
        b = Cell(a.type, v);
      }
    }
    Poly pa = a.poly(), pb = b.poly();
    const bool direct = projections_overlap(pa, pb, kTol);
    std::vector<Axis> xa(size_t(pa.ne)), xb(size_t(pb.ne));
    make_axes(pa, kTol, xa.data());
    make_axes(pb, kTol, xb.data());
    pa.ax = xa.data(), pb.ax = xb.data();
    const bool by_axes = projections_overlap(pa, pb, kTol);
    agreed += direct == by_axes;
    overlapping += direct;
    EXPECT_EQ(direct, by_axes) << "pair " << it;
  }
  EXPECT_EQ(agreed, 20000);
  EXPECT_GT(overlapping, 2000);  // both outcomes are exercised
  EXPECT_LT(overlapping, 18000);
}

TEST(PairTests, IntervalAlongAScreenLine) {
  const Cell a = brick(0, 1, 0, 1, 2, 3);
  double zb, zf;
  ASSERT_TRUE(interval_at(a.poly(), 0.5, 0.5, kTol, zb, zf));
  EXPECT_NEAR(zb, 2, 1e-12);
  EXPECT_NEAR(zf, 3, 1e-12);
  EXPECT_FALSE(interval_at(a.poly(), 1.5, 0.5, kTol, zb, zf));               // the line misses it
  EXPECT_TRUE(interval_at(a.poly(), 1 + 0.5 * kTol.xy, 0.5, kTol, zb, zf));  // on its side face within tol
}

TEST(FacePlanes, NewellPlanesOutwardWithDelta) {
  const Cell a = brick(0, 1, 0, 1, 2, 3);
  for (const Face& F : a.f) {
    EXPECT_DOUBLE_EQ(F.delta, kTol.plane);   // planar faces: the floor
    EXPECT_LT(eval(F, {0.5, 0.5, 2.5}), 0);  // the centre inside
  }
  EXPECT_EQ(facing(a.f[4]), -1);  // z = 2: back-facing
  EXPECT_EQ(facing(a.f[5]), 1);   // z = 3: front-facing
  EXPECT_EQ(facing(a.f[0]), 0);   // a side face: edge-on
}

}  // namespace
}  // namespace cube3::mesh::detail
