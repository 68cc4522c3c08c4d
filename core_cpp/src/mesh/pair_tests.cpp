// The paper's pair tests; see pair_tests.hpp.
#include "mesh/pair_tests.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace cube3::mesh::detail {

bool outside_face(const Face& F, const Poly& A) {
  const double lim = -double(F.delta);
  for (int i = 0; i < A.nv; ++i)
    if (eval(F, A.v[i]) < lim) return false;
  return true;
}

bool test_behind_back_plane(const Poly& P, const Poly& Q) {
  for (int f = 0; f < Q.nf; ++f)
    if (facing(Q.f[f]) < 0 && outside_face(Q.f[f], P)) return true;
  return false;
}

bool test_front_plane(const Poly& P, const Poly& Q) {
  for (int f = 0; f < P.nf; ++f)
    if (facing(P.f[f]) > 0 && outside_face(P.f[f], Q)) return true;
  return false;
}

bool interval_at(const Poly& A, double x, double y, const Tol& tol, double& zb, double& zf) {
  zb = -std::numeric_limits<double>::infinity();
  zf = std::numeric_limits<double>::infinity();
  for (int f = 0; f < A.nf; ++f) {
    const Face& F = A.f[f];
    const double h = double(F.a) * x + double(F.b) * y + F.d;
    const int fc = facing(F);
    if (fc == 0) {
      if (F.a == 0 && F.b == 0 && F.c == 0) continue;  // degenerate face
      if (h > tol.xy + double(F.delta)) return false;
      continue;
    }
    const double z = -h / double(F.c);
    if (fc > 0) zf = std::min(zf, z);
    else zb = std::max(zb, z);
  }
  return zb <= zf + tol.z;
}

namespace {

// The depths of the first proper crossing of a projected edge of P with one of Q whose
// depths differ by more than tol.z: kEdgesPBehind / kEdgesQBehind, or -1 when none.
// A proper crossing: the ends of each edge strictly on opposite sides of the other's
// line, each farther than tol.xy from it. Signs of orientations, not the parameters of
// a solved system, which are ill-conditioned for nearly parallel edges (two edges
// meeting at a shared vertex at a small angle gave a false crossing short of that
// vertex, with the depths of the wrong ends).
int crossing_edges(const Poly& P, const Poly& Q, const Tol& tol) {
  for (int i = 0; i < P.ne; ++i) {
    const Vec3& a = P.v[P.sh->edges[size_t(i)][0]];
    const Vec3& b = P.v[P.sh->edges[size_t(i)][1]];
    const double ex = b.x - a.x, ey = b.y - a.y;
    const double le = std::sqrt(ex * ex + ey * ey);
    for (int j = 0; j < Q.ne; ++j) {
      const Vec3& c = Q.v[Q.sh->edges[size_t(j)][0]];
      const Vec3& d = Q.v[Q.sh->edges[size_t(j)][1]];
      const double fx = d.x - c.x, fy = d.y - c.y;
      const double d1 = ex * (c.y - a.y) - ey * (c.x - a.x);  // side of c from ab
      const double d2 = ex * (d.y - a.y) - ey * (d.x - a.x);  // side of d
      const double m1 = tol.xy * le;
      if (!((d1 > m1 && d2 < -m1) || (d1 < -m1 && d2 > m1))) continue;
      const double lf = std::sqrt(fx * fx + fy * fy);
      const double d3 = fx * (a.y - c.y) - fy * (a.x - c.x);  // side of a from cd
      const double d4 = fx * (b.y - c.y) - fy * (b.x - c.x);
      const double m2 = tol.xy * lf;
      if (!((d3 > m2 && d4 < -m2) || (d3 < -m2 && d4 > m2))) continue;
      const double s = d3 / (d3 - d4), t = d1 / (d1 - d2);
      const double zp = a.z + s * (b.z - a.z), zq = c.z + t * (d.z - c.z);
      if (zp < zq - tol.z) return kEdgesPBehind;
      if (zp > zq + tol.z) return kEdgesQBehind;
    }
  }
  return -1;
}

// Nested projections: the order along the screen line through a vertex of the inner
// one (exact for disjoint convex cells); kEdgesApart when no vertex decides.
int nested_order(const Poly& P, const Poly& Q, const Tol& tol) {
  double zb, zf;
  for (int i = 0; i < Q.nv; ++i)
    if (interval_at(P, Q.v[i].x, Q.v[i].y, tol, zb, zf)) {
      if (Q.v[i].z > zf + tol.z) return kEdgesPBehind;
      if (Q.v[i].z < zb - tol.z) return kEdgesQBehind;
    }
  for (int i = 0; i < P.nv; ++i)
    if (interval_at(Q, P.v[i].x, P.v[i].y, tol, zb, zf)) {
      if (P.v[i].z > zf + tol.z) return kEdgesQBehind;
      if (P.v[i].z < zb - tol.z) return kEdgesPBehind;
    }
  return kEdgesApart;
}

}  // namespace

// When no edges cross, disjoint projections may go in either order (the paper moves Q
// to the head there, which only costs a spurious cycle).
int test_edges(const Poly& P, const Poly& Q, const Tol& tol) {
  const int e = crossing_edges(P, Q, tol);
  return e >= 0 ? e : nested_order(P, Q, tol);
}

namespace {

// Whether axis x of one cell separates it from cell B (B's extent along it apart from
// the cell's own, touching within x.eps counting as apart).
inline bool separates(const Axis& x, const Poly& B) {
  double b0 = std::numeric_limits<double>::infinity(), b1 = -b0;
  for (int k = 0; k < B.nv; ++k) {
    const double d = x.nx * B.v[k].x + x.ny * B.v[k].y;
    b0 = std::min(b0, d), b1 = std::max(b1, d);
  }
  return x.hi <= b0 + x.eps || b1 <= x.lo + x.eps;
}

}  // namespace

void make_axes(const Poly& A, const Tol& tol, Axis* out) {
  for (int i = 0; i < A.ne; ++i) {
    const Vec3& a = A.v[A.sh->edges[size_t(i)][0]];
    const Vec3& b = A.v[A.sh->edges[size_t(i)][1]];
    Axis& x = out[i];
    x.nx = -(b.y - a.y), x.ny = b.x - a.x;
    const double len = std::sqrt(x.nx * x.nx + x.ny * x.ny);
    if (!(len > 1e-300)) {
      x = Axis{0, 0, 0, -std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
      continue;
    }
    x.eps = tol.xy * len;
    x.lo = std::numeric_limits<double>::infinity(), x.hi = -x.lo;
    for (int k = 0; k < A.nv; ++k) {
      const double d = x.nx * A.v[k].x + x.ny * A.v[k].y;
      x.lo = std::min(x.lo, d), x.hi = std::max(x.hi, d);
    }
  }
}

bool projections_overlap(const Poly& A, const Poly& B, const Tol& tol) {
  if (A.ax != nullptr && B.ax != nullptr) {
    for (int i = 0; i < A.ne; ++i)
      if (separates(A.ax[i], B)) return false;
    for (int i = 0; i < B.ne; ++i)
      if (separates(B.ax[i], A)) return false;
    return true;
  }
  for (int side = 0; side < 2; ++side) {
    const Poly& E = side ? B : A;
    for (int i = 0; i < E.ne; ++i) {
      const Vec3& a = E.v[E.sh->edges[size_t(i)][0]];
      const Vec3& b = E.v[E.sh->edges[size_t(i)][1]];
      const double nx = -(b.y - a.y), ny = b.x - a.x;
      const double len = std::sqrt(nx * nx + ny * ny);
      if (!(len > 1e-300)) continue;
      double a0 = std::numeric_limits<double>::infinity(), a1 = -a0, b0 = a0, b1 = -a0;
      for (int k = 0; k < A.nv; ++k) {
        const double d = nx * A.v[k].x + ny * A.v[k].y;
        a0 = std::min(a0, d), a1 = std::max(a1, d);
      }
      for (int k = 0; k < B.nv; ++k) {
        const double d = nx * B.v[k].x + ny * B.v[k].y;
        b0 = std::min(b0, d), b1 = std::max(b1, d);
      }
      const double eps = tol.xy * len;
      if (a1 <= b0 + eps || b1 <= a0 + eps) return false;
    }
  }
  return true;
}

}  // namespace cube3::mesh::detail
