// Projected tetrahedra in software; see cube3/mesh_render.hpp.
#include "cube3/mesh_render.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>
#include <string>

namespace cube3::mesh {
namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

constexpr int kTile = 32;
constexpr int kLut = 4096;     // transfer-function samples over u in [0, 1]
constexpr int kExp = 8192;     // 1D tables over x = tau l in [0, kExpMax]
constexpr double kExpMax = 40.0;
constexpr int kTab2 = 512;     // 2D opacity table side

struct LutEntry {
  float r, g, b, tau;
};

struct Tables {
  std::vector<LutEntry> lut;
  std::vector<float> alpha, beta;  // 1 - e^-x, (1 - e^-x)/x - e^-x
  std::vector<float> tab2;         // 1 - exp(-tau l) over (tau, l)
  double tau_max = 0, l_max = 1;
  float inv_tau_max = 0, inv_l_max = 1;
  bool constant_tau = false;
  float tau0 = 0;

  Tables(const TransferFunction& tf, double l_max_in) {
    lut.resize(kLut + 1);
    for (int i = 0; i <= kLut; ++i) {
      const double u = double(i) / kLut;
      const auto c = tf.eval_color(u);
      const double a = std::min(tf.eval_opacity(u), 1.0 - 1e-6);
      const double tau = -std::log1p(-a);
      lut[i] = {float(c[0]), float(c[1]), float(c[2]), float(tau)};
      tau_max = std::max(tau_max, tau);
    }
    constant_tau = true;
    for (const auto& p : tf.opacity) constant_tau = constant_tau && p[1] == tf.opacity.front()[1];
    tau0 = lut[0].tau;
    alpha.resize(kExp + 2);
    beta.resize(kExp + 2);
    for (int i = 0; i <= kExp + 1; ++i) {
      const double x = kExpMax * double(i) / kExp;
      const double e = std::exp(-x);
      alpha[i] = float(-std::expm1(-x));
      beta[i] = x < 1e-3 ? float(x / 2 - x * x / 3 + x * x * x / 8) : float(-std::expm1(-x) / x - e);
    }
    l_max = std::max(l_max_in, 1e-30);
    inv_l_max = float(1.0 / l_max);
    inv_tau_max = float(1.0 / std::max(tau_max, 1e-30));
    if (!constant_tau) {
      tab2.resize(size_t(kTab2) * kTab2);
      for (int i = 0; i < kTab2; ++i)
        for (int j = 0; j < kTab2; ++j)
          tab2[size_t(i) * kTab2 + j] =
              float(-std::expm1(-(tau_max * i / (kTab2 - 1)) * (l_max * j / (kTab2 - 1))));
    }
  }

  LutEntry at(float u) const {
    u = std::clamp(u, 0.0f, 1.0f) * float(kLut);
    const int i = std::min(int(u), kLut - 1);
    const float f = u - float(i);
    const LutEntry& a = lut[i];
    const LutEntry& b = lut[i + 1];
    return {a.r + f * (b.r - a.r), a.g + f * (b.g - a.g), a.b + f * (b.b - a.b), a.tau + f * (b.tau - a.tau)};
  }
  void exp_tables(float x, float& al, float& be) const {
    if (!(x < float(kExpMax))) {
      al = 1.0f, be = 1.0f / x;
      return;
    }
    const float s = x * float(kExp / kExpMax);
    const int i = int(s);
    const float f = s - float(i);
    al = alpha[i] + f * (alpha[i + 1] - alpha[i]);
    be = beta[i] + f * (beta[i + 1] - beta[i]);
  }
  float opacity2d(float tau, float l) const {
    const float s = std::clamp(tau * inv_tau_max, 0.0f, 1.0f) * float(kTab2 - 1);
    const float t = std::clamp(l * inv_l_max, 0.0f, 1.0f) * float(kTab2 - 1);
    const int i = std::min(int(s), kTab2 - 2), j = std::min(int(t), kTab2 - 2);
    const float fs = s - float(i), ft = t - float(j);
    const float* r0 = &tab2[size_t(i) * kTab2 + j];
    const float* r1 = r0 + kTab2;
    return (1 - fs) * ((1 - ft) * r0[0] + ft * r0[1]) + fs * ((1 - ft) * r1[0] + ft * r1[1]);
  }
};

// A vertex of a Shirley-Tuchman triangle: screen position and front/back screen
// depth and scalar-times-depth (equal at thin vertices).
struct TVert {
  double x, y, zf, zb, sf, sb;
};

struct TileCtx {
  const ScreenSpace& ss;
  const Tables& T;
  int x0, y0, x1, y1;  // tile pixel range [x0, x1) x [y0, y1)
  float* buf;          // kTile * kTile * 4
  const float* ray_k;  // perspective: world length per unit depth of each pixel's ray
  int64_t fragments = 0;
};

// First / last pixel in [lo, hi) whose centre is >= a / <= b (clamped in double first,
// so that far-off vertices near a perspective camera never overflow an int).
inline int pixel_lo(double a, int lo, int hi) {
  return std::max(lo, int(std::ceil(std::clamp(a - 0.5, double(lo) - 1, double(hi) + 1))));
}
inline int pixel_hi(double b, int lo, int hi) {
  return std::min(hi - 1, int(std::floor(std::clamp(b - 0.5, double(lo) - 1, double(hi) + 1))));
}

// An edge function E = A lx + B ly + C in tile-local pixel coordinates, from the
// edge's end points in a canonical order, so that two triangles sharing an edge
// evaluate it bit for bit the same (up to sign) and a pixel centre goes to exactly one
// of them.
struct EdgeFn {
  float A, B, C;
  bool own_zero;  // tie rule: of the two directions of an edge, exactly one owns E == 0
  EdgeFn(const TVert& a, const TVert& b, int x0, int y0) {
    const bool swap = (b.y < a.y) || (b.y == a.y && b.x < a.x);
    const TVert& p = swap ? b : a;
    const TVert& q = swap ? a : b;
    const double px = p.x - x0, py = p.y - y0;
    double A0 = -(q.y - p.y), B0 = q.x - p.x, C0 = -(A0 * px + B0 * py);
    if (swap) A0 = -A0, B0 = -B0, C0 = -C0;
    A = float(A0), B = float(B0), C = float(C0);
    own_zero = (a.y == b.y) ? (b.x < a.x) : (b.y > a.y);
  }
  float at(float lx, float ly) const { return A * lx + B * ly + C; }
};

// Scan conversion of one Shirley-Tuchman triangle. Per pixel the front depth zf, the
// thickness dz = zf - zb (screen units) and the front/back scalar(-times-depth) are
// linear over the triangle, so they are evaluated as planes.
template <bool Persp, bool ConstTau>
void raster_triangle(TileCtx& C, TVert v0, TVert v1, TVert v2) {
  double area = (v1.x - v0.x) * (v2.y - v0.y) - (v1.y - v0.y) * (v2.x - v0.x);
  if (area < 0) std::swap(v1, v2), area = -area;
  if (!(area > 1e-12)) return;
  const int xa = pixel_lo(std::min({v0.x, v1.x, v2.x}), C.x0, C.x1);
  const int xb = pixel_hi(std::max({v0.x, v1.x, v2.x}), C.x0, C.x1);
  const int ya = pixel_lo(std::min({v0.y, v1.y, v2.y}), C.y0, C.y1);
  const int yb = pixel_hi(std::max({v0.y, v1.y, v2.y}), C.y0, C.y1);
  if (xa > xb || ya > yb) return;
  const EdgeFn e0(v1, v2, C.x0, C.y0), e1(v2, v0, C.x0, C.y0), e2(v0, v1, C.x0, C.y0);
  // Attribute planes f = f0 + fx lx + fy ly (tile-local) through the three vertices.
  const double inv = 1.0 / area;
  const double X0 = v0.x - C.x0, Y0 = v0.y - C.y0;
  const double dx1 = v1.x - v0.x, dy1 = v1.y - v0.y, dx2 = v2.x - v0.x, dy2 = v2.y - v0.y;
  auto plane = [&](double a0, double a1, double a2, float& f0, float& fx, float& fy) {
    const double d1 = a1 - a0, d2 = a2 - a0;
    const double gx = (d1 * dy2 - d2 * dy1) * inv, gy = (d2 * dx1 - d1 * dx2) * inv;
    f0 = float(a0 - gx * X0 - gy * Y0), fx = float(gx), fy = float(gy);
  };
  float zf0, zfx, zfy, dz0, dzx, dzy, sf0, sfx, sfy, sb0, sbx, sby;
  plane(v0.zf, v1.zf, v2.zf, zf0, zfx, zfy);
  plane(v0.zf - v0.zb, v1.zf - v1.zb, v2.zf - v2.zb, dz0, dzx, dzy);
  plane(v0.sf, v1.sf, v2.sf, sf0, sfx, sfy);
  plane(v0.sb, v1.sb, v2.sb, sb0, sbx, sby);
  const Tables& T = C.T;
  const float k = float(C.ss.k), inv_k = float(1.0 / C.ss.k);
  for (int y = ya; y <= yb; ++y) {
    const float ly = float(y - C.y0) + 0.5f;
    float* row = C.buf + size_t(y - C.y0) * kTile * 4;
    const float* rk = C.ray_k + size_t(y - C.y0) * kTile;
    for (int x = xa; x <= xb; ++x) {
      const float lx = float(x - C.x0) + 0.5f;
      const float a0 = e0.at(lx, ly), a1 = e1.at(lx, ly), a2 = e2.at(lx, ly);
      if (a0 < 0 || a1 < 0 || a2 < 0) continue;
      if ((a0 == 0 && !e0.own_zero) || (a1 == 0 && !e1.own_zero) || (a2 == 0 && !e2.own_zero)) continue;
      const float dz = dz0 + dzx * lx + dzy * ly;
      if (!(dz > 0)) continue;
      const float zf = zf0 + zfx * lx + zfy * ly;
      const float sf = sf0 + sfx * lx + sfy * ly, sb = sb0 + sbx * lx + sby * ly;
      float len, uf, ub;
      if constexpr (Persp) {
        const float zb = zf - dz;
        const float r = 1.0f / (zf * zb);  // one division for 1/zf, 1/zb and the length
        len = k * dz * r * rk[x - C.x0];
        uf = sf * zb * r, ub = sb * zf * r;
      } else {
        len = dz * inv_k;
        uf = sf, ub = sb;
      }
      const LutEntry F = T.at(uf), Bk = T.at(ub);
      float al, be;
      if constexpr (ConstTau) {
        T.exp_tables(T.tau0 * len, al, be);
      } else {
        const float tau = 0.5f * (F.tau + Bk.tau);
        al = T.opacity2d(tau, len);
        float a_unused;
        T.exp_tables(tau * len, a_unused, be);
      }
      float* o = row + size_t(x - C.x0) * 4;
      const float keep = 1.0f - al;
      o[0] = F.r * al + (Bk.r - F.r) * be + keep * o[0];
      o[1] = F.g * al + (Bk.g - F.g) * be + keep * o[1];
      o[2] = F.b * al + (Bk.b - F.b) * be + keep * o[2];
      o[3] = al + keep * o[3];
      ++C.fragments;
    }
  }
}

// Proper crossing of segments ab and cd in the screen plane: parameters s on ab, t on cd.
inline bool crossing(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d, double& s, double& t) {
  const double ex = b.x - a.x, ey = b.y - a.y, fx = d.x - c.x, fy = d.y - c.y;
  const double den = ex * fy - ey * fx;
  if (std::abs(den) <= 1e-300) return false;
  const double gx = c.x - a.x, gy = c.y - a.y;
  s = (gx * fy - gy * fx) / den;
  t = (gx * ey - gy * ex) / den;
  return s > 0 && s < 1 && t > 0 && t < 1;
}

// Shirley-Tuchman classification and scan conversion of one tetrahedron.
// p: screen points; s: scalar * Z (perspective) or scalar (parallel). Returns the class.
template <bool Persp, bool ConstTau>
int draw_tet(TileCtx& C, const Vec3 p[4], const double s[4]) {
  auto thin = [&](int i) { return TVert{p[i].x, p[i].y, p[i].z, p[i].z, s[i], s[i]}; };
  static constexpr int kPairs[3][4] = {{0, 1, 2, 3}, {0, 2, 1, 3}, {0, 3, 1, 2}};
  for (const auto& q : kPairs) {
    double a, b;
    if (!crossing(p[q[0]], p[q[1]], p[q[2]], p[q[3]], a, b)) continue;
    // Class 2: edges (i, j) and (k, l) cross at the thick vertex X.
    const int i = q[0], j = q[1], k = q[2], l = q[3];
    const double z1 = p[i].z + a * (p[j].z - p[i].z), s1 = s[i] + a * (s[j] - s[i]);
    const double z2 = p[k].z + b * (p[l].z - p[k].z), s2 = s[k] + b * (s[l] - s[k]);
    TVert X{p[i].x + a * (p[j].x - p[i].x), p[i].y + a * (p[j].y - p[i].y), z1, z2, s1, s2};
    if (z2 > z1) X.zf = z2, X.zb = z1, X.sf = s2, X.sb = s1;
    const TVert vi = thin(i), vj = thin(j), vk = thin(k), vl = thin(l);
    raster_triangle<Persp, ConstTau>(C, X, vi, vk);
    raster_triangle<Persp, ConstTau>(C, X, vk, vj);
    raster_triangle<Persp, ConstTau>(C, X, vj, vl);
    raster_triangle<Persp, ConstTau>(C, X, vl, vi);
    return 2;
  }
  // Class 1: the vertex m inside the triangle of the other three is thick.
  int best = -1;
  double best_min = -1e300, bl[3] = {0, 0, 0};
  for (int m = 0; m < 4; ++m) {
    const int o0 = (m + 1) & 3, o1 = (m + 2) & 3, o2 = (m + 3) & 3;
    const double ar = (p[o1].x - p[o0].x) * (p[o2].y - p[o0].y) - (p[o1].y - p[o0].y) * (p[o2].x - p[o0].x);
    if (std::abs(ar) <= 1e-300) continue;
    const double w1 = ((p[m].x - p[o0].x) * (p[o2].y - p[o0].y) - (p[m].y - p[o0].y) * (p[o2].x - p[o0].x)) / ar;
    const double w2 = ((p[o1].x - p[o0].x) * (p[m].y - p[o0].y) - (p[o1].y - p[o0].y) * (p[m].x - p[o0].x)) / ar;
    const double w0 = 1 - w1 - w2;
    const double mn = std::min({w0, w1, w2});
    if (mn > best_min) best_min = mn, best = m, bl[0] = w0, bl[1] = w1, bl[2] = w2;
  }
  if (best < 0) return 0;  // projects to a segment or a point: covers no pixel
  const int m = best, o0 = (m + 1) & 3, o1 = (m + 2) & 3, o2 = (m + 3) & 3;
  const double zo = bl[0] * p[o0].z + bl[1] * p[o1].z + bl[2] * p[o2].z;
  const double so = bl[0] * s[o0] + bl[1] * s[o1] + bl[2] * s[o2];
  TVert X{p[m].x, p[m].y, p[m].z, zo, s[m], so};
  if (zo > p[m].z) X.zf = zo, X.zb = p[m].z, X.sf = so, X.sb = s[m];
  const TVert a = thin(o0), b = thin(o1), c = thin(o2);
  raster_triangle<Persp, ConstTau>(C, X, a, b);
  raster_triangle<Persp, ConstTau>(C, X, b, c);
  raster_triangle<Persp, ConstTau>(C, X, c, a);
  return 1;
}

}  // namespace

void cell_tet_order(const Mesh& m, size_t c, const std::vector<Vec3>& sp, int32_t* out) {
  const int32_t t0 = m.tet_begin(c), nt = m.tet_begin(c + 1) - t0;
  if (nt == 1) {
    out[0] = t0;
    return;
  }
  // Tetrahedra of one convex cell, across their shared faces: A before B when the
  // shared face's normal from A to B points towards the eye (screen Z).
  const auto& T = m.tets();
  int indeg[12] = {0};
  uint16_t succ[12] = {0};
  for (int a = 0; a < nt; ++a)
    for (int b = a + 1; b < nt; ++b) {
      const auto& A = T[size_t(t0 + a)];
      const auto& Bt = T[size_t(t0 + b)];
      int shared[3], ns = 0, lone = -1;
      for (int i = 0; i < 4; ++i) {
        bool in = false;
        for (int k = 0; k < 4; ++k) in = in || A[i] == Bt[k];
        if (in && ns < 3) shared[ns++] = A[i];
        else if (!in) lone = A[i];
      }
      if (ns != 3 || lone < 0) continue;
      const Vec3 &p0 = sp[size_t(shared[0])], &p1 = sp[size_t(shared[1])], &p2 = sp[size_t(shared[2])];
      Vec3 n = cross(p1 - p0, p2 - p0);
      if (dot(n, sp[size_t(lone)] - p0) > 0) n = -1.0 * n;  // from A towards B
      if (n.z > 0) succ[a] |= uint16_t(1u << b), ++indeg[b];
      else if (n.z < 0) succ[b] |= uint16_t(1u << a), ++indeg[a];
    }
  bool done[12] = {false};
  for (int k = 0; k < nt; ++k) {
    int pick = -1;
    for (int a = 0; a < nt && pick < 0; ++a)
      if (!done[a] && indeg[a] == 0) pick = a;
    if (pick < 0)
      for (int a = 0; a < nt && pick < 0; ++a)
        if (!done[a]) pick = a;  // a cycle (not possible for these splits): any order
    done[pick] = true;
    out[k] = t0 + pick;
    for (int b = 0; b < nt; ++b)
      if (succ[pick] & (1u << b)) --indeg[b];
  }
}

void render_mesh(const Mesh& m, const Camera& camera, int width, int height, const TransferFunction& tf,
                 const std::vector<int64_t>& order, ThreadPool& pool, float* rgba, MeshRenderStats& st) {
  const auto t_start = Clock::now();
  st = MeshRenderStats{};
  if (width <= 0 || height <= 0) throw std::invalid_argument("width and height must be positive");
  tf.validate();
  const ScreenSpace ss(camera, width, height);
  auto t = Clock::now();
  std::vector<Vec3> sp;
  std::vector<uint8_t> ok;
  transform_points(m, ss, pool, sp, ok);
  // Normalised scalar u, times Z for perspective-correct interpolation.
  const auto& sc = m.all_scalars();
  std::vector<double> su(sc.size());
  pool.parallel_for(sc.size(), 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i) {
      const double u = std::clamp(tf.normalize(sc[i]), 0.0, 1.0);
      su[i] = ss.perspective ? u * sp[i].z : u;
    }
  });
  st.ms_transform = ms_since(t);

  // Tetrahedra in drawing order, and their tiles.
  t = Clock::now();
  const auto& tets = m.tets();
  st.tets = int64_t(tets.size());
  std::vector<int32_t> seq;
  seq.reserve(tets.size());
  {
    std::vector<uint8_t> seen(m.n_cells(), 0);
    int32_t buf[12];
    for (int64_t c : order) {
      if (c < 0 || size_t(c) >= m.n_cells() || seen[size_t(c)])
        throw std::invalid_argument("order has a bad or repeated cell id " + std::to_string(c));
      seen[size_t(c)] = 1;
      cell_tet_order(m, size_t(c), sp, buf);
      for (int k = 0; k < m.tet_begin(size_t(c) + 1) - m.tet_begin(size_t(c)); ++k) seq.push_back(buf[k]);
    }
  }
  const int ntx = (width + kTile - 1) / kTile, nty = (height + kTile - 1) / kTile;
  const size_t ntiles = size_t(ntx) * nty;
  std::vector<int32_t> tile_of(seq.size() * 2);  // packed tile range: (tx0 | tx1 << 16), (ty0 | ty1 << 16)
  pool.parallel_for(seq.size(), 16384, [&](size_t b, size_t e, int) {
    for (size_t i = b; i < e; ++i) {
      const auto& q = tets[size_t(seq[i])];
      double xa = 1e300, xb = -1e300, ya = 1e300, yb = -1e300;
      bool v = true;
      for (int k = 0; k < 4; ++k) {
        const Vec3& p = sp[size_t(q[k])];
        v = v && ok[size_t(q[k])];
        xa = std::min(xa, p.x), xb = std::max(xb, p.x), ya = std::min(ya, p.y), yb = std::max(yb, p.y);
      }
      const int pxa = pixel_lo(xa, 0, width), pxb = pixel_hi(xb, 0, width);
      const int pya = pixel_lo(ya, 0, height), pyb = pixel_hi(yb, 0, height);
      if (!v || pxa > pxb || pya > pyb) {
        tile_of[2 * i] = -1;
        if (!v) tile_of[2 * i + 1] = -2;
        continue;
      }
      tile_of[2 * i] = (pxa / kTile) | ((pxb / kTile) << 16);
      tile_of[2 * i + 1] = (pya / kTile) | ((pyb / kTile) << 16);
    }
  });
  std::vector<int64_t> tstart(ntiles + 1, 0);
  for (size_t i = 0; i < seq.size(); ++i) {
    if (tile_of[2 * i] < 0) {
      if (tile_of[2 * i + 1] == -2) ++st.tets_behind_camera;
      continue;
    }
    const int xa = tile_of[2 * i] & 0xffff, xb = tile_of[2 * i] >> 16;
    const int ya = tile_of[2 * i + 1] & 0xffff, yb = tile_of[2 * i + 1] >> 16;
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) ++tstart[size_t(y) * ntx + x + 1];
  }
  for (size_t k = 0; k < ntiles; ++k) tstart[k + 1] += tstart[k];
  std::vector<int32_t> tlist(size_t(tstart[ntiles]));
  {
    std::vector<int64_t> fill(tstart.begin(), tstart.end() - 1);
    for (size_t i = 0; i < seq.size(); ++i) {
      if (tile_of[2 * i] < 0) continue;
      const int xa = tile_of[2 * i] & 0xffff, xb = tile_of[2 * i] >> 16;
      const int ya = tile_of[2 * i + 1] & 0xffff, yb = tile_of[2 * i + 1] >> 16;
      for (int y = ya; y <= yb; ++y)
        for (int x = xa; x <= xb; ++x) tlist[size_t(fill[size_t(y) * ntx + x]++)] = seq[i];
    }
  }
  st.ms_bin = ms_since(t);

  // Scan conversion, tile by tile; each tile draws its tetrahedra in global order.
  t = Clock::now();
  const Tables T(tf, m.max_tet_edge());
  st.constant_tau = T.constant_tau;
  std::vector<int64_t> frag(size_t(pool.size()), 0), c1(size_t(pool.size()), 0), c2(size_t(pool.size()), 0);
  pool.parallel_for(ntiles, 1, [&](size_t b, size_t e, int w) {
    std::vector<float> buf(size_t(kTile) * kTile * 4), rk(size_t(kTile) * kTile, 1.0f);
    for (size_t tile = b; tile < e; ++tile) {
      std::fill(buf.begin(), buf.end(), 0.0f);
      const int tx = int(tile % size_t(ntx)), ty = int(tile / size_t(ntx));
      TileCtx C{ss, T, tx * kTile, ty * kTile, std::min(width, (tx + 1) * kTile), std::min(height, (ty + 1) * kTile),
                buf.data(), rk.data()};
      if (ss.perspective)
        for (int y = C.y0; y < C.y1; ++y)
          for (int x = C.x0; x < C.x1; ++x)
            rk[size_t(y - C.y0) * kTile + size_t(x - C.x0)] = float(ss.ray_factor(x + 0.5, y + 0.5));
      for (int64_t k = tstart[tile]; k < tstart[tile + 1]; ++k) {
        const auto& q = tets[size_t(tlist[size_t(k)])];
        const Vec3 p[4] = {sp[size_t(q[0])], sp[size_t(q[1])], sp[size_t(q[2])], sp[size_t(q[3])]};
        const double s[4] = {su[size_t(q[0])], su[size_t(q[1])], su[size_t(q[2])], su[size_t(q[3])]};
        int cls;
        if (ss.perspective) cls = T.constant_tau ? draw_tet<true, true>(C, p, s) : draw_tet<true, false>(C, p, s);
        else cls = T.constant_tau ? draw_tet<false, true>(C, p, s) : draw_tet<false, false>(C, p, s);
        (cls == 1 ? c1 : c2)[size_t(w)] += cls != 0;
      }
      frag[size_t(w)] += C.fragments;
      for (int y = C.y0; y < C.y1; ++y)
        std::copy(buf.begin() + size_t(y - C.y0) * kTile * 4, buf.begin() + (size_t(y - C.y0) * kTile + (C.x1 - C.x0)) * 4,
                  rgba + (size_t(y) * width + C.x0) * 4);
    }
  });
  for (size_t w = 0; w < frag.size(); ++w) st.fragments += frag[w], st.class1 += c1[w], st.class2 += c2[w];
  st.tets_drawn = int64_t(tlist.size());
  st.ms_raster = ms_since(t);
  st.ms_total = ms_since(t_start);
}

}  // namespace cube3::mesh
