// The once-per-frame setup of a tetrahedron for the float kernels (TetRec) and
// the geometry the double path shares with it: pixel ranges, the edge basis and the
// scalar's gradient.
#pragma once

#include <algorithm>
#include <cmath>

#include "cube3/types.hpp"
#include "mesh/raster.hpp"

namespace cube3::mesh::raster {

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

// The once-per-frame setup of a tetrahedron for the float kernels (TetRec), in
// double: the faces' planes and the scalar's affine form around the centre of the
// bounding box's first pixel, then rounded to float. Tetrahedra with a face seen
// (nearly) edge-on are left to the double path (draw_tet): their half-plane rule, and
// steep planes whose float values would lose the thickness.
void setup_tet(const Vec3 p[4], const double s[4], int width, int height, TetRec& r);

}  // namespace cube3::mesh::raster
