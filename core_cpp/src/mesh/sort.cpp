// The NNS visibility sort of convex polyhedra [Stein, Becker, Max: "The Sorting
// Algorithm", "Non-planar Faces"]; see cube3/mesh_sort.hpp for the stages.
#include "cube3/mesh_sort.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <mutex>
#include <stdexcept>

namespace cube3::mesh {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

// A face plane a x + b y + c z + d (> 0 outside) with its tolerance delta. The unit
// normal is kept in float and d in double, d and delta computed from the float
// normal, so delta also covers the normal's rounding.
struct Face {
  double a, b, c, delta;
  double d;
};
inline double eval(const Face& F, const Vec3& p) {
  return double(F.a) * p.x + double(F.b) * p.y + double(F.c) * p.z + F.d;
}
// +1 front-facing (normal towards the eye), -1 back-facing, 0 edge-on or degenerate.
inline int facing(const Face& F) { return F.c > 1e-6f ? 1 : (F.c < -1e-6f ? -1 : 0); }

// A polyhedron in screen space: its vertices and a view of its faces.
struct Poly {
  int nv = 0, nf = 0, ne = 0;
  const CellShape* sh = nullptr;
  const Vec3* v = nullptr;  // screen-space vertices, in the cell's point order
  const Face* f = nullptr;
};

struct Tol {
  double xy;     // screen-space distance below which extents count as touching
  double z;      // depth comparisons
  double plane;  // floor of the per-face delta (round-off of shared vertices)
};

// The face planes of cell c ("Non-planar Faces"): Newell's average normal through the
// face's centre of gravity, oriented outward (away from the cell's centre), with
// delta the largest deviation of the face's vertices from that plane.
void make_faces(const Mesh& m, size_t c, const std::vector<Vec3>& sp, const Tol& tol, Face* out) {
  const CellShape& sh = cell_shape(m.type(c));
  const int32_t* g = m.cell_points(c);
  Vec3 v[8], ctr{0, 0, 0};
  for (int i = 0; i < sh.n_points; ++i) v[i] = sp[size_t(g[i])], ctr = ctr + v[i];
  ctr = (1.0 / sh.n_points) * ctr;
  for (int f = 0; f < sh.n_faces; ++f) {
    const auto& fv = sh.faces[size_t(f)];
    const int n = fv[3] < 0 ? 3 : 4;
    double a = 0, b = 0, cc = 0;
    Vec3 fc{0, 0, 0};
    for (int i = 0; i < n; ++i) {
      const Vec3& p = v[fv[size_t(i)]];
      const Vec3& q = v[fv[size_t((i + 1) % n)]];
      a += (p.y - q.y) * (p.z + q.z);
      b += (p.z - q.z) * (p.x + q.x);
      cc += (p.x - q.x) * (p.y + q.y);
      fc = fc + p;
    }
    fc = (1.0 / n) * fc;
    const double len = std::sqrt(a * a + b * b + cc * cc);
    Face& F = out[f];
    if (!(len > 1e-300)) {
      F = Face{0, 0, 0, 0, 0};
      continue;
    }
    F.a = a / len, F.b = b / len, F.c = cc / len;
    F.d = -(double(F.a) * fc.x + double(F.b) * fc.y + double(F.c) * fc.z);
    if (eval(F, ctr) > 0) F.a = -F.a, F.b = -F.b, F.c = -F.c, F.d = -F.d;
    double dev = 0;
    for (int i = 0; i < n; ++i) dev = std::max(dev, std::abs(eval(F, v[fv[size_t(i)]])));
    F.delta = std::max(dev, tol.plane);
  }
}

// All vertices of A on the outer side of face F (within its delta).
inline bool outside_face(const Face& F, const Poly& A) {
  const double lim = -double(F.delta);
  for (int i = 0; i < A.nv; ++i)
    if (eval(F, A.v[i]) < lim) return false;
  return true;
}

// Test 3: P behind a back-facing plane of Q.
bool test_behind_back_plane(const Poly& P, const Poly& Q) {
  for (int f = 0; f < Q.nf; ++f)
    if (facing(Q.f[f]) < 0 && outside_face(Q.f[f], P)) return true;
  return false;
}

// Test 4: Q in front of a front-facing plane of P.
bool test_front_plane(const Poly& P, const Poly& Q) {
  for (int f = 0; f < P.nf; ++f)
    if (facing(P.f[f]) > 0 && outside_face(P.f[f], Q)) return true;
  return false;
}

// The depth interval [zb, zf] of A on the screen line through (x, y); false if the
// line misses A.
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

// Test 5: projected-edge intersection, as EdgeIntersection(P, Q) of the paper: at the
// first crossing of a projected edge of P with one of Q whose depths differ, the one
// farther from the eye is in back. When no edges cross the projections are nested or
// disjoint: for nested ones a vertex of the inner one gives the order along its screen
// line (exact for disjoint convex cells); disjoint ones may go in either order (the
// paper moves Q to the head there, which only costs a spurious cycle).
// Returns 1 when P is behind Q, 2 when the projections do not overlap, 0 when Q is behind.
int test_edges(const Poly& P, const Poly& Q, const Tol& tol) {
  for (int i = 0; i < P.ne; ++i) {
    const Vec3& a = P.v[P.sh->edges[size_t(i)][0]];
    const Vec3& b = P.v[P.sh->edges[size_t(i)][1]];
    const double ex = b.x - a.x, ey = b.y - a.y;
    const double le = std::sqrt(ex * ex + ey * ey);
    for (int j = 0; j < Q.ne; ++j) {
      const Vec3& c = Q.v[Q.sh->edges[size_t(j)][0]];
      const Vec3& d = Q.v[Q.sh->edges[size_t(j)][1]];
      const double fx = d.x - c.x, fy = d.y - c.y;
      // A proper crossing: c and d strictly on opposite sides of the line ab, and a and
      // b of the line cd, each farther than tol.xy from it. Signs of orientations, not
      // the parameters of a solved system, which are ill-conditioned for nearly
      // parallel edges (two edges meeting at a shared vertex at a small angle gave a
      // false crossing short of that vertex, with the depths of the wrong ends).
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
      if (zp < zq - tol.z) return 1;
      if (zp > zq + tol.z) return 0;
    }
  }
  double zb, zf;
  for (int i = 0; i < Q.nv; ++i)
    if (interval_at(P, Q.v[i].x, Q.v[i].y, tol, zb, zf)) {
      if (Q.v[i].z > zf + tol.z) return 1;
      if (Q.v[i].z < zb - tol.z) return 0;
    }
  for (int i = 0; i < P.nv; ++i)
    if (interval_at(Q, P.v[i].x, P.v[i].y, tol, zb, zf)) {
      if (P.v[i].z > zf + tol.z) return 0;
      if (P.v[i].z < zb - tol.z) return 1;
    }
  return 2;
}

// Whether the projections of A and B share area (more than touching): no separating
// line parallel to a projected edge of either (the convex hulls' edges are among them).
bool projections_overlap(const Poly& A, const Poly& B, const Tol& tol) {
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

// Per-rank data of the list H.
struct Box {
  double x0, x1, y0, y1, rear, front;  // screen extents and Z range
  int32_t bx0, by0;                    // first bin column and row
};
struct ListH {
  std::vector<int64_t> id;
  std::vector<Box> b;  // one cache line per cell
};

struct Bins {
  double ox = 0, oy = 0, inv = 1;
  int nx = 1, ny = 1;
  std::vector<int64_t> start;  // nx * ny + 1
  std::vector<int32_t> rank;   // ranks, ascending within a bin
  int bx(double x) const { return std::clamp(int(std::floor((x - ox) * inv)), 0, nx - 1); }
  int by(double y) const { return std::clamp(int(std::floor((y - oy) * inv)), 0, ny - 1); }
  // Bins over [x0, x1] x [y0, y1] for `count` cells of summed extent `ext`: about half a mean
  // extent wide, at most ~8 bins per cell; `start` sized, still zero.
  void fit(double x0, double x1, double y0, double y1, double ext, size_t count, double scale) {
    double s = std::max(0.5 * ext / double(count), 1e-12 * scale);
    const double W = std::max(x1 - x0, s), H = std::max(y1 - y0, s);
    while ((W / s + 1) * (H / s + 1) > 8.0 * double(count) + 16) s *= 1.25;
    ox = x0, oy = y0, inv = 1.0 / s;
    nx = int(W / s) + 1, ny = int(H / s) + 1;
    start.assign(size_t(nx) * size_t(ny) + 1, 0);
  }
};

// Test_Polyhedra(P, Q) of the paper, tests in order of cost: may P be rendered
// before Q? `which` gets the deciding test (1..5) or 0 when all failed.
enum Verdict : int8_t {
  kFail = 0,      // no test passed: Q must be rendered before P
  kSeparate = 1,  // X or Y extents (or projections) apart: either order
  kBehind = 2,    // a separating plane or a depth says P is behind Q: P first
};
struct PairTester {
  const Mesh& m;
  const std::vector<Vec3>& sp;
  const ListH& H;
  const std::vector<Face>& faces;
  const std::vector<int64_t>& fbeg;  // faces of rank r: faces[fbeg[r] ..]
  const std::vector<Vec3>& rv;       // vertices of rank r: rv[vbeg[r] ..]
  const std::vector<int64_t>& vbeg;
  Tol tol;
  void load(int32_t r, Poly& P) const {
    P.sh = &cell_shape(m.type(size_t(H.id[size_t(r)])));
    P.nv = P.sh->n_points, P.nf = P.sh->n_faces, P.ne = P.sh->n_edges;
    P.v = rv.data() + vbeg[size_t(r)];
    P.f = faces.data() + fbeg[size_t(r)];
  }
  Verdict run(int32_t p, const Poly& P, int32_t q, Poly& Q, bool& q_loaded, int& which) const {
    if (H.b[p].x1 <= H.b[q].x0 + tol.xy || H.b[q].x1 <= H.b[p].x0 + tol.xy) return which = 1, kSeparate;
    if (H.b[p].y1 <= H.b[q].y0 + tol.xy || H.b[q].y1 <= H.b[p].y0 + tol.xy) return which = 2, kSeparate;
    if (!q_loaded) load(q, Q), q_loaded = true;
    if (test_behind_back_plane(P, Q)) return which = 3, kBehind;
    if (test_front_plane(P, Q)) return which = 4, kBehind;
    which = 5;
    const int e = test_edges(P, Q, tol);
    return e == 1 ? kBehind : (e == 2 ? kSeparate : (which = 0, kFail));
  }
};

// Order-preserving map of a double to an unsigned key.
inline uint64_t sort_key(double v) {
  uint64_t u;
  std::memcpy(&u, &v, 8);
  return (u & 0x8000000000000000ull) ? ~u : (u | 0x8000000000000000ull);
}

// Ranks 0..n-1 of `keys` ascending (stable LSD radix sort, 16-bit digits).
std::vector<int32_t> radix_order(const std::vector<uint64_t>& keys) {
  const size_t n = keys.size();
  std::vector<int32_t> a(n), b(n);
  for (size_t i = 0; i < n; ++i) a[i] = int32_t(i);
  std::vector<size_t> cnt(65537);
  for (int pass = 0; pass < 4; ++pass) {
    const int sh = 16 * pass;
    std::fill(cnt.begin(), cnt.end(), 0);
    for (size_t i = 0; i < n; ++i) ++cnt[((keys[i] >> sh) & 0xffff) + 1];
    if (cnt[1 + ((keys[0] >> sh) & 0xffff)] == n) continue;  // all equal in this digit
    for (size_t k = 1; k < cnt.size(); ++k) cnt[k] += cnt[k - 1];
    for (size_t i = 0; i < n; ++i) {
      const int32_t e = a[i];
      b[cnt[(keys[e] >> sh) & 0xffff]++] = e;
    }
    a.swap(b);
  }
  return a;
}

}  // namespace

ScreenSpace::ScreenSpace(const Camera& cam, int w, int h) : perspective(!cam.parallel_projection), width(w), height(h) {
  cam.validate();
  eye = cam.position;
  d = normalize(cam.focal_point - cam.position);
  r = normalize(cross(d, cam.view_up));
  u = cross(r, d);
  const double dist = norm(cam.focal_point - cam.position);
  if (perspective) {
    focal = 0.5 * h / std::tan(cam.view_angle * M_PI / 360.0);
    k = dist * focal;
    near = 1e-6 * dist;
  } else {
    focal = 0.5 * h / cam.parallel_scale;
    k = focal;
    near = -std::numeric_limits<double>::infinity();
  }
}

bool ScreenSpace::project(const Vec3& p, Vec3& s) const {
  const Vec3 e = p - eye;
  const double xe = dot(e, r), ye = dot(e, u), de = dot(e, d);
  if (perspective) {
    if (!(de > near)) {
      s = {0, 0, 0};
      return false;
    }
    const double inv = 1.0 / de;
    s = {0.5 * width + focal * xe * inv, 0.5 * height - focal * ye * inv, k * inv};
  } else {
    s = {0.5 * width + focal * xe, 0.5 * height - focal * ye, -k * de};
  }
  return true;
}

double ScreenSpace::ray_factor(double x, double y) const {
  if (!perspective) return 1.0;
  const double a = (x - 0.5 * width) / focal, b = (y - 0.5 * height) / focal;
  return std::sqrt(1.0 + a * a + b * b);
}

double ScreenSpace::ray_length(double x, double y, double zf, double zb) const {
  if (!perspective) return (zf - zb) / k;
  return (k / zb - k / zf) * ray_factor(x, y);
}

void transform_points(const Mesh& mesh, const ScreenSpace& ss, ThreadPool& pool, std::vector<Vec3>& out,
                      std::vector<uint8_t>& ok) {
  const auto& pts = mesh.all_points();
  out.resize(pts.size());
  ok.resize(pts.size());
  pool.parallel_for(pts.size(), 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i) ok[i] = ss.project(pts[i], out[i]) ? 1 : 0;
  });
}

namespace {

// The NNS sort of every cell (SortMethod::NNS).
std::vector<int64_t> nns_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                              int height) {
  const auto t_start = Clock::now();
  const size_t n = m.n_cells();
  st.cells = int64_t(n);
  std::vector<int64_t> out;
  out.reserve(n);
  if (n == 0) return out;
  const ScreenSpace ss(camera, width, height);

  // 1. View transform.
  auto t = Clock::now();
  std::vector<Vec3> sp;
  std::vector<uint8_t> ok;
  transform_points(m, ss, pool, sp, ok);
  std::vector<double> rear(n), front(n), bx0(n), bx1(n), by0(n), by1(n);
  std::vector<uint8_t> valid(n);
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    for (size_t c = b; c < e; ++c) {
      const int32_t* g = m.cell_points(c);
      const int np = m.cell_size(c);
      double zr = std::numeric_limits<double>::infinity(), zf = -zr, xa = zr, xb = -zr, ya = zr, yb = -zr;
      bool v = true;
      for (int i = 0; i < np; ++i) {
        const Vec3& p = sp[g[i]];
        v = v && ok[g[i]];
        zr = std::min(zr, p.z), zf = std::max(zf, p.z);
        xa = std::min(xa, p.x), xb = std::max(xb, p.x);
        ya = std::min(ya, p.y), yb = std::max(yb, p.y);
      }
      valid[c] = v;
      rear[c] = v ? zr : -std::numeric_limits<double>::infinity();
      front[c] = zf, bx0[c] = xa, bx1[c] = xb, by0[c] = ya, by1[c] = yb;
    }
  });
  st.ms_transform = ms_since(t);

  // 2. Preliminary sort by rear-most Z (cells behind the camera first).
  t = Clock::now();
  std::vector<uint64_t> keys(n);
  for (size_t c = 0; c < n; ++c) keys[c] = sort_key(rear[c]);
  const std::vector<int32_t> order = radix_order(keys);
  ListH H;
  H.id.resize(n);
  H.b.resize(n);
  size_t first_valid = 0;
  double zlo = std::numeric_limits<double>::infinity(), zhi = -zlo;
  double gx0 = zlo, gx1 = -zlo, gy0 = zlo, gy1 = -zlo, ext = 0;
  for (size_t r = 0; r < n; ++r) {
    const int32_t c = order[r];
    H.id[r] = c;
    H.b[r].rear = rear[c], H.b[r].front = front[c];
    H.b[r].x0 = bx0[c], H.b[r].x1 = bx1[c], H.b[r].y0 = by0[c], H.b[r].y1 = by1[c];
    if (!valid[c]) {
      first_valid = r + 1;
      continue;
    }
    zlo = std::min(zlo, rear[c]), zhi = std::max(zhi, front[c]);
    gx0 = std::min(gx0, bx0[c]), gx1 = std::max(gx1, bx1[c]);
    gy0 = std::min(gy0, by0[c]), gy1 = std::max(gy1, by1[c]);
    ext += std::max(bx1[c] - bx0[c], by1[c] - by0[c]);
  }
  st.behind_camera = int64_t(first_valid);
  st.ms_presort = ms_since(t);
  for (size_t r = 0; r < first_valid; ++r) out.push_back(H.id[r]);
  const size_t nv = n - first_valid;
  if (nv == 0) {
    st.ms_total = ms_since(t_start);
    return out;
  }
  const double scale = std::max({double(width), double(height), gx1 - gx0, gy1 - gy0, zhi - zlo});
  const Tol tol{1e-9 * scale, 1e-9 * scale, 1e-8 * scale};

  // Face planes and vertices of every cell, in H order (the tests read them in about
  // that order).
  std::vector<int64_t> fbeg(n + 1, 0), vbeg(n + 1, 0);
  for (size_t r = 0; r < n; ++r) {
    const CellShape& sh = cell_shape(m.type(size_t(H.id[r])));
    fbeg[r + 1] = fbeg[r] + sh.n_faces;
    vbeg[r + 1] = vbeg[r] + sh.n_points;
  }
  std::vector<Face> faces(static_cast<size_t>(fbeg[n]));
  std::vector<Vec3> rv(static_cast<size_t>(vbeg[n]));
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    for (size_t r = b; r < e; ++r) {
      const size_t c = size_t(H.id[r]);
      const int32_t* g = m.cell_points(c);
      for (int i = 0; i < m.cell_size(c); ++i) rv[size_t(vbeg[r]) + size_t(i)] = sp[size_t(g[i])];
      if (r >= first_valid) make_faces(m, c, sp, tol, faces.data() + fbeg[r]);
    }
  });
  PairTester tester{m, sp, H, faces, fbeg, rv, vbeg, tol};

  // Screen-space bins, about half a mean cell extent wide, at most ~8 per cell.
  t = Clock::now();
  Bins B;
  B.fit(gx0, gx1, gy0, gy1, ext, nv, scale);
  const size_t nb = size_t(B.nx) * size_t(B.ny);
  st.bins = int64_t(nb);
  for (size_t r = first_valid; r < n; ++r) H.b[r].bx0 = B.bx(H.b[r].x0), H.b[r].by0 = B.by(H.b[r].y0);
  for (size_t r = first_valid; r < n; ++r) {
    const int xa = B.bx(H.b[r].x0), xb = B.bx(H.b[r].x1), ya = B.by(H.b[r].y0), yb = B.by(H.b[r].y1);
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) ++B.start[size_t(y) * B.nx + x + 1];
  }
  for (size_t k = 0; k < nb; ++k) B.start[k + 1] += B.start[k];
  B.rank.resize(size_t(B.start[nb]));
  {
    std::vector<int64_t> fill(B.start.begin(), B.start.end() - 1);
    for (size_t r = first_valid; r < n; ++r) {
      const int xa = B.bx(H.b[r].x0), xb = B.bx(H.b[r].x1), ya = B.by(H.b[r].y0), yb = B.by(H.b[r].y1);
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) B.rank[size_t(fill[size_t(y) * B.nx + x]++)] = int32_t(r);
    }
  }
  st.ms_bins = ms_since(t);

  // 3a. For every P and every Q after it in H with rear(Q) < front(P), in parallel:
  // fails[P] = the Qs for which Test_Polyhedra(P, Q) fails (they must go before P);
  // succ[P] = the Qs that must wait for P (P found behind Q).
  t = Clock::now();
  const size_t grain = 1024;
  const size_t nchunks = (nv + grain - 1) / grain;
  struct Lists {
    std::vector<int32_t> succ, fail;
    std::vector<int32_t> soff, foff;  // per P of the chunk, grain + 1 entries
  };
  std::vector<Lists> lists(nchunks);
  std::vector<SortStats> tstats(size_t(pool.size()));
  pool.parallel_for(nv, grain, [&](size_t b, size_t e, int w) {
    Lists& L = lists[b / grain];
    L.soff.assign(1, 0);
    L.foff.assign(1, 0);
    SortStats& s = tstats[size_t(w)];
    Poly P, Q;
    for (size_t i = b; i < e; ++i) {
      const int32_t p = int32_t(first_valid + i);
      tester.load(p, P);
      const int xa = B.bx(H.b[p].x0), xb = B.bx(H.b[p].x1), ya = B.by(H.b[p].y0), yb = B.by(H.b[p].y1);
      const size_t f0 = L.fail.size();
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) {
          const size_t bin = size_t(y) * B.nx + x;
          const int32_t* lo = B.rank.data() + B.start[bin];
          const int32_t* hi = B.rank.data() + B.start[bin + 1];
          for (const int32_t* it = std::upper_bound(lo, hi, p); it < hi; ++it) {
            const int32_t q = *it;
            if (!(H.b[q].rear < H.b[p].front - tol.z)) break;
            // Count the pair once: in the first bin that P and Q share.
            if (std::max(xa, H.b[q].bx0) != x || std::max(ya, H.b[q].by0) != y) continue;
            ++s.candidate_pairs;
            bool ql = false;
            int which;
            const Verdict v = tester.run(p, P, q, Q, ql, which);
            if (v != kFail) {
              ++s.decided[which - 1];
              if (v == kBehind) L.succ.push_back(q);
              continue;
            }
            ++s.failed;
            L.fail.push_back(q);
            bool pl = true;
            ++s.reverse_tests;
            if (tester.run(q, Q, p, P, pl, which) == kFail)  // neither may go first: a cycle
              L.succ.push_back(q);
          }
        }
      std::sort(L.fail.begin() + long(f0), L.fail.end());
      L.soff.push_back(int32_t(L.succ.size()));
      L.foff.push_back(int32_t(L.fail.size()));
    }
  });
  for (const auto& s : tstats) {
    st.candidate_pairs += s.candidate_pairs;
    st.failed += s.failed;
    st.reverse_tests += s.reverse_tests;
    for (int k = 0; k < 5; ++k) st.decided[k] += s.decided[k];
  }
  auto list_of = [&](int32_t r, bool fail) -> std::pair<const int32_t*, const int32_t*> {
    const size_t i = size_t(r) - first_valid;
    const Lists& L = lists[i / grain];
    const size_t k = i % grain;
    const auto& off = fail ? L.foff : L.soff;
    const int32_t* base = fail ? L.fail.data() : L.succ.data();
    return {base + off[k], base + off[k + 1]};
  };
  // Predecessors (transpose of succ): for each Q, the Ps before it found behind it,
  // in H order. Sequential on purpose: counting with atomics from both threads made
  // the cache lines of nearby Qs bounce between the cores.
  std::vector<int64_t> pbeg(n + 1, 0);
  for (const Lists& L : lists)
    for (int32_t q : L.succ) ++pbeg[size_t(q) + 1];
  for (size_t r = 0; r < n; ++r) pbeg[r + 1] += pbeg[r];
  std::vector<int32_t> pred(static_cast<size_t>(pbeg[n]));
  {
    std::vector<int64_t> fillp(pbeg.begin(), pbeg.end() - 1);
    for (size_t i = 0; i < nv; ++i) {
      const int32_t p = int32_t(first_valid + i);
      auto [x, y] = list_of(p, false);
      for (; x < y; ++x) pred[size_t(fillp[size_t(*x)]++)] = p;
    }
  }
  st.ms_tests = ms_since(t);

  // 3b. The list walk with tagging (sequential). The head P is emitted when no Q still
  // in H blocks it: for P at the front of H those are its failing Qs; a moved P is also
  // blocked by cells before it in H that must go first (its predecessors, tested again
  // as Test_Polyhedra(P, pred)) and, as in the paper, by cells wholly behind it in Z
  // (found in the bins) that Test_Polyhedra rejects.
  t = Clock::now();
  std::vector<uint8_t> emitted(n, 0), tagged(n, 0);
  for (size_t r = 0; r < first_valid; ++r) emitted[r] = 1;
  std::vector<int32_t> resume(n, 0);
  std::vector<int64_t> cursor(B.start.begin(), B.start.end() - 1);
  std::vector<int32_t> stack;
  Poly P, Q;
  SortStats& ws = st;
  auto emit = [&](int32_t r) {
    emitted[size_t(r)] = 1;
    out.push_back(H.id[size_t(r)]);
  };
  std::vector<int64_t> presume(pbeg.begin(), pbeg.end() - 1);
  auto blocker_before = [&](int32_t p) -> int32_t {
    tester.load(p, P);
    // Cells before p in H, within their window, found behind p: Test_Polyhedra(p, q) is
    // run on those still in H (a q whose projection misses p's passes it). A result is
    // final, so the list is walked once.
    int64_t& k = presume[size_t(p)];
    for (; k < pbeg[size_t(p) + 1]; ++k) {
      const int32_t q = pred[size_t(k)];
      if (emitted[size_t(q)]) continue;
      bool ql = false;
      int which;
      ++ws.candidate_pairs;
      const Verdict v = tester.run(p, P, q, Q, ql, which);
      if (v == kFail) return ++ws.failed, q;
      ++ws.decided[which - 1];
    }
    // Cells before p in H and wholly behind it in Z, as in the paper.
    const int xa = B.bx(H.b[p].x0), xb = B.bx(H.b[p].x1), ya = B.by(H.b[p].y0), yb = B.by(H.b[p].y1);
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) {
        const size_t bin = size_t(y) * B.nx + x;
        int64_t& c = cursor[bin];
        while (c < B.start[bin + 1] && emitted[size_t(B.rank[size_t(c)])]) ++c;
        for (int64_t j = c; j < B.start[bin + 1]; ++j) {
          const int32_t q = B.rank[size_t(j)];
          if (q >= p) break;
          if (emitted[size_t(q)] || H.b[p].rear < H.b[q].front - tol.z) continue;
          if (std::max(xa, H.b[q].bx0) != x || std::max(ya, H.b[q].by0) != y) continue;
          bool ql = false;
          int which;
          ++ws.candidate_pairs;
          const Verdict v = tester.run(p, P, q, Q, ql, which);
          if (v == kFail) return ++ws.failed, q;
          ++ws.decided[which - 1];
        }
      }
    return -1;
  };
  for (size_t pos = first_valid; pos < n; ++pos) {
    if (emitted[pos]) continue;
    stack.assign(1, int32_t(pos));
    while (!stack.empty()) {
      const int32_t p = stack.back();
      if (emitted[size_t(p)]) {
        stack.pop_back();
        continue;
      }
      int32_t blocker = -1;
      if (size_t(p) != pos || stack.size() > 1) blocker = blocker_before(p);
      if (blocker < 0) {
        auto [a, e] = list_of(p, true);
        int32_t& k = resume[size_t(p)];
        while (a + k < e && emitted[size_t(a[k])]) ++k;
        if (a + k < e) blocker = a[k];
      }
      if (blocker < 0) {
        emit(p);
        stack.pop_back();
      } else if (tagged[size_t(blocker)]) {
        // A cycle: render first the one whose front-most Z is farther from the eye.
        ++st.cycles;
        emit(H.b[size_t(blocker)].front < H.b[size_t(p)].front ? blocker : p);
      } else {
        tagged[size_t(blocker)] = 1;
        ++st.moved;
        stack.push_back(blocker);
      }
    }
  }
  st.ms_walk = ms_since(t);
  st.ms_total = ms_since(t_start);
  if (out.size() != n) throw std::logic_error("visibility_sort lost cells");
  return out;
}

// ---------------------------------------------------------------------------------
// SortMethod::Adjacency. Two convex cells sharing a face lie on opposite sides of its
// plane, so the one on the eye's side is in front along every ray crossing both: each
// shared face gives an exact edge of the visibility graph (as in Williams' MPVO). Along
// a ray, consecutive cells either share the face the ray crosses, or the ray leaves
// the mesh between them: it exits P through a boundary face of P facing the eye and
// enters Q through a boundary face of Q facing away from it. So the shared faces plus
// the pairs (P with a front-facing boundary face, Q with a back-facing one) whose
// projections overlap order every ray's cells, and only those pairs need the paper's
// tests. A shared face whose plane cannot decide (the eye in its plane within round-
// off, a flat or warped cell) counts as a boundary face facing both ways for both
// cells. The graph is then sorted topologically; a cycle is found by tagging (walking
// to predecessors not yet emitted until a tagged cell comes back) and broken by the
// paper's rule.

// Sign of the eye's side of a face with points v[0..k) (k = 3 or 4) relative to the
// normal of its vertex order: +1, -1, or 0 when any corner triangle is too close to
// edge-on to tell or the corners disagree (a warped quadrilateral seen edge-on).
int eye_side(const Vec3* v, int k, const Vec3& nrm, const ScreenSpace& ss) {
  int sign = 0;
  const int corners = k == 3 ? 1 : 4;
  for (int i = 0; i < corners; ++i) {
    const Vec3& a = v[(i + k - 1) % k];
    const Vec3& b = v[i];
    const Vec3& c = v[(i + 1) % k];
    const Vec3 cr = cross(b - a, c - b);
    const double cn = norm(cr);
    if (k == 4) {
      const double al = dot(cr, nrm);
      if (al <= 1e-9 * cn * norm(nrm)) {
        if (cn <= 1e-12 * norm(nrm)) continue;  // a straight corner decides nothing
        return 0;                               // a corner turning the other way
      }
    }
    const Vec3 w = ss.perspective ? ss.eye - b : -1.0 * ss.d;
    const double o = dot(cr, w);
    if (!(std::abs(o) > 1e-10 * cn * norm(w))) return 0;
    const int sg = o > 0 ? 1 : -1;
    if (sign != 0 && sg != sign) return 0;
    sign = sg;
  }
  return sign;
}

// Newell normal (not normalised) and centre of a face.
void face_frame(const Vec3* v, int k, Vec3& n, Vec3& fc) {
  n = {0, 0, 0}, fc = {0, 0, 0};
  for (int i = 0; i < k; ++i) {
    const Vec3& p = v[i];
    const Vec3& q = v[(i + 1) % k];
    n.x += (p.y - q.y) * (p.z + q.z);
    n.y += (p.z - q.z) * (p.x + q.x);
    n.z += (p.x - q.x) * (p.y + q.y);
    fc = fc + p;
  }
  fc = (1.0 / k) * fc;
}

// The side of a face's plane a cell's centre is on: -1 (n points out of the cell), +1,
// or 0 when the centre is (nearly) in the plane (a flat cell).
int centre_side(const Vec3& n, const Vec3& fc, const Vec3& cen) {
  const double nn = norm(n);
  const double s = dot(n, cen - fc);
  if (!(std::abs(s) > 1e-9 * nn * std::sqrt(nn))) return 0;
  return s > 0 ? 1 : -1;
}

constexpr int8_t kFront = 1;  // the neighbour is in front of the cell: cell -> neighbour
constexpr int8_t kBack = -1;  // the neighbour is behind: neighbour -> cell
constexpr int8_t kBound = 2;  // no (valid) neighbour: a boundary face
constexpr int8_t kAmbig = 3;  // shared but undecided: a boundary face facing both ways

std::vector<int64_t> adjacency_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                                    int height) {
  const auto t_start = Clock::now();
  st.adjacency = true;
  const size_t n = m.n_cells();
  st.cells = int64_t(n);
  std::vector<int64_t> out;
  out.reserve(n);
  const FaceAdjacency& A = m.adjacency();
  const ScreenSpace ss(camera, width, height);

  // 1. View transform; validity (wholly in front of the camera) and world centre of
  // every cell.
  auto t = Clock::now();
  std::vector<Vec3> sp;
  std::vector<uint8_t> ok;
  transform_points(m, ss, pool, sp, ok);
  const auto& wp = m.all_points();
  const bool all_valid = std::all_of(ok.begin(), ok.end(), [](uint8_t o) { return o != 0; });
  std::vector<uint8_t> valid(n, 1);
  if (!all_valid) {
    pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
      for (size_t c = b; c < e; ++c) {
        const int32_t* g = m.cell_points(c);
        bool v = true;
        for (int i = 0; i < m.cell_size(c); ++i) v = v && ok[size_t(g[i])];
        valid[c] = v;
      }
    });
    for (size_t c = 0; c < n; ++c)
      if (!valid[c]) out.push_back(int64_t(c));
  }
  auto centre = [&](size_t c) {
    const int32_t* g = m.cell_points(c);
    Vec3 s{0, 0, 0};
    for (int i = 0; i < m.cell_size(c); ++i) s = s + wp[size_t(g[i])];
    return (1.0 / m.cell_size(c)) * s;
  };
  const double eye_norm = norm(ss.eye);
  st.behind_camera = int64_t(out.size());
  st.ms_transform = ms_since(t);

  // 2. Orientation of every shared face; roles of the cells with boundary faces.
  t = Clock::now();
  const size_t nslots = A.cell_of_slot.size();
  std::vector<int8_t> facing(nslots, kBound);
  auto face_points = [&](int32_t slot, Vec3 v[4]) {
    const size_t c = size_t(A.cell_of_slot[size_t(slot)]);
    const CellShape& sh = cell_shape(m.type(c));
    const auto& fv = sh.faces[size_t(slot - A.slot_begin[c])];
    const int32_t* g = m.cell_points(c);
    const int k = fv[3] < 0 ? 3 : 4;
    for (int i = 0; i < k; ++i) v[i] = wp[size_t(g[fv[size_t(i)]])];
    return k;
  };
  std::vector<int64_t> undecided(size_t(pool.size()), 0);
  pool.parallel_for(A.interior.size(), 16384, [&](size_t b, size_t e, int w) {
    for (size_t i = b; i < e; ++i) {
      const int32_t sa = A.interior[i], sb = A.partner[size_t(sa)];
      const uint8_t kind = A.kind[i];
      if (kind == FaceAdjacency::kTriangle && all_valid) {
        // The common case: the eye's side of the face's plane (unit normal from a to b).
        const FaceAdjacency::Plane& F = A.plane[i];
        double o, lim;
        if (ss.perspective) {
          o = F.nx * ss.eye.x + F.ny * ss.eye.y + F.nz * ss.eye.z - F.d;
          lim = 1e-10 * (eye_norm + std::abs(F.d));
        } else {
          o = -(F.nx * ss.d.x + F.ny * ss.d.y + F.nz * ss.d.z);
          lim = 1e-10;
        }
        if (o > lim) facing[size_t(sa)] = kFront, facing[size_t(sb)] = kBack;
        else if (o < -lim) facing[size_t(sa)] = kBack, facing[size_t(sb)] = kFront;
        else facing[size_t(sa)] = facing[size_t(sb)] = kAmbig, ++undecided[size_t(w)];
        continue;
      }
      const int32_t ca = A.cell_of_slot[size_t(sa)], cb = A.cell_of_slot[size_t(sb)];
      if (!valid[size_t(ca)] || !valid[size_t(cb)]) continue;  // kBound for the valid one
      if (kind == FaceAdjacency::kFlat) {
        facing[size_t(sa)] = facing[size_t(sb)] = kAmbig, ++undecided[size_t(w)];
        continue;
      }
      Vec3 v[4], nrm, fc;
      const int k = face_points(sa, v);
      face_frame(v, k, nrm, fc);
      const int ea = centre_side(nrm, fc, centre(size_t(ca))), eb = centre_side(nrm, fc, centre(size_t(cb)));
      const int es = (ea != 0 && eb == -ea) ? eye_side(v, k, nrm, ss) : 0;
      if (es == 0) {
        facing[size_t(sa)] = facing[size_t(sb)] = kAmbig;
        ++undecided[size_t(w)];
        continue;
      }
      const bool b_front = (es > 0) == (ea < 0);  // the eye on b's side
      facing[size_t(sa)] = b_front ? kFront : kBack;
      facing[size_t(sb)] = b_front ? kBack : kFront;
    }
  });
  st.interior_faces = int64_t(A.interior.size());
  for (int64_t u : undecided) st.undecided_faces += u;
  // role: bit 0 has a boundary face facing the eye (F), bit 1 one facing away (G).
  std::vector<uint8_t> role(n, 0);
  std::vector<int32_t> indeg(n, 0);
  pool.parallel_for(n, 8192, [&](size_t b, size_t e, int) {
    for (size_t c = b; c < e; ++c) {
      if (!valid[c]) continue;
      int deg = 0;
      uint8_t r = 0;
      for (int32_t s = A.slot_begin[c]; s < A.slot_begin[c + 1]; ++s) {
        const int8_t f = facing[size_t(s)];
        if (f == kBack) ++deg;
        else if (f == kAmbig) r = 3;
        else if (f == kBound && r != 3) {
          Vec3 v[4], nrm, fc;
          const int k = face_points(s, v);
          face_frame(v, k, nrm, fc);
          const int ec = centre_side(nrm, fc, centre(c));
          const int es = ec != 0 ? eye_side(v, k, nrm, ss) : 0;
          if (es == 0) r = 3;
          else r |= ((es > 0) == (ec < 0)) ? 1 : 2;  // the eye outside: facing it
        }
      }
      indeg[c] = deg;
      role[c] = r;
    }
  });
  st.ms_presort = ms_since(t);

  // 3. The tested cells (with a boundary face), their screen boxes, faces and vertices.
  t = Clock::now();
  ListH H;
  for (size_t c = 0; c < n; ++c)
    if (valid[c] && role[c]) H.id.push_back(int64_t(c));
  const size_t ns = H.id.size();
  st.tested_cells = int64_t(ns);
  H.b.resize(ns);
  std::vector<int64_t> fbeg(ns + 1, 0), vbeg(ns + 1, 0);
  for (size_t r = 0; r < ns; ++r) {
    const CellShape& sh = cell_shape(m.type(size_t(H.id[r])));
    fbeg[r + 1] = fbeg[r] + sh.n_faces;
    vbeg[r + 1] = vbeg[r] + sh.n_points;
  }
  double zlo = std::numeric_limits<double>::infinity(), zhi = -zlo;
  double gx0 = zlo, gx1 = -zlo, gy0 = zlo, gy1 = -zlo, ext = 0;
  std::vector<Vec3> rv(static_cast<size_t>(vbeg[ns]));
  for (size_t r = 0; r < ns; ++r) {
    const size_t c = size_t(H.id[r]);
    const int32_t* g = m.cell_points(c);
    Box& B = H.b[r];
    B.x0 = B.y0 = B.rear = std::numeric_limits<double>::infinity();
    B.x1 = B.y1 = B.front = -B.x0;
    for (int i = 0; i < m.cell_size(c); ++i) {
      const Vec3& p = sp[size_t(g[i])];
      rv[size_t(vbeg[r]) + size_t(i)] = p;
      B.x0 = std::min(B.x0, p.x), B.x1 = std::max(B.x1, p.x);
      B.y0 = std::min(B.y0, p.y), B.y1 = std::max(B.y1, p.y);
      B.rear = std::min(B.rear, p.z), B.front = std::max(B.front, p.z);
    }
    zlo = std::min(zlo, B.rear), zhi = std::max(zhi, B.front);
    gx0 = std::min(gx0, B.x0), gx1 = std::max(gx1, B.x1);
    gy0 = std::min(gy0, B.y0), gy1 = std::max(gy1, B.y1);
    ext += std::max(B.x1 - B.x0, B.y1 - B.y0);
  }
  std::vector<std::pair<int32_t, int32_t>> edges;  // (before, after), cell ids
  if (ns > 0) {
    const double scale = std::max({double(width), double(height), gx1 - gx0, gy1 - gy0, zhi - zlo});
    const Tol tol{1e-9 * scale, 1e-9 * scale, 1e-8 * scale};
    std::vector<Face> faces(static_cast<size_t>(fbeg[ns]));
    pool.parallel_for(ns, 4096, [&](size_t b, size_t e, int) {
      for (size_t r = b; r < e; ++r) make_faces(m, size_t(H.id[r]), sp, tol, faces.data() + fbeg[r]);
    });
    PairTester tester{m, sp, H, faces, fbeg, rv, vbeg, tol};
    // Bins of the cells with a back-facing boundary face (the Qs).
    Bins B;
    B.fit(gx0, gx1, gy0, gy1, ext, ns, scale);
    const size_t nb = size_t(B.nx) * size_t(B.ny);
    st.bins = int64_t(nb);
    for (size_t r = 0; r < ns; ++r) H.b[r].bx0 = B.bx(H.b[r].x0), H.b[r].by0 = B.by(H.b[r].y0);
    auto for_bins = [&](size_t r, auto&& fn) {
      const int xa = B.bx(H.b[r].x0), xb = B.bx(H.b[r].x1), ya = B.by(H.b[r].y0), yb = B.by(H.b[r].y1);
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) fn(size_t(y) * size_t(B.nx) + size_t(x), x, y);
    };
    for (size_t r = 0; r < ns; ++r)
      if (role[size_t(H.id[r])] & 2) for_bins(r, [&](size_t bin, int, int) { ++B.start[bin + 1]; });
    for (size_t k = 0; k < nb; ++k) B.start[k + 1] += B.start[k];
    B.rank.resize(size_t(B.start[nb]));
    {
      std::vector<int64_t> fill(B.start.begin(), B.start.end() - 1);
      for (size_t r = 0; r < ns; ++r)
        if (role[size_t(H.id[r])] & 2)
          for_bins(r, [&](size_t bin, int, int) { B.rank[size_t(fill[bin]++)] = int32_t(r); });
    }
    st.ms_bins = ms_since(t);

    // 4. Every P with a front-facing boundary face against the Qs in its bins.
    t = Clock::now();
    const int nw = pool.size();
    std::vector<std::vector<std::pair<int32_t, int32_t>>> wedges(static_cast<size_t>(nw));
    std::vector<SortStats> tstats(static_cast<size_t>(nw));
    pool.parallel_for(ns, 256, [&](size_t b, size_t e, int w) {
      auto& E = wedges[size_t(w)];
      SortStats& s = tstats[size_t(w)];
      Poly P, Q;
      for (size_t i = b; i < e; ++i) {
        const int32_t p = int32_t(i);
        const int32_t cp = int32_t(H.id[i]);
        if (!(role[size_t(cp)] & 1)) continue;
        tester.load(p, P);
        const Box& bp = H.b[i];
        const int xa = B.bx(bp.x0), ya = B.by(bp.y0);
        for_bins(i, [&](size_t bin, int x, int y) {
          for (int64_t j = B.start[bin]; j < B.start[bin + 1]; ++j) {
            const int32_t q = B.rank[size_t(j)];
            if (q == p) continue;
            const Box& bq = H.b[size_t(q)];
            // Count the pair once: in the first bin that P and Q share.
            if (std::max(xa, bq.bx0) != x || std::max(ya, bq.by0) != y) continue;
            const int32_t cq = int32_t(H.id[size_t(q)]);
            // Q wholly behind P: Q is not entered in front of P's exit face.
            if (!(bp.rear < bq.front - tol.z)) continue;
            // P wholly behind Q: P goes first if their extents overlap.
            if (!(bq.rear < bp.front - tol.z)) {
              if (bp.x1 <= bq.x0 + tol.xy || bq.x1 <= bp.x0 + tol.xy || bp.y1 <= bq.y0 + tol.xy ||
                  bq.y1 <= bp.y0 + tol.xy)
                continue;
              tester.load(q, Q);
              if (!projections_overlap(P, Q, tol)) continue;
              E.emplace_back(cp, cq);
              ++s.z_edges;
              continue;
            }
            ++s.candidate_pairs;
            bool ql = false;
            int which;
            const Verdict v = tester.run(p, P, q, Q, ql, which);
            // An edge only where the projections share area (so that some ray crosses
            // both): a separating plane (tests 3, 4) or a touching edge orders any two
            // cells, also two no ray crosses, and such an order can close a false cycle
            // with the others (two cells sharing an edge are apart from both sides of
            // the planes through it).
            if (v != kFail) {
              ++s.decided[which - 1];
              if (v == kBehind && projections_overlap(P, Q, tol)) E.emplace_back(cp, cq), ++s.test_edges;
              continue;
            }
            ++s.failed;
            if (!projections_overlap(P, Q, tol)) continue;
            ++s.reverse_tests;
            bool pl = true;
            const Verdict rv2 = tester.run(q, Q, p, P, pl, which);
            if (rv2 == kSeparate) continue;
            E.emplace_back(cq, cp), ++s.test_edges;  // Q behind P (or neither: a cycle)
            if (rv2 == kFail) E.emplace_back(cp, cq), ++s.test_edges;
          }
        });
      }
    });
    for (const auto& s : tstats) {
      st.candidate_pairs += s.candidate_pairs;
      st.failed += s.failed;
      st.reverse_tests += s.reverse_tests;
      st.z_edges += s.z_edges;
      st.test_edges += s.test_edges;
      for (int k = 0; k < 5; ++k) st.decided[k] += s.decided[k];
    }
    for (auto& E : wedges) edges.insert(edges.end(), E.begin(), E.end());
    st.ms_tests = ms_since(t);
  }

  // 5. Topological sort (Kahn) of the shared-face edges and the tested pairs' edges.
  t = Clock::now();
  std::vector<int32_t> obeg(n + 1, 0), ibeg(n + 1, 0);
  for (const auto& e : edges) ++obeg[size_t(e.first) + 1], ++ibeg[size_t(e.second) + 1];
  for (size_t c = 0; c < n; ++c) obeg[c + 1] += obeg[c], ibeg[c + 1] += ibeg[c];
  std::vector<int32_t> osucc(edges.size()), ipred(edges.size());
  {
    std::vector<int32_t> fo(obeg.begin(), obeg.end() - 1), fi(ibeg.begin(), ibeg.end() - 1);
    for (const auto& e : edges) {
      osucc[size_t(fo[size_t(e.first)]++)] = e.second;
      ipred[size_t(fi[size_t(e.second)]++)] = e.first;
      ++indeg[size_t(e.second)];
    }
  }
  std::vector<uint8_t> emitted(n, 0), tagged(n, 0);
  for (size_t c = 0; c < n; ++c) emitted[c] = !valid[c];
  std::vector<int32_t> stack, path;
  for (size_t c = n; c-- > 0;)
    if (valid[c] && indeg[c] == 0) stack.push_back(int32_t(c));
  // A cell goes on the stack once, when its count of predecessors left reaches 0; a
  // cell emitted to break a cycle gets a count that never does.
  auto release = [&](int32_t d) {
    if (--indeg[size_t(d)] == 0) stack.push_back(d);
  };
  auto emit = [&](int32_t c) {
    emitted[size_t(c)] = 1;
    out.push_back(c);
    for (int32_t s = A.slot_begin[size_t(c)]; s < A.slot_begin[size_t(c) + 1]; ++s)
      if (facing[size_t(s)] == kFront) release(A.nbr[size_t(s)]);
    if (role[size_t(c)])  // tested pairs' edges join tested cells only
      for (int32_t k = obeg[size_t(c)]; k < obeg[size_t(c) + 1]; ++k) release(osucc[size_t(k)]);
  };
  auto force = [&](int32_t c) {
    indeg[size_t(c)] = std::numeric_limits<int32_t>::min() / 2;
    emit(c);
  };
  auto front_z = [&](int32_t c) {
    double z = -std::numeric_limits<double>::infinity();
    const int32_t* g = m.cell_points(size_t(c));
    for (int i = 0; i < m.cell_size(size_t(c)); ++i) z = std::max(z, sp[size_t(g[i])].z);
    return z;
  };
  auto unemitted_pred = [&](int32_t c) -> int32_t {
    for (int32_t s = A.slot_begin[size_t(c)]; s < A.slot_begin[size_t(c) + 1]; ++s)
      if (facing[size_t(s)] == kBack) {
        const int32_t d = A.nbr[size_t(s)];
        if (!emitted[size_t(d)]) return d;
      }
    for (int32_t k = ibeg[size_t(c)]; k < ibeg[size_t(c) + 1]; ++k)
      if (!emitted[size_t(ipred[size_t(k)])]) return ipred[size_t(k)];
    return -1;
  };
  size_t scan = 0;
  while (out.size() < n) {
    while (!stack.empty()) {
      const int32_t c = stack.back();
      stack.pop_back();
      emit(c);
    }
    if (out.size() >= n) break;
    // Stalled: every cell left waits for another. Walk to predecessors, tagging, until
    // a tagged cell comes back: a cycle; render first the one of the two whose
    // front-most Z is farther from the eye.
    while (emitted[scan]) ++scan;
    int32_t cur = int32_t(scan);
    path.assign(1, cur);
    tagged[size_t(cur)] = 1;
    for (;;) {
      const int32_t q = unemitted_pred(cur);
      if (q < 0) {  // cannot happen (indeg counts the predecessors left); be safe
        force(cur);
        break;
      }
      if (tagged[size_t(q)]) {
        ++st.cycles;
        force(front_z(q) < front_z(cur) ? q : cur);
        break;
      }
      tagged[size_t(q)] = 1;
      ++st.moved;
      path.push_back(q);
      cur = q;
    }
    for (int32_t c : path) tagged[size_t(c)] = 0;
  }
  st.ms_walk = ms_since(t);
  st.ms_total = ms_since(t_start);
  if (out.size() != n) throw std::logic_error("visibility_sort lost cells");
  return out;
}

}  // namespace

std::vector<int64_t> visibility_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                                     int height, SortMethod method) {
  st = SortStats{};
  camera.validate();
  if (m.n_cells() == 0) return {};
  if (method == SortMethod::NNS) return nns_sort(m, camera, pool, st, width, height);
  const auto t = Clock::now();
  const FaceAdjacency& A = m.adjacency();
  const double ms_adj = ms_since(t);
  if (method == SortMethod::Auto && 2 * A.boundary_cells > int64_t(m.n_cells()))
    return nns_sort(m, camera, pool, st, width, height);
  auto ids = adjacency_sort(m, camera, pool, st, width, height);
  st.ms_adjacency = ms_adj > 0.5 * A.ms_build ? A.ms_build : 0.0;
  st.ms_total += ms_adj;
  return ids;
}

}  // namespace cube3::mesh
