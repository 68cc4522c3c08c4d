// The setup of a tetrahedron for the float kernels; see tet_setup.hpp.
#include "mesh/tet_setup.hpp"

namespace cube3::mesh::raster {

void setup_tet(const Vec3 p[4], const double s[4], int width, int height, TetRec& r) {
  r.kind = kSkip, r.cls = 0;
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
  r.kind = kExact;
  if (steep) return;
  for (int pass = 0, q = 0; pass < 2; ++pass)
    for (int k = 0; k < 4; ++k)
      if (front[k] == (pass == 0)) r.c0[q] = float(c0[k]), r.cx[q] = float(cx[k]), r.cy[q] = float(cy[k]), ++q;
  r.nf = uint8_t(nf);
  const Vec3 g = scalar_gradient(basis, s);
  r.s0 = float(s[0] + g.x * (ox - p[0].x) + g.y * (oy - p[0].y) + g.z * (zref - p[0].z));
  r.sx = float(g.x), r.sy = float(g.y), r.sz = float(g.z);
  r.zref = float(zref);
  r.kind = kFloat;
}

Slots plane_slots(const TetRec& r) {
  Slots P;
  const int nf = r.nf;
  for (int q = 0; q < 3; ++q) {
    const int f = q < nf ? q : 0, b = q < 4 - nf ? nf + q : nf;
    P.fc0[q] = r.c0[f], P.fcx[q] = r.cx[f], P.fcy[q] = r.cy[f];
    P.bc0[q] = r.c0[b], P.bcx[q] = r.cx[b], P.bcy[q] = r.cy[b];
  }
  return P;
}

}  // namespace cube3::mesh::raster
