// Pixel rays of a VTK camera; see cube3/camera.hpp for the mapping.
#include "cube3/camera.hpp"

#include <algorithm>
#include <limits>

namespace cube3 {

CameraRays::CameraRays(const Camera& camera, int width, int height) : cam_(camera), w_(width), h_(height) {
  d_ = normalize(cam_.focal_point - cam_.position);
  r_ = normalize(cross(d_, cam_.view_up));
  u_ = cross(r_, d_);
  aspect_ = double(w_) / double(h_);
  tan_half_ = std::tan(cam_.view_angle * M_PI / 360.0);
}

Ray CameraRays::ray(double row, double col) const {
  const double sx = (2.0 * (col + 0.5) / w_ - 1.0) * aspect_;
  const double sy = 1.0 - 2.0 * (row + 0.5) / h_;
  if (cam_.parallel_projection) {
    const double s = cam_.parallel_scale;
    return {cam_.position + s * sx * r_ + s * sy * u_, d_};
  }
  return {cam_.position, normalize(d_ + tan_half_ * sx * r_ + tan_half_ * sy * u_)};
}

double CameraRays::pixel_world_size() const { return cam_.parallel_projection ? 2.0 * cam_.parallel_scale / h_ : 0.0; }

bool intersect_box(const Ray& ray, const Vec3& lo, const Vec3& hi, double& t0, double& t1, const Vec3& tol) {
  t0 = -std::numeric_limits<double>::infinity();
  t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    const double o = ray.origin[a], d = ray.dir[a];
    if (d == 0.0) {
      if (o < lo[a] - tol[a] || o > hi[a] + tol[a]) return false;
      continue;
    }
    double ta = (lo[a] - o) / d, tb = (hi[a] - o) / d;
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  if (t1 >= t0) return true;
  // Grazing a face or edge: accept if the gap is within the tolerance.
  const double gap = t0 - t1;
  double limit = 0;
  for (int a = 0; a < 3; ++a) limit = std::max(limit, tol[a] / std::max(std::abs(ray.dir[a]), 1e-300));
  if (gap <= std::min(limit, 1e-6 * (1.0 + std::abs(t0)))) {
    t1 = t0;
    return true;
  }
  return false;
}

}  // namespace cube3
