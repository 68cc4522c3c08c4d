// Pixel rays of a VTK camera (view unit, host side). The same mapping is used
// by every engine and by the float64 reference (cube3/reference.py):
//   d = normalize(focal - position), right = normalize(d x up), up' = right x d;
//   pixel (row i from the top, column j) has NDC centre
//   sx = (2 (j + 0.5) / W - 1) * aspect,  sy = 1 - 2 (i + 0.5) / H,  aspect = W / H;
//   parallel:    origin = position + s * (sx right + sy up'), direction d;
//   perspective: origin = position, direction normalize(d + t (sx right + sy up')),
//                t = tan(view_angle / 2).
#pragma once

#include "cube3/types.hpp"

namespace cube3 {

struct Ray {
  Vec3 origin, dir;  // dir is unit length
};

class CameraRays {
 public:
  CameraRays(const Camera& camera, int width, int height);
  Ray ray(double row, double col) const;  // row/col of a pixel, centre at +0.5 offsets handled inside
  const Vec3& direction() const { return d_; }
  const Vec3& right() const { return r_; }
  const Vec3& up() const { return u_; }
  double pixel_world_size() const;  // parallel: world size of one pixel (0 for perspective)

 private:
  Camera cam_;
  int w_, h_;
  Vec3 d_, r_, u_;
  double aspect_, tan_half_;
};

// Intersection [t0, t1] of a ray with the closed box [lo, hi]; false if missed. A ray
// parallel to a face counts as inside when within `tol` of it (rounding of pixel centres
// that lie exactly on a face), and a grazing hit within tol gives t1 = t0.
bool intersect_box(const Ray& ray, const Vec3& lo, const Vec3& hi, double& t0, double& t1, const Vec3& tol = {0, 0, 0});

}  // namespace cube3
