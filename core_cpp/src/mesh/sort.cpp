// The NNS visibility sort of convex polyhedra [Stein, Becker, Max: "The Sorting
// Algorithm", "Non-planar Faces"]; see cube3/mesh_sort.hpp for the stages.
#include "cube3/mesh_sort.hpp"

#include <algorithm>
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

// A polyhedron in screen space with its face planes (outward unit normals).
struct Poly {
  int nv = 0, nf = 0, ne = 0;
  const CellShape* sh = nullptr;
  Vec3 v[8];
  double pl[6][4];     // a, b, c, d of a x + b y + c z + d (> 0 outside)
  double delta[6];     // per-face tolerance
  int8_t facing[6];    // +1 front (normal towards the eye, c > 0), -1 back, 0 edge-on or degenerate
};

struct Tol {
  double xy;     // screen-space distance below which extents count as touching
  double z;      // depth comparisons
  double plane;  // floor of the per-face delta (round-off of shared vertices)
};

void build_poly(const Mesh& m, size_t c, const std::vector<Vec3>& sp, const Tol& tol, Poly& P) {
  const CellShape& sh = cell_shape(m.type(c));
  P.sh = &sh;
  P.nv = sh.n_points;
  P.nf = sh.n_faces;
  P.ne = sh.n_edges;
  const int32_t* g = m.cell_points(c);
  Vec3 ctr{0, 0, 0};
  for (int i = 0; i < P.nv; ++i) {
    P.v[i] = sp[g[i]];
    ctr = ctr + P.v[i];
  }
  ctr = (1.0 / P.nv) * ctr;
  for (int f = 0; f < P.nf; ++f) {
    const auto& fv = sh.faces[f];
    const int n = fv[3] < 0 ? 3 : 4;
    // Newell's method: the average normal of a possibly non-planar face.
    double a = 0, b = 0, cc = 0;
    Vec3 fc{0, 0, 0};
    for (int i = 0; i < n; ++i) {
      const Vec3& p = P.v[fv[i]];
      const Vec3& q = P.v[fv[(i + 1) % n]];
      a += (p.y - q.y) * (p.z + q.z);
      b += (p.z - q.z) * (p.x + q.x);
      cc += (p.x - q.x) * (p.y + q.y);
      fc = fc + p;
    }
    fc = (1.0 / n) * fc;  // the face's centre of gravity lies on the average plane
    const double len = std::sqrt(a * a + b * b + cc * cc);
    if (!(len > 0)) {
      P.facing[f] = 0;
      P.pl[f][0] = P.pl[f][1] = P.pl[f][2] = P.pl[f][3] = 0;
      P.delta[f] = 0;
      continue;
    }
    a /= len, b /= len, cc /= len;
    double d = -(a * fc.x + b * fc.y + cc * fc.z);
    if (a * ctr.x + b * ctr.y + cc * ctr.z + d > 0) a = -a, b = -b, cc = -cc, d = -d;  // outward
    double dev = 0;
    for (int i = 0; i < n; ++i) {
      const Vec3& p = P.v[fv[i]];
      dev = std::max(dev, std::abs(a * p.x + b * p.y + cc * p.z + d));
    }
    P.pl[f][0] = a, P.pl[f][1] = b, P.pl[f][2] = cc, P.pl[f][3] = d;
    P.delta[f] = std::max(dev, tol.plane);
    P.facing[f] = cc > 1e-12 ? 1 : (cc < -1e-12 ? -1 : 0);
  }
}

// All vertices of `A` on the outer side of face f of `B` (within B's delta).
bool outside_face(const Poly& B, int f, const Poly& A) {
  const double* p = B.pl[f];
  const double lim = -B.delta[f];
  for (int i = 0; i < A.nv; ++i)
    if (p[0] * A.v[i].x + p[1] * A.v[i].y + p[2] * A.v[i].z + p[3] < lim) return false;
  return true;
}

// Test 3: P behind a back-facing plane of Q.
bool test_behind_back_plane(const Poly& P, const Poly& Q) {
  for (int f = 0; f < Q.nf; ++f)
    if (Q.facing[f] < 0 && outside_face(Q, f, P)) return true;
  return false;
}

// Test 4: Q in front of a front-facing plane of P.
bool test_front_plane(const Poly& P, const Poly& Q) {
  for (int f = 0; f < P.nf; ++f)
    if (P.facing[f] > 0 && outside_face(P, f, Q)) return true;
  return false;
}

// The depth interval [zb, zf] of A on the screen line through (x, y); false if the
// line misses A.
bool interval_at(const Poly& A, double x, double y, const Tol& tol, double& zb, double& zf) {
  zb = -std::numeric_limits<double>::infinity();
  zf = std::numeric_limits<double>::infinity();
  for (int f = 0; f < A.nf; ++f) {
    const double* p = A.pl[f];
    const double h = p[0] * x + p[1] * y + p[3];
    if (A.facing[f] == 0) {
      if (p[2] == 0 && p[0] == 0 && p[1] == 0) continue;  // degenerate face
      if (std::abs(p[2]) <= 1e-12) {
        if (h > tol.xy) return false;
        continue;
      }
    }
    const double z = -h / p[2];
    if (p[2] > 0) zf = std::min(zf, z);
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
// Returns true when P may be drawn before Q.
bool test_edges(const Poly& P, const Poly& Q, const Tol& tol) {
  for (int i = 0; i < P.ne; ++i) {
    const Vec3& a = P.v[P.sh->edges[i][0]];
    const Vec3& b = P.v[P.sh->edges[i][1]];
    const double ex = b.x - a.x, ey = b.y - a.y;
    for (int j = 0; j < Q.ne; ++j) {
      const Vec3& c = Q.v[Q.sh->edges[j][0]];
      const Vec3& d = Q.v[Q.sh->edges[j][1]];
      const double fx = d.x - c.x, fy = d.y - c.y;
      const double den = ex * fy - ey * fx;
      if (std::abs(den) <= 1e-300) continue;
      const double gx = c.x - a.x, gy = c.y - a.y;
      const double s = (gx * fy - gy * fx) / den;
      const double t = (gx * ey - gy * ex) / den;
      constexpr double m = 1e-9;
      if (!(s > m && s < 1 - m && t > m && t < 1 - m)) continue;
      const double zp = a.z + s * (b.z - a.z), zq = c.z + t * (d.z - c.z);
      if (zp < zq - tol.z) return true;
      if (zp > zq + tol.z) return false;
    }
  }
  double zb, zf;
  for (int i = 0; i < Q.nv; ++i)
    if (interval_at(P, Q.v[i].x, Q.v[i].y, tol, zb, zf)) {
      if (Q.v[i].z > zf + tol.z) return true;
      if (Q.v[i].z < zb - tol.z) return false;
    }
  for (int i = 0; i < P.nv; ++i)
    if (interval_at(Q, P.v[i].x, P.v[i].y, tol, zb, zf)) {
      if (P.v[i].z > zf + tol.z) return false;
      if (P.v[i].z < zb - tol.z) return true;
    }
  return true;
}

// Per-rank data of the list H.
struct ListH {
  std::vector<int64_t> id;
  std::vector<double> rear, front, x0, x1, y0, y1;
};

struct Bins {
  double ox = 0, oy = 0, inv = 1;
  int nx = 1, ny = 1;
  std::vector<int64_t> start;  // nx * ny + 1
  std::vector<int32_t> rank;   // ranks, ascending within a bin
  int bx(double x) const { return std::clamp(int(std::floor((x - ox) * inv)), 0, nx - 1); }
  int by(double y) const { return std::clamp(int(std::floor((y - oy) * inv)), 0, ny - 1); }
};

// Test_Polyhedra(P, Q) of the paper, tests in order of cost. Returns true when P
// may be rendered before Q; `which` gets the deciding test (1..5) or 0.
struct PairTester {
  const Mesh& m;
  const std::vector<Vec3>& sp;
  const ListH& H;
  Tol tol;
  bool run(int32_t p, const Poly& P, int32_t q, Poly& Q, int& which) const {
    if (H.x1[p] <= H.x0[q] + tol.xy || H.x1[q] <= H.x0[p] + tol.xy) return which = 1, true;
    if (H.y1[p] <= H.y0[q] + tol.xy || H.y1[q] <= H.y0[p] + tol.xy) return which = 2, true;
    build_poly(m, size_t(H.id[q]), sp, tol, Q);
    if (test_behind_back_plane(P, Q)) return which = 3, true;
    if (test_front_plane(P, Q)) return which = 4, true;
    if (test_edges(P, Q, tol)) return which = 5, true;
    return which = 0, false;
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

double ScreenSpace::ray_length(double x, double y, double zf, double zb) const {
  if (!perspective) return (zf - zb) / k;
  const double a = (x - 0.5 * width) / focal, b = (y - 0.5 * height) / focal;
  return (k / zb - k / zf) * std::sqrt(1.0 + a * a + b * b);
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

std::vector<int64_t> visibility_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st,
                                     int width, int height) {
  const auto t_start = Clock::now();
  st = SortStats{};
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
  H.rear.resize(n), H.front.resize(n), H.x0.resize(n), H.x1.resize(n), H.y0.resize(n), H.y1.resize(n);
  size_t first_valid = 0;
  double zlo = std::numeric_limits<double>::infinity(), zhi = -zlo;
  double gx0 = zlo, gx1 = -zlo, gy0 = zlo, gy1 = -zlo, ext = 0;
  for (size_t r = 0; r < n; ++r) {
    const int32_t c = order[r];
    H.id[r] = c;
    H.rear[r] = rear[c], H.front[r] = front[c];
    H.x0[r] = bx0[c], H.x1[r] = bx1[c], H.y0[r] = by0[c], H.y1[r] = by1[c];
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
  PairTester tester{m, sp, H, Tol{1e-9 * scale, 1e-9 * scale, 1e-8 * scale}};

  // Screen-space bins: about one mean cell extent wide, at most ~4 per cell.
  t = Clock::now();
  Bins B;
  {
    double s = std::max(ext / double(nv), 1e-12 * scale);
    const double W = std::max(gx1 - gx0, s), Hh = std::max(gy1 - gy0, s);
    while ((W / s + 1) * (Hh / s + 1) > 4.0 * double(nv) + 16) s *= 1.25;
    B.ox = gx0, B.oy = gy0, B.inv = 1.0 / s;
    B.nx = int(W / s) + 1, B.ny = int(Hh / s) + 1;
  }
  const size_t nb = size_t(B.nx) * size_t(B.ny);
  st.bins = int64_t(nb);
  B.start.assign(nb + 1, 0);
  for (size_t r = first_valid; r < n; ++r) {
    const int xa = B.bx(H.x0[r]), xb = B.bx(H.x1[r]), ya = B.by(H.y0[r]), yb = B.by(H.y1[r]);
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) ++B.start[size_t(y) * B.nx + x + 1];
  }
  for (size_t k = 0; k < nb; ++k) B.start[k + 1] += B.start[k];
  B.rank.resize(size_t(B.start[nb]));
  {
    std::vector<int64_t> fill(B.start.begin(), B.start.end() - 1);
    for (size_t r = first_valid; r < n; ++r) {
      const int xa = B.bx(H.x0[r]), xb = B.bx(H.x1[r]), ya = B.by(H.y0[r]), yb = B.by(H.y1[r]);
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) B.rank[size_t(fill[size_t(y) * B.nx + x]++)] = int32_t(r);
    }
  }
  st.ms_bins = ms_since(t);

  // 3a. Test_Polyhedra(P, Q) for every P and the Qs after it in H with rear(Q) <
  // front(P), in parallel; only the failing pairs are kept (CSR by P's rank).
  t = Clock::now();
  const size_t grain = 2048;
  const size_t nchunks = (nv + grain - 1) / grain;
  std::vector<std::vector<std::pair<int32_t, int32_t>>> fails(nchunks);
  std::vector<SortStats> tstats(size_t(pool.size()));
  pool.parallel_for(nv, grain, [&](size_t b, size_t e, int w) {
    auto& fl = fails[b / grain];
    SortStats& s = tstats[size_t(w)];
    Poly P, Q;
    for (size_t i = b; i < e; ++i) {
      const int32_t p = int32_t(first_valid + i);
      bool built = false;
      const int xa = B.bx(H.x0[p]), xb = B.bx(H.x1[p]), ya = B.by(H.y0[p]), yb = B.by(H.y1[p]);
      const size_t f0 = fl.size();
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) {
          const size_t bin = size_t(y) * B.nx + x;
          const int32_t* lo = B.rank.data() + B.start[bin];
          const int32_t* hi = B.rank.data() + B.start[bin + 1];
          for (const int32_t* it = std::upper_bound(lo, hi, p); it < hi; ++it) {
            const int32_t q = *it;
            if (!(H.rear[q] < H.front[p] - tester.tol.z)) break;
            // Count the pair once: in the first bin that P and Q share.
            if (std::max(xa, B.bx(H.x0[q])) != x || std::max(ya, B.by(H.y0[q])) != y) continue;
            ++s.candidate_pairs;
            if (!built) build_poly(m, size_t(H.id[p]), sp, tester.tol, P), built = true;
            int which;
            if (tester.run(p, P, q, Q, which)) ++s.decided[which - 1];
            else ++s.failed, fl.emplace_back(p, q);
          }
        }
      std::sort(fl.begin() + f0, fl.end());
    }
  });
  for (const auto& s : tstats) {
    st.candidate_pairs += s.candidate_pairs;
    st.failed += s.failed;
    for (int k = 0; k < 5; ++k) st.decided[k] += s.decided[k];
  }
  std::vector<int64_t> foff(n + 1, 0);
  for (const auto& fl : fails)
    for (const auto& pq : fl) ++foff[size_t(pq.first) + 1];
  for (size_t k = 0; k < n; ++k) foff[k + 1] += foff[k];
  std::vector<int32_t> fq(static_cast<size_t>(foff[n]));
  {
    size_t at = 0;
    for (const auto& fl : fails)  // chunks in rank order, each sorted by (p, q)
      for (const auto& pq : fl) fq[at++] = pq.second;
  }
  fails.clear();
  st.ms_tests = ms_since(t);

  // 3b. The list walk with tagging (sequential).
  t = Clock::now();
  std::vector<uint8_t> emitted(n, 0), tagged(n, 0);
  for (size_t r = 0; r < first_valid; ++r) emitted[r] = 1;
  std::vector<int64_t> resume(foff.begin(), foff.end() - 1);
  std::vector<int64_t> cursor(B.start.begin(), B.start.end() - 1);
  std::vector<int32_t> stack;
  Poly P, Q;
  auto emit = [&](int32_t r) {
    emitted[size_t(r)] = 1;
    out.push_back(H.id[size_t(r)]);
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
      if (size_t(p) != pos || stack.size() > 1) {
        // A moved P: Qs before it in H that are still in the list are tested now.
        const int xa = B.bx(H.x0[p]), xb = B.bx(H.x1[p]), ya = B.by(H.y0[p]), yb = B.by(H.y1[p]);
        bool built = false;
        for (int y = ya; y <= yb; ++y)
          for (int x = xa; x <= xb; ++x) {
            const size_t bin = size_t(y) * B.nx + x;
            int64_t& c = cursor[bin];
            while (c < B.start[bin + 1] && emitted[size_t(B.rank[size_t(c)])]) ++c;
            for (int64_t k = c; k < B.start[bin + 1]; ++k) {
              const int32_t q = B.rank[size_t(k)];
              if (q >= p) break;
              if (emitted[size_t(q)] || (blocker >= 0 && q >= blocker)) continue;
              if (std::max(xa, B.bx(H.x0[q])) != x || std::max(ya, B.by(H.y0[q])) != y) continue;
              if (!built) build_poly(m, size_t(H.id[p]), sp, tester.tol, P), built = true;
              int which;
              ++st.candidate_pairs;
              if (tester.run(p, P, q, Q, which)) ++st.decided[which - 1];
              else ++st.failed, blocker = q;
            }
          }
      }
      if (blocker < 0) {
        int64_t& k = resume[size_t(p)];
        while (k < foff[size_t(p) + 1] && emitted[size_t(fq[size_t(k)])]) ++k;
        if (k < foff[size_t(p) + 1]) blocker = fq[size_t(k)];
      }
      if (blocker < 0) {
        emit(p);
        stack.pop_back();
      } else if (tagged[size_t(blocker)]) {
        // A cycle: render first the one whose front-most Z is farther from the eye.
        ++st.cycles;
        const int32_t first = H.front[size_t(blocker)] < H.front[size_t(p)] ? blocker : p;
        emit(first);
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

}  // namespace cube3::mesh
