// Scan conversion of a tetrahedron in a tile; see tile_raster.hpp.
#include "mesh/tile_raster.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "mesh/tet_setup.hpp"

namespace cube3::mesh::raster {
namespace {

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

// The portable float kernel for a kFloat tetrahedron: per row of its bounding box in
// the tile, the nearest front plane and the farthest back plane of every pixel, each
// plane's row value stepped by its x slope (one multiply-add a pixel; vector lanes),
// then the tables and the compositing of the pixels with a positive length.
template <bool Persp, bool ConstTau>
int64_t draw_rec(const TileCtx& C, const TetRec& r) {
  const int ya = std::max<int>(r.py0, C.y0), yb = std::min<int>(r.py1, C.y1 - 1);
  const int xa = std::max<int>(r.px0, C.x0), xb = std::min<int>(r.px1, C.x1 - 1);
  if (ya > yb || xa > xb) return 0;
  const Slots P = plane_slots(r);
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

}  // namespace

int draw_exact(TileCtx& C, const Vec3 p[4], const double s[4]) {
  if (C.ss.perspective) return C.T.constant_tau ? draw_tet<true, true>(C, p, s) : draw_tet<true, false>(C, p, s);
  return C.T.constant_tau ? draw_tet<false, true>(C, p, s) : draw_tet<false, false>(C, p, s);
}

int64_t draw_float(const TileCtx& C, const TetRec& r) {
  if (C.ss.perspective) return C.T.constant_tau ? draw_rec<true, true>(C, r) : draw_rec<true, false>(C, r);
  return C.T.constant_tau ? draw_rec<false, true>(C, r) : draw_rec<false, false>(C, r);
}

}  // namespace cube3::mesh::raster
