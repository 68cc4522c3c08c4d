// Face planes of cells in screen space ("Non-planar Faces" of Stein, Becker and Max):
// Newell's average normal through a face's centre of gravity, oriented outward, with a
// per-face tolerance delta; and, for the adjacency sort, the side of a face's plane the
// eye and a cell's centre are on.
#pragma once

#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/mesh_sort.hpp"

namespace cube3::mesh::detail {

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

// Tolerances of a sort, in screen units.
struct Tol {
  double xy;     // screen-space distance below which extents count as touching
  double z;      // depth comparisons
  double plane;  // floor of the per-face delta (round-off of shared vertices)
};
// The tolerances for a screen of extent `scale` (the largest of the image's and the
// cells' extents in X, Y and Z).
inline Tol tolerances(double scale) { return Tol{1e-9 * scale, 1e-9 * scale, 1e-8 * scale}; }

// The face planes of cell c (out: one per face of its shape) from its screen points sp:
// Newell's average normal through the face's centre of gravity, oriented outward
// (away from the cell's centre), with delta the largest deviation of the face's
// vertices from that plane (at least tol.plane).
void make_faces(const Mesh& m, size_t c, const std::vector<Vec3>& sp, const Tol& tol, Face* out);

// Newell normal (not normalised) and centre of a face with points v[0..k).
void face_frame(const Vec3* v, int k, Vec3& n, Vec3& fc);

// Sign of the eye's side of a face with world points v[0..k) (k = 3 or 4) relative to
// the normal of its vertex order: +1, -1, or 0 when any corner triangle is too close to
// edge-on to tell or the corners disagree (a warped quadrilateral seen edge-on).
int eye_side(const Vec3* v, int k, const Vec3& nrm, const ScreenSpace& ss);

// The side of a face's plane a cell's centre is on: -1 (n points out of the cell), +1,
// or 0 when the centre is (nearly) in the plane (a flat cell).
int centre_side(const Vec3& n, const Vec3& fc, const Vec3& cen);

}  // namespace cube3::mesh::detail
