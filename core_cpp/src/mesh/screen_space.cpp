// The view transform of the sort and the renderer: world points to screen space with
// a perspective-corrected Z (cube3/mesh_sort.hpp, ScreenSpace).
#include <cmath>
#include <limits>

#include "cube3/mesh_sort.hpp"

namespace cube3::mesh {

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

double ScreenSpace::ray_factor(double x, double y) const {
  if (!perspective) return 1.0;
  const double a = (x - 0.5 * width) / focal, b = (y - 0.5 * height) / focal;
  return std::sqrt(1.0 + a * a + b * b);
}

double ScreenSpace::ray_length(double x, double y, double zf, double zb) const {
  if (!perspective) return (zf - zb) / k;
  return (k / zb - k / zf) * ray_factor(x, y);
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

}  // namespace cube3::mesh
