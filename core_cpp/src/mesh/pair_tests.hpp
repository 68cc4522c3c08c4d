// Test_Polyhedra(P, Q) of Stein, Becker and Max ("The Sorting Algorithm"): may P be
// rendered before Q? Five tests in order of cost, each deciding (true) or refusing:
//   1. the X extents of P and Q are apart;
//   2. the Y extents are apart;
//   3. P is behind a back-facing plane of Q (every vertex of P outside it, within the
//      face's delta);
//   4. Q is in front of a front-facing plane of P;
//   5. projected-edge intersection: at a crossing of a projected edge of P with one of
//      Q, the one farther from the eye is behind; without crossings the projections are
//      nested (decided along the screen line through a vertex of the inner one) or
//      disjoint.
// In a detail namespace so that the unit tests (pair_tests_test.cpp) reach each test.
#pragma once

#include <atomic>
#include <cstdint>
#include <thread>
#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/mesh_sort.hpp"
#include "mesh/face_planes.hpp"

namespace cube3::mesh::detail {

// A candidate separating axis of a cell's projection, made from one projected edge (a,
// b) of its shape: the normal (nx, ny) = (a.y - b.y, b.x - a.x), the touching tolerance
// eps = tol.xy * |n|, and the cell's own extent [lo, hi] of n . (x, y) over its
// vertices. A degenerate edge (|n| <= 1e-300) gets [-inf, inf], which separates nothing.
struct Axis {
  double nx, ny, eps, lo, hi;
};

// A polyhedron in screen space: its vertices and a view of its faces.
struct Poly {
  int nv = 0, nf = 0, ne = 0;
  const CellShape* sh = nullptr;
  const Vec3* v = nullptr;  // screen-space vertices, in the cell's point order
  const Face* f = nullptr;
  const Axis* ax = nullptr;  // ne axes (make_axes), or none
};

// A cell's screen extents and Z range, and its first bin (bins.hpp).
struct Box {
  double x0, x1, y0, y1, rear, front;  // screen extents and Z range
  int32_t bx0, by0;                    // first bin column and row
};

// Tests 1 and 2: the X (Y) extents are apart, touching within tol.xy counting as apart.
inline bool x_extents_apart(const Box& p, const Box& q, const Tol& tol) {
  return p.x1 <= q.x0 + tol.xy || q.x1 <= p.x0 + tol.xy;
}
inline bool y_extents_apart(const Box& p, const Box& q, const Tol& tol) {
  return p.y1 <= q.y0 + tol.xy || q.y1 <= p.y0 + tol.xy;
}

// All vertices of A on the outer side of face F (within its delta).
bool outside_face(const Face& F, const Poly& A);

// Test 3: P behind a back-facing plane of Q.
bool test_behind_back_plane(const Poly& P, const Poly& Q);

// Test 4: Q in front of a front-facing plane of P.
bool test_front_plane(const Poly& P, const Poly& Q);

// The depth interval [zb, zf] of A on the screen line through (x, y); false if the
// line misses A.
bool interval_at(const Poly& A, double x, double y, const Tol& tol, double& zb, double& zf);

// Test 5, EdgeIntersection(P, Q) of the paper: 1 when P is behind Q, 0 when Q is behind
// P, 2 when the projections do not overlap (either order).
enum EdgeResult : int { kEdgesQBehind = 0, kEdgesPBehind = 1, kEdgesApart = 2 };
int test_edges(const Poly& P, const Poly& Q, const Tol& tol);

// Whether the projections of A and B share area (more than touching): no separating
// line parallel to a projected edge of either (the convex hulls' edges are among them).
// Uses the axes of A and B (make_axes) when both have them: the same comparisons of the
// same values, in another order (A's axes against B's vertices first).
bool projections_overlap(const Poly& A, const Poly& B, const Tol& tol);

// The ne axes of A (of its edges, in its shape's edge order) into out.
void make_axes(const Poly& A, const Tol& tol, Axis* out);

// The outcome of Test_Polyhedra(P, Q).
enum Verdict : int8_t {
  kFail = 0,      // no test passed: Q must be rendered before P
  kSeparate = 1,  // X or Y extents (or projections) apart: either order
  kBehind = 2,    // a separating plane or a depth says P is behind Q: P first
};

// Tests 3 to 5 of Test_Polyhedra(P, Q); `which` gets the deciding test (3..5) or 0.
inline Verdict test_planes_and_edges(const Poly& P, const Poly& Q, const Tol& tol, int& which) {
  if (test_behind_back_plane(P, Q)) return which = 3, kBehind;
  if (test_front_plane(P, Q)) return which = 4, kBehind;
  which = 5;
  const int e = test_edges(P, Q, tol);
  return e == kEdgesPBehind ? kBehind : (e == kEdgesApart ? kSeparate : (which = 0, kFail));
}

// The list H (or the tested cells of the adjacency sort): cell ids and their boxes, by rank.
struct ListH {
  std::vector<int64_t> id;
  std::vector<Box> b;  // one cache line per cell
};

// Test_Polyhedra on ranks of H, each cell's vertices and faces stored by rank.
struct PairTester {
  const Mesh& m;
  const ListH& H;
  const std::vector<Face>& faces;
  const std::vector<int64_t>& fbeg;  // faces of rank r: faces[fbeg[r] ..]
  const std::vector<Vec3>& rv;       // vertices of rank r: rv[vbeg[r] ..]
  const std::vector<int64_t>& vbeg;
  const std::vector<Axis>& axes;  // axes of rank r: axes[ebeg[r] ..], if made
  const std::vector<int64_t>& ebeg;
  Tol tol;
  // Lazy faces (RankGeometry with lazy_faces): the faces of rank r are made by the first
  // test that needs them (made[r]: 0 not yet, 1 being made, 2 made), from the screen
  // points sp; without, every rank's faces are made beforehand.
  std::atomic<uint8_t>* made = nullptr;
  const std::vector<Vec3>* sp = nullptr;
  void faces_of(int32_t r) const {
    std::atomic<uint8_t>& f = made[size_t(r)];
    if (f.load(std::memory_order_acquire) == 2) return;
    uint8_t z = 0;
    if (f.compare_exchange_strong(z, 1, std::memory_order_acq_rel)) {
      make_faces(m, size_t(H.id[size_t(r)]), *sp, tol, const_cast<Face*>(faces.data()) + fbeg[size_t(r)]);
      f.store(2, std::memory_order_release);
      return;
    }
    while (f.load(std::memory_order_acquire) != 2) std::this_thread::yield();
  }
  void load(int32_t r, Poly& P) const {
    P.sh = &cell_shape(m.type(size_t(H.id[size_t(r)])));
    P.nv = P.sh->n_points, P.nf = P.sh->n_faces, P.ne = P.sh->n_edges;
    P.v = rv.data() + vbeg[size_t(r)];
    P.f = faces.data() + fbeg[size_t(r)];
    P.ax = axes.empty() ? nullptr : axes.data() + ebeg[size_t(r)];
  }
  // May P (rank p) go before Q (rank q)? Q is loaded only if the extents overlap;
  // `which` gets the deciding test (1..5) or 0 when all failed.
  Verdict run(int32_t p, const Poly& P, int32_t q, Poly& Q, bool& q_loaded, int& which) const {
    if (x_extents_apart(H.b[size_t(p)], H.b[size_t(q)], tol)) return which = 1, kSeparate;
    if (y_extents_apart(H.b[size_t(p)], H.b[size_t(q)], tol)) return which = 2, kSeparate;
    if (!q_loaded) load(q, Q), q_loaded = true;
    if (made != nullptr) faces_of(p), faces_of(q);
    return test_planes_and_edges(P, Q, tol, which);
  }
  // run() on a candidate pair, counted in s (candidate_pairs, then decided[test] or failed).
  Verdict counted(int32_t p, const Poly& P, int32_t q, Poly& Q, SortStats& s) const {
    ++s.candidate_pairs;
    bool q_loaded = false;
    int which;
    const Verdict v = run(p, P, q, Q, q_loaded, which);
    if (v == kFail) ++s.failed;
    else ++s.decided[which - 1];
    return v;
  }
};

}  // namespace cube3::mesh::detail
