// Face planes in screen space and the sides of faces; see face_planes.hpp.
#include "mesh/face_planes.hpp"

#include <algorithm>
#include <cmath>

namespace cube3::mesh::detail {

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

int centre_side(const Vec3& n, const Vec3& fc, const Vec3& cen) {
  const double nn = norm(n);
  const double s = dot(n, cen - fc);
  if (!(std::abs(s) > 1e-9 * nn * std::sqrt(nn))) return 0;
  return s > 0 ? 1 : -1;
}

}  // namespace cube3::mesh::detail
