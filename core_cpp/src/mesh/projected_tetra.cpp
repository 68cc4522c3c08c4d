// Projected tetrahedra in software; see cube3/mesh_render.hpp.
#include "cube3/mesh_render.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>

#include "mesh/huge_pages.hpp"
#include "mesh/raster.hpp"

namespace cube3::mesh {
namespace {

using raster::kExp;
using raster::kLut;
using raster::kRow;
using raster::kTile;
using raster::TetRec;

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

constexpr double kExpMax = raster::kExpMax;
constexpr int kTab2 = 512;  // 2D opacity table side

struct LutEntry {
  float r, g, b, tau;
};

struct Tables {
  std::vector<LutEntry> lut;
  std::vector<float> ab;    // interleaved: 1 - e^-x, (1 - e^-x)/x - e^-x
  std::vector<float> tab2;  // 1 - exp(-tau l) over (tau, l)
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
    ab.resize(2 * (kExp + 2));
    for (int i = 0; i <= kExp + 1; ++i) {
      const double x = kExpMax * double(i) / kExp;
      const double e = std::exp(-x);
      ab[2 * size_t(i)] = float(-std::expm1(-x));
      ab[2 * size_t(i) + 1] = x < 1e-3 ? float(x / 2 - x * x / 3 + x * x * x / 8) : float(-std::expm1(-x) / x - e);
    }
    l_max = std::max(l_max_in, 1e-30);
    inv_l_max = float(1.0 / l_max);
    inv_tau_max = float(1.0 / std::max(tau_max, 1e-30));
    if (!constant_tau) {
      tab2.resize(size_t(kTab2) * kTab2);
      for (int i = 0; i < kTab2; ++i)
        for (int j = 0; j < kTab2; ++j)
          tab2[size_t(i) * kTab2 + j] = float(-std::expm1(-(tau_max * i / (kTab2 - 1)) * (l_max * j / (kTab2 - 1))));
    }
  }

  raster::Tabs tabs() const { return {&lut[0].r, ab.data(), tau0}; }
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
    const float* t = ab.data() + 2 * size_t(i);
    al = t[0] + f * (t[2] - t[0]);
    be = t[1] + f * (t[3] - t[1]);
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

// One fragment of ray length len > 0 with normalised scalars uf (front) and ub (back),
// composited under what the pixel o (r, g, b, a in the tile buffer) holds.
template <bool ConstTau>
inline void shade(const Tables& T, float* o, float len, float uf, float ub) {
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
  const float keep = 1.0f - al;
  o[0] = F.r * al + (Bk.r - F.r) * be + keep * o[0];
  o[1] = F.g * al + (Bk.g - F.g) * be + keep * o[1];
  o[2] = F.b * al + (Bk.b - F.b) * be + keep * o[2];
  o[3] = al + keep * o[3];
}

struct TileCtx {
  const ScreenSpace& ss;
  const Tables& T;
  int x0, y0, x1, y1;  // tile pixel range [x0, x1) x [y0, y1)
  float* buf;          // rgba per pixel, row stride kRow pixels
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

// A tetrahedron's edges from vertex 0, their cross products and determinant (6 x its
// signed volume); flat where the determinant is negligible against the edges' lengths.
struct TetBasis {
  Vec3 c23, c31, c12;
  double det;
  bool flat;
};
inline TetBasis tet_basis(const Vec3 p[4]) {
  const Vec3 e1 = p[1] - p[0], e2 = p[2] - p[0], e3 = p[3] - p[0];
  TetBasis b{cross(e2, e3), cross(e3, e1), cross(e1, e2), 0.0, false};
  b.det = dot(e1, b.c23);
  b.flat = !(b.det * b.det > 1e-18 * dot(e1, e1) * dot(e2, e2) * dot(e3, e3));
  return b;
}
// The gradient of the linear scalar with values s at the vertices.
inline Vec3 scalar_gradient(const TetBasis& b, const double s[4]) {
  const double d1 = s[1] - s[0], d2 = s[2] - s[0], d3 = s[3] - s[0];
  return (1.0 / b.det) * (d1 * b.c23 + d2 * b.c31 + d3 * b.c12);
}

// Scan conversion of one tetrahedron in a tile. Its Shirley-Tuchman class comes from
// the facing of its faces: one face against three (class 1: the vertex opposite the
// lone face projects inside it, 3 triangles around that thick vertex) or two against
// two (class 2: the edge of the two front faces crosses the edge of the two back
// faces at the thick point, 4 triangles). Over each of those triangles the front depth
// is the plane of one front face and the back depth that of one back face, so the
// linear interpolation from the thick vertex to the thin ones is, per pixel, the
// nearest front plane and the farthest back plane; they are evaluated directly, in
// double (the triangles' planes without their setup, and without tie rules on shared
// edges: the thickness is zero on the outline, so a pixel on it adds nothing). The
// pixels of a row are those of the projected outline's span (the hull edges are among
// the six projected edges). Per pixel: ray length l from the two depths (perspective:
// Z = k / depth), scalars at both ends from the scalar's affine form in (X, Y, Z)
// (scalar * Z for perspective), opacity and Williams-Max colour from the tables.
// p: screen points; s: scalar * Z (perspective) or scalar (parallel). Returns the class
// (0: flat, covers nothing).
template <bool Persp, bool ConstTau>
int draw_tet(TileCtx& C, const Vec3 p[4], const double s[4]) {
  static constexpr int kFace[4][3] = {{1, 2, 3}, {0, 3, 2}, {0, 1, 3}, {0, 2, 1}};  // opposite vertex k
  static constexpr int kEdge[6][2] = {{0, 1}, {0, 2}, {0, 3}, {1, 2}, {1, 3}, {2, 3}};
  const TetBasis basis = tet_basis(p);
  if (basis.flat) return 0;
  const double ox = C.x0, oy = C.y0;
  // Face planes z = c0 + cx lx + cy ly in tile-local pixel coordinates; unused slots
  // are planes at +inf (front) / -inf (back), so that every pixel takes 3 and 3.
  constexpr double kInf = std::numeric_limits<double>::infinity();
  double fc0[4] = {kInf, kInf, kInf, kInf}, fcx[4] = {0, 0, 0, 0}, fcy[4] = {0, 0, 0, 0};
  double bc0[4] = {-kInf, -kInf, -kInf, -kInf}, bcx[4] = {0, 0, 0, 0}, bcy[4] = {0, 0, 0, 0};
  int nf = 0, nb = 0, nh = 0;
  double hA[4], hB[4], hC[4], hs[4];  // edge-on faces: inside where hs (A X + B Y + C) < 0
  for (int k = 0; k < 4; ++k) {
    const Vec3& a = p[kFace[k][0]];
    Vec3 n = cross(p[kFace[k][1]] - a, p[kFace[k][2]] - a);
    if (dot(n, p[k] - a) > 0) n = -1.0 * n;  // outward
    if (!(n.z * n.z > 1e-18 * dot(n, n))) {
      // Edge-on: a ray in its plane runs inside the face, which both its cells would
      // count; a half-plane through its projected segment instead, from the
      // segment's ends in a canonical order (both cells compute the same line), and
      // a tie rule: of the two cells, the one on its negative side owns E == 0.
      const Vec3* q[3] = {&a, &p[kFace[k][1]], &p[kFace[k][2]]};
      auto lex = [](const Vec3* u, const Vec3* v) { return u->x != v->x ? u->x < v->x : u->y < v->y; };
      const Vec3* lo = q[0];
      const Vec3* hi = q[0];
      for (const Vec3* v : q) lo = lex(v, lo) ? v : lo, hi = lex(hi, v) ? v : hi;
      const double A = -(hi->y - lo->y), B = hi->x - lo->x, Cc = -(A * lo->x + B * lo->y);
      const double side = A * p[k].x + B * p[k].y + Cc;  // the cell's own vertex: inside
      if (side == 0) return 0;
      hA[nh] = A, hB[nh] = B, hC[nh] = Cc, hs[nh] = side < 0 ? 1.0 : -1.0;
      ++nh;
      continue;
    }
    const double gx = -n.x / n.z, gy = -n.y / n.z;
    const double c0 = a.z + gx * (ox - a.x) + gy * (oy - a.y);
    if (n.z > 0) fc0[nf] = c0, fcx[nf] = gx, fcy[nf] = gy, ++nf;
    else bc0[nb] = c0, bcx[nb] = gx, bcy[nb] = gy, ++nb;
  }
  if (nf == 0 || nb == 0) return 0;
  const int cls = (nf == 2 && nb == 2) ? 2 : 1;
  // The scalar's affine form S = S0 + gx lx + gy ly + gz Z.
  const Vec3 g = scalar_gradient(basis, s);
  const double S0 = s[0] + g.x * (ox - p[0].x) + g.y * (oy - p[0].y) - g.z * p[0].z;
  // With an edge-on face the half-plane decides the pixels on its line, so the rows
  // and spans (interpolated, rounded otherwise) are one pixel wider.
  const double wide = nh ? 1.0 : 0.0;
  const int ya = pixel_lo(std::min({p[0].y, p[1].y, p[2].y, p[3].y}) - wide, C.y0, C.y1);
  const int yb = pixel_hi(std::max({p[0].y, p[1].y, p[2].y, p[3].y}) + wide, C.y0, C.y1);
  if (ya > yb) return cls;
  // Projected edges as x = ex0 + Y * slope over [ey0, ey1] (horizontal ones are left
  // out: their ends are on the other edges through them).
  double slope[6], ex0[6], ey0[6], ey1[6];
  for (int i = 0; i < 6; ++i) {
    const Vec3& a = p[kEdge[i][0]];
    const Vec3& b = p[kEdge[i][1]];
    if (a.y != b.y) {
      slope[i] = (b.x - a.x) / (b.y - a.y);
      ex0[i] = a.x - a.y * slope[i];
      ey0[i] = std::min(a.y, b.y), ey1[i] = std::max(a.y, b.y);
    } else {
      slope[i] = ex0[i] = 0, ey0[i] = kInf, ey1[i] = -kInf;
    }
  }
  const Tables& T = C.T;
  const double k = C.ss.k, inv_k = 1.0 / C.ss.k;
  for (int y = ya; y <= yb; ++y) {
    const double Y = y + 0.5;
    double xl = kInf, xr = -kInf;
    for (int i = 0; i < 6; ++i) {  // branch-free: the edges met are a toss-up
      const double x = ex0[i] + Y * slope[i];
      const bool in = ey0[i] <= Y && Y <= ey1[i];
      xl = std::min(xl, in ? x : kInf), xr = std::max(xr, in ? x : -kInf);
    }
    if (!(xl <= xr)) {
      if (!nh) continue;
      xl = std::min({p[0].x, p[1].x, p[2].x, p[3].x}), xr = std::max({p[0].x, p[1].x, p[2].x, p[3].x});
    }
    const int xa = pixel_lo(xl - wide, C.x0, C.x1), xb = pixel_hi(xr + wide, C.x0, C.x1);
    if (xa > xb) continue;
    const double ly = Y - oy;
    double fr[3], br[3];
    for (int i = 0; i < 3; ++i) fr[i] = fc0[i] + fcy[i] * ly, br[i] = bc0[i] + bcy[i] * ly;
    const double srow = S0 + g.y * ly;
    float* row = C.buf + size_t(y - C.y0) * kRow * 4;
    const float* rk = C.ray_k + size_t(y - C.y0) * kTile;
    // Two passes over the span: the depths, length and end scalars of every pixel
    // (no branches: the compiler may use vector lanes), then the tables and the
    // compositing of those with a positive length.
    const int nx = xb - xa + 1;
    float Lq[kTile], Uf[kTile], Ub[kTile];
    for (int t = 0; t < nx; ++t) {
      const double lx = xa + t - C.x0 + 0.5;
      const double zf = std::min({fr[0] + fcx[0] * lx, fr[1] + fcx[1] * lx, fr[2] + fcx[2] * lx});
      const double zb = std::max({br[0] + bcx[0] * lx, br[1] + bcx[1] * lx, br[2] + bcx[2] * lx});
      const double dz = zf - zb;
      const double sxy = srow + g.x * lx;
      const double sf = sxy + g.z * zf, sb = sxy + g.z * zb;
      if constexpr (Persp) {
        const double r = 1.0 / (zf * zb);  // one division for 1/zf, 1/zb and the length
        Lq[t] = dz > 0 ? float(k * dz * r) * rk[xa + t - C.x0] : 0.0f;
        Uf[t] = float(sf * zb * r), Ub[t] = float(sb * zf * r);
      } else {
        Lq[t] = dz > 0 ? float(dz * inv_k) : 0.0f;
        Uf[t] = float(sf), Ub[t] = float(sb);
      }
    }
    if (nh)
      for (int t = 0; t < nx; ++t) {
        bool out = false;
        for (int i = 0; i < nh; ++i) {
          const double e = hs[i] * (hA[i] * (xa + t + 0.5) + hB[i] * Y + hC[i]);
          out = out || e > 0 || (e == 0 && hs[i] < 0);
        }
        if (out) Lq[t] = 0;
      }
    for (int t = 0; t < nx; ++t) {
      if (!(Lq[t] > 0)) continue;
      shade<ConstTau>(T, row + (xa + t - C.x0) * 4, Lq[t], Uf[t], Ub[t]);
      ++C.fragments;
    }
  }
  return cls;
}

// The once-per-frame setup of a tetrahedron for the float kernels (raster::TetRec), in
// double: the faces' planes and the scalar's affine form around the centre of the
// bounding box's first pixel, then rounded to float. Tetrahedra with a face seen
// (nearly) edge-on are left to the double path (draw_tet): their half-plane rule, and
// steep planes whose float values would lose the thickness.
void setup_tet(const Vec3 p[4], const double s[4], int width, int height, TetRec& r) {
  r.kind = raster::kSkip, r.cls = 0;
  double xa = p[0].x, xb = xa, ya = p[0].y, yb = ya, za = p[0].z, zb = za;
  for (int k = 1; k < 4; ++k) {
    xa = std::min(xa, p[k].x), xb = std::max(xb, p[k].x), ya = std::min(ya, p[k].y), yb = std::max(yb, p[k].y);
    za = std::min(za, p[k].z), zb = std::max(zb, p[k].z);
  }
  const int px0 = pixel_lo(xa, 0, width), px1 = pixel_hi(xb, 0, width);
  const int py0 = pixel_lo(ya, 0, height), py1 = pixel_hi(yb, 0, height);
  r.px0 = int16_t(px0), r.px1 = int16_t(px1), r.py0 = int16_t(py0), r.py1 = int16_t(py1);
  if (px0 > px1 || py0 > py1) return;
  const TetBasis basis = tet_basis(p);
  if (basis.flat) return;
  const Vec3 &c23 = basis.c23, &c31 = basis.c31, &c12 = basis.c12;
  const double det = basis.det;
  const double ox = px0 + 0.5, oy = py0 + 0.5, zref = 0.5 * (za + zb);
  double c0[4] = {}, cx[4] = {}, cy[4] = {};  // set where not steep; read only then
  bool front[4] = {};
  int nf = 0, nb = 0;  // front / back faces, not edge-on (as draw_tet counts them)
  bool steep = false;
  // Outward face normals from the edge cross products: the face opposite vertex k
  // (k = 1, 2, 3) is normal to c23, c31, c12 (pointing to vertex k when det > 0), the
  // one opposite vertex 0 to their sum.
  const double sg = det > 0 ? -1.0 : 1.0;
  const Vec3 nrm[4] = {-sg * (c23 + c31 + c12), sg * c23, sg * c31, sg * c12};
  for (int k = 0; k < 4; ++k) {
    const Vec3& n = nrm[k];
    const double nn = dot(n, n);
    steep = steep || !(n.z * n.z > 1e-8 * nn);
    const bool on = n.z * n.z > 1e-18 * nn;
    nf += on && n.z > 0, nb += on && n.z < 0;
    if (steep) continue;
    const Vec3& a = p[k == 0 ? 1 : 0];  // a vertex of the face
    const double inv = -1.0 / n.z;
    cx[k] = n.x * inv, cy[k] = n.y * inv;
    c0[k] = a.z - zref + cx[k] * (ox - a.x) + cy[k] * (oy - a.y);
    front[k] = n.z > 0;
  }
  if (nf == 0 || nb == 0) return;
  r.cls = nf == 2 && nb == 2 ? 2 : 1;
  r.kind = raster::kExact;
  if (steep) return;
  for (int pass = 0, q = 0; pass < 2; ++pass)
    for (int k = 0; k < 4; ++k)
      if (front[k] == (pass == 0)) r.c0[q] = float(c0[k]), r.cx[q] = float(cx[k]), r.cy[q] = float(cy[k]), ++q;
  r.nf = uint8_t(nf);
  const Vec3 g = scalar_gradient(basis, s);
  r.s0 = float(s[0] + g.x * (ox - p[0].x) + g.y * (oy - p[0].y) + g.z * (zref - p[0].z));
  r.sx = float(g.x), r.sy = float(g.y), r.sz = float(g.z);
  r.zref = float(zref);
  r.kind = raster::kFloat;
}

}  // namespace

raster::Slots raster::plane_slots(const TetRec& r) {
  Slots P;
  const int nf = r.nf;
  for (int q = 0; q < 3; ++q) {
    const int f = q < nf ? q : 0, b = q < 4 - nf ? nf + q : nf;
    P.fc0[q] = r.c0[f], P.fcx[q] = r.cx[f], P.fcy[q] = r.cy[f];
    P.bc0[q] = r.c0[b], P.bcx[q] = r.cx[b], P.bcy[q] = r.cy[b];
  }
  return P;
}

namespace {

// The portable float kernel for a kFloat tetrahedron: per row of its bounding box in
// the tile, the nearest front plane and the farthest back plane of every pixel, each
// plane's row value stepped by its x slope (one multiply-add a pixel; vector lanes),
// then the tables and the compositing of the pixels with a positive length.
template <bool Persp, bool ConstTau>
int64_t draw_rec(const TileCtx& C, const TetRec& r) {
  const int ya = std::max<int>(r.py0, C.y0), yb = std::min<int>(r.py1, C.y1 - 1);
  const int xa = std::max<int>(r.px0, C.x0), xb = std::min<int>(r.px1, C.x1 - 1);
  if (ya > yb || xa > xb) return 0;
  const raster::Slots P = raster::plane_slots(r);
  const float *fc0 = P.fc0, *fcx = P.fcx, *fcy = P.fcy, *bc0 = P.bc0, *bcx = P.bcx, *bcy = P.bcy;
  const float k = float(C.ss.k), inv_k = float(1.0 / C.ss.k), zref = r.zref;
  const int nx = xb - xa + 1, i0 = xa - r.px0;
  int64_t frags = 0;
  for (int y = ya; y <= yb; ++y) {
    const float j = float(y - r.py0);
    float fr[3], br[3];
    for (int q = 0; q < 3; ++q) fr[q] = fc0[q] + fcy[q] * j, br[q] = bc0[q] + bcy[q] * j;
    const float srow = r.s0 + r.sy * j;
    const float* rk = C.ray_k + size_t(y - C.y0) * kTile + (xa - C.x0);
    float Lq[kTile], Uf[kTile], Ub[kTile];
    for (int t = 0; t < nx; ++t) {
      const float i = float(i0 + t);
      const float zf = std::min(std::min(fr[0] + fcx[0] * i, fr[1] + fcx[1] * i), fr[2] + fcx[2] * i);
      const float zb = std::max(std::max(br[0] + bcx[0] * i, br[1] + bcx[1] * i), br[2] + bcx[2] * i);
      const float dz = zf - zb;
      const float sxy = srow + r.sx * i;
      const float sf = sxy + r.sz * zf, sb = sxy + r.sz * zb;
      if constexpr (Persp) {
        const float Zf = zref + zf, Zb = zref + zb;
        const float q = 1.0f / (Zf * Zb);
        Lq[t] = dz > 0 ? k * dz * q * rk[t] : 0.0f;
        Uf[t] = sf * Zb * q, Ub[t] = sb * Zf * q;
      } else {
        Lq[t] = dz > 0 ? dz * inv_k : 0.0f;
        Uf[t] = sf, Ub[t] = sb;
      }
    }
    float* row = C.buf + (size_t(y - C.y0) * kRow + (xa - C.x0)) * 4;
    for (int t = 0; t < nx; ++t) {
      if (!(Lq[t] > 0)) continue;
      shade<ConstTau>(C.T, row + 4 * t, Lq[t], Uf[t], Ub[t]);
      ++frags;
    }
  }
  return frags;
}

// Which kernel draws kFloat tetrahedra: CUBE3_MESH_KERNEL = auto (AVX2 when the CPU
// has it), avx2, scalar (the portable float kernel) or exact (every tetrahedron by the
// double path, as before the float kernels; the tests compare them).
enum class MeshKernel { Exact, Scalar, Avx2 };
MeshKernel mesh_kernel() {
  const char* e = std::getenv("CUBE3_MESH_KERNEL");
  static const bool avx2 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  if (!e || !*e || !std::strcmp(e, "auto")) return avx2 ? MeshKernel::Avx2 : MeshKernel::Scalar;
  if (!std::strcmp(e, "exact")) return MeshKernel::Exact;
  if (!std::strcmp(e, "scalar")) return MeshKernel::Scalar;
  if (!std::strcmp(e, "avx2")) return avx2 ? MeshKernel::Avx2 : MeshKernel::Scalar;
  throw std::invalid_argument(std::string("CUBE3_MESH_KERNEL = '") + e + "' (expected auto, avx2, scalar or exact)");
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
  if (width > 32767 || height > 32767)  // TetRec keeps pixel bounds in int16
    throw std::invalid_argument("width and height must be at most 32767");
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
  {
    std::vector<uint8_t> seen(m.n_cells(), 0);
    std::vector<int64_t> at(order.size() + 1, 0);  // first position of each cell's tetrahedra
    for (size_t i = 0; i < order.size(); ++i) {
      const int64_t c = order[i];
      if (c < 0 || size_t(c) >= m.n_cells() || seen[size_t(c)])
        throw std::invalid_argument("order has a bad or repeated cell id " + std::to_string(c));
      seen[size_t(c)] = 1;
      at[i + 1] = at[i] + (m.tet_begin(size_t(c) + 1) - m.tet_begin(size_t(c)));
    }
    seq.resize(size_t(at.back()));
    pool.parallel_for(order.size(), 16384, [&](size_t b, size_t e, int) {
      for (size_t i = b; i < e; ++i) {
        const size_t c = size_t(order[i]);
        if (at[i + 1] - at[i] == 1) seq[size_t(at[i])] = m.tet_begin(c);
        else cell_tet_order(m, c, sp, seq.data() + at[i]);
      }
    });
  }
  const int ntx = (width + kTile - 1) / kTile, nty = (height + kTile - 1) / kTile;
  const size_t ntiles = size_t(ntx) * nty;
  // Every tetrahedron set up once (raster::TetRec, in drawing order), with its tiles.
  const MeshKernel kernel = mesh_kernel();
  HugeArray<TetRec> rec(seq.size());             // not zeroed: every one is set up
  std::vector<int32_t> tile_of(seq.size() * 2);  // packed tile range: (tx0 | tx1 << 16), (ty0 | ty1 << 16)
  std::vector<int64_t> cls_count(2 * size_t(pool.size()), 0);
  pool.parallel_for(seq.size(), 16384, [&](size_t b, size_t e, int w) {
    for (size_t i = b; i < e; ++i) {
      const auto& q = tets[size_t(seq[i])];
      const bool v = ok[size_t(q[0])] && ok[size_t(q[1])] && ok[size_t(q[2])] && ok[size_t(q[3])];
      TetRec& r = rec[i];
      if (v) {
        const Vec3 p[4] = {sp[size_t(q[0])], sp[size_t(q[1])], sp[size_t(q[2])], sp[size_t(q[3])]};
        const double s[4] = {su[size_t(q[0])], su[size_t(q[1])], su[size_t(q[2])], su[size_t(q[3])]};
        setup_tet(p, s, width, height, r);
        if (r.cls) ++cls_count[2 * size_t(w) + r.cls - 1];
        if (r.kind == raster::kFloat && kernel == MeshKernel::Exact) r.kind = raster::kExact;
      }
      if (!v || r.px0 > r.px1 || r.py0 > r.py1 || r.kind == raster::kSkip) {
        tile_of[2 * i] = -1;
        if (!v) tile_of[2 * i + 1] = -2;
        continue;
      }
      tile_of[2 * i] = (r.px0 / kTile) | ((r.px1 / kTile) << 16);
      tile_of[2 * i + 1] = (r.py0 / kTile) | ((r.py1 / kTile) << 16);
    }
  });
  // Tile lists in drawing order: the sequence is cut in one chunk per thread; each
  // counts its tiles, and fills its part of every tile's list after the chunks before.
  const size_t nchunk = size_t(pool.size());
  const size_t clen = (seq.size() + nchunk - 1) / nchunk;
  std::vector<std::vector<int64_t>> ccount(nchunk, std::vector<int64_t>(ntiles, 0));
  std::vector<int64_t> cbehind(nchunk, 0);
  pool.parallel_for(nchunk, 1, [&](size_t b, size_t e, int) {
    for (size_t ch = b; ch < e; ++ch) {
      auto& cnt = ccount[ch];
      for (size_t i = ch * clen; i < std::min(seq.size(), (ch + 1) * clen); ++i) {
        if (tile_of[2 * i] < 0) {
          if (tile_of[2 * i + 1] == -2) ++cbehind[ch];
          continue;
        }
        const int xa = tile_of[2 * i] & 0xffff, xb = tile_of[2 * i] >> 16;
        const int ya = tile_of[2 * i + 1] & 0xffff, yb = tile_of[2 * i + 1] >> 16;
        for (int y = ya; y <= yb; ++y)
          for (int x = xa; x <= xb; ++x) ++cnt[size_t(y) * ntx + x];
      }
    }
  });
  std::vector<int64_t> tstart(ntiles + 1, 0);
  for (size_t k = 0; k < ntiles; ++k) {
    int64_t sum = 0;
    for (size_t ch = 0; ch < nchunk; ++ch) sum += ccount[ch][k];
    tstart[k + 1] = tstart[k] + sum;
  }
  for (size_t ch = 0; ch < nchunk; ++ch) st.tets_behind_camera += cbehind[ch];
  std::vector<int32_t> tlist(size_t(tstart[ntiles]));
  for (size_t k = 0; k < ntiles; ++k) {  // ccount becomes each chunk's fill position
    int64_t pos = tstart[k];
    for (size_t ch = 0; ch < nchunk; ++ch) {
      const int64_t c = ccount[ch][k];
      ccount[ch][k] = pos;
      pos += c;
    }
  }
  pool.parallel_for(nchunk, 1, [&](size_t b, size_t e, int) {
    for (size_t ch = b; ch < e; ++ch) {
      auto& fill = ccount[ch];
      for (size_t i = ch * clen; i < std::min(seq.size(), (ch + 1) * clen); ++i) {
        if (tile_of[2 * i] < 0) continue;
        const int xa = tile_of[2 * i] & 0xffff, xb = tile_of[2 * i] >> 16;
        const int ya = tile_of[2 * i + 1] & 0xffff, yb = tile_of[2 * i + 1] >> 16;
        for (int y = ya; y <= yb; ++y)
          for (int x = xa; x <= xb; ++x) tlist[size_t(fill[size_t(y) * ntx + x]++)] = int32_t(i);
      }
    }
  });
  st.ms_bin = ms_since(t);

  // Scan conversion, tile by tile; each tile draws its tetrahedra in global order.
  t = Clock::now();
  const Tables T(tf, m.max_tet_edge());
  st.constant_tau = T.constant_tau;
  const raster::Tabs tabs = T.tabs();
  std::vector<int64_t> frag(size_t(pool.size()), 0);
  pool.parallel_for(ntiles, 1, [&](size_t b, size_t e, int w) {
    std::vector<float> buf(size_t(kTile) * kRow * 4),
        rk(size_t(kTile) * kTile + 8, 1.0f);  // + 8: an 8-pixel run from any column
    for (size_t tile = b; tile < e; ++tile) {
      std::fill(buf.begin(), buf.end(), 0.0f);
      const int tx = int(tile % size_t(ntx)), ty = int(tile / size_t(ntx));
      TileCtx C{ss,
                T,
                tx * kTile,
                ty * kTile,
                std::min(width, (tx + 1) * kTile),
                std::min(height, (ty + 1) * kTile),
                buf.data(),
                rk.data()};
      if (ss.perspective)
        for (int y = C.y0; y < C.y1; ++y)
          for (int x = C.x0; x < C.x1; ++x)
            rk[size_t(y - C.y0) * kTile + size_t(x - C.x0)] = float(ss.ray_factor(x + 0.5, y + 0.5));
      const raster::Tile RT{C.x0, C.y0, C.x1, C.y1, C.buf, C.ray_k, float(ss.k)};
      const bool simd = kernel == MeshKernel::Avx2 && T.constant_tau;
      for (int64_t k = tstart[tile]; k < tstart[tile + 1]; ++k) {
        const size_t i = size_t(tlist[size_t(k)]);
        const TetRec& r = rec[i];
        if (r.kind == raster::kFloat) {
          if (simd) C.fragments += raster::draw_avx2(RT, tabs, r, ss.perspective);
          else if (ss.perspective)
            C.fragments += T.constant_tau ? draw_rec<true, true>(C, r) : draw_rec<true, false>(C, r);
          else C.fragments += T.constant_tau ? draw_rec<false, true>(C, r) : draw_rec<false, false>(C, r);
          continue;
        }
        const auto& q = tets[size_t(seq[i])];
        const Vec3 p[4] = {sp[size_t(q[0])], sp[size_t(q[1])], sp[size_t(q[2])], sp[size_t(q[3])]};
        const double s[4] = {su[size_t(q[0])], su[size_t(q[1])], su[size_t(q[2])], su[size_t(q[3])]};
        if (ss.perspective) T.constant_tau ? draw_tet<true, true>(C, p, s) : draw_tet<true, false>(C, p, s);
        else T.constant_tau ? draw_tet<false, true>(C, p, s) : draw_tet<false, false>(C, p, s);
      }
      frag[size_t(w)] += C.fragments;
      for (int y = C.y0; y < C.y1; ++y)
        std::copy(buf.begin() + size_t(y - C.y0) * kRow * 4,
                  buf.begin() + (size_t(y - C.y0) * kRow + (C.x1 - C.x0)) * 4, rgba + (size_t(y) * width + C.x0) * 4);
    }
  });
  for (size_t w = 0; w < frag.size(); ++w) st.fragments += frag[w];
  for (size_t w = 0; w < size_t(pool.size()); ++w) st.class1 += cls_count[2 * w], st.class2 += cls_count[2 * w + 1];
  st.tets_drawn = int64_t(tlist.size());
  st.ms_raster = ms_since(t);
  st.ms_total = ms_since(t_start);
}

}  // namespace cube3::mesh
