// Validation and exact evaluation of the plain types in cube3/types.hpp.
#include "cube3/types.hpp"

#include <algorithm>
#include <sstream>
#include <stdexcept>

namespace cube3 {
namespace {

std::string vec_str(const Vec3& v) {
  std::ostringstream s;
  s << "(" << v.x << ", " << v.y << ", " << v.z << ")";
  return s.str();
}

[[noreturn]] void bad(const std::string& what) { throw std::invalid_argument(what); }

template <size_t N>
void check_points(const std::vector<std::array<double, N>>& pts, const char* name) {
  if (pts.empty()) bad(std::string(name) + ": needs at least one point");
  for (size_t i = 0; i < pts.size(); ++i) {
    for (size_t k = 0; k < N; ++k) {
      const double v = pts[i][k];
      if (!std::isfinite(v) || v < 0.0 || v > 1.0) {
        std::ostringstream s;
        s << name << "[" << i << "][" << k << "] = " << v << " is outside [0, 1]";
        bad(s.str());
      }
    }
    if (i > 0 && !(pts[i][0] > pts[i - 1][0])) {
      std::ostringstream s;
      s << name << ": x must increase, but point " << i << " has x = " << pts[i][0] << " after x = " << pts[i - 1][0];
      bad(s.str());
    }
  }
}

// Piecewise-linear interpolation of column k over points sorted by x, clamped.
template <size_t N>
double pwl(const std::vector<std::array<double, N>>& pts, double u, size_t k) {
  if (u <= pts.front()[0]) return pts.front()[k];
  if (u >= pts.back()[0]) return pts.back()[k];
  auto it = std::upper_bound(pts.begin(), pts.end(), u,
                             [](double x, const std::array<double, N>& p) { return x < p[0]; });
  const auto& b = *it;
  const auto& a = *(it - 1);
  const double t = (u - a[0]) / (b[0] - a[0]);
  return a[k] + t * (b[k] - a[k]);
}

}  // namespace

const char* dtype_name(DType t) {
  switch (t) {
    case DType::U8: return "uint8";
    case DType::U16: return "uint16";
    case DType::F32: return "float32";
  }
  return "?";
}

const char* mode_name(Mode m) {
  switch (m) {
    case Mode::Composite: return "composite";
    case Mode::Mip: return "mip";
    case Mode::Minip: return "minip";
    case Mode::Xray: return "xray";
    case Mode::DepthCue: return "depth_cue";
    case Mode::FirstOpaque: return "first_opaque";
  }
  return "?";
}

Mode mode_from_name(const std::string& name) {
  for (int i = 0; i <= int(Mode::FirstOpaque); ++i)
    if (name == mode_name(Mode(i))) return Mode(i);
  bad("mode: unknown mode '" + name + "' (expected composite, mip, minip, xray, depth_cue or first_opaque)");
}

void Camera::validate() const {
  if (!finite(position)) bad("camera.position " + vec_str(position) + " is not finite");
  if (!finite(focal_point)) bad("camera.focal_point " + vec_str(focal_point) + " is not finite");
  if (!finite(view_up)) bad("camera.view_up " + vec_str(view_up) + " is not finite");
  const Vec3 d = focal_point - position;
  if (norm(d) == 0.0) bad("camera.position equals camera.focal_point " + vec_str(position));
  if (norm(view_up) == 0.0) bad("camera.view_up is the zero vector");
  const double s = norm(cross(normalize(d), normalize(view_up)));
  if (s < 1e-6) bad("camera.view_up " + vec_str(view_up) + " is parallel to the view direction");
  if (!std::isfinite(view_angle) || view_angle <= 0.0 || view_angle >= 180.0) {
    std::ostringstream m;
    m << "camera.view_angle = " << view_angle << " must be in (0, 180) degrees";
    bad(m.str());
  }
  if (!std::isfinite(parallel_scale) || parallel_scale <= 0.0) {
    std::ostringstream m;
    m << "camera.parallel_scale = " << parallel_scale << " must be positive";
    bad(m.str());
  }
}

void TransferFunction::validate() const {
  check_points(color, "transfer_function.color");
  check_points(opacity, "transfer_function.opacity");
  if (!std::isfinite(range_lo) || !std::isfinite(range_hi) || !(range_hi > range_lo)) {
    std::ostringstream m;
    m << "transfer_function.range = (" << range_lo << ", " << range_hi << ") must be finite and increasing";
    bad(m.str());
  }
  if (!table2d.empty()) {
    if (table2d_nv < 2 || table2d_ng < 2 || table2d.size() != size_t(table2d_nv) * size_t(table2d_ng) * 4)
      bad("transfer_function.table2d must be (n_gradient >= 2, n_value >= 2, 4)");
    for (float v : table2d)
      if (!std::isfinite(v) || v < 0.f || v > 1.f) bad("transfer_function.table2d values must be in [0, 1]");
    if (!std::isfinite(gradient_max) || gradient_max <= 0.0) bad("transfer_function.gradient_max must be positive");
  }
}

std::array<double, 3> TransferFunction::eval_color(double u) const {
  return {pwl(color, u, 1), pwl(color, u, 2), pwl(color, u, 3)};
}

double TransferFunction::eval_opacity(double u) const { return pwl(opacity, u, 1); }

std::array<double, 4> TransferFunction::eval_table2d(double u, double g) const {
  const double fv = std::clamp(u, 0.0, 1.0) * (table2d_nv - 1);
  const double fg = std::clamp(g, 0.0, 1.0) * (table2d_ng - 1);
  const int v0 = std::min(int(fv), table2d_nv - 2), g0 = std::min(int(fg), table2d_ng - 2);
  const double wv = fv - v0, wg = fg - g0;
  std::array<double, 4> out;
  for (int c = 0; c < 4; ++c) {
    auto at = [&](int gi, int vi) { return double(table2d[(size_t(gi) * table2d_nv + vi) * 4 + c]); };
    const double a0 = at(g0, v0) + wv * (at(g0, v0 + 1) - at(g0, v0));
    const double a1 = at(g0 + 1, v0) + wv * (at(g0 + 1, v0 + 1) - at(g0 + 1, v0));
    out[c] = a0 + wg * (a1 - a0);
  }
  return out;
}

double TransferFunction::normalize(double v) const {
  const double u = (v - range_lo) / (range_hi - range_lo);
  return u < 0.0 ? 0.0 : (u > 1.0 ? 1.0 : u);
}

Mat3 Mat3::inverse() const {
  const double d = det();
  if (!std::isfinite(d) || d == 0.0)
    throw std::invalid_argument("matrix is singular (determinant " + std::to_string(d) + ")");
  const auto& a = m;
  Mat3 r;
  r.m = {(a[4] * a[8] - a[5] * a[7]) / d, (a[2] * a[7] - a[1] * a[8]) / d, (a[1] * a[5] - a[2] * a[4]) / d,
         (a[5] * a[6] - a[3] * a[8]) / d, (a[0] * a[8] - a[2] * a[6]) / d, (a[2] * a[3] - a[0] * a[5]) / d,
         (a[3] * a[7] - a[4] * a[6]) / d, (a[1] * a[6] - a[0] * a[7]) / d, (a[0] * a[4] - a[1] * a[3]) / d};
  return r;
}

void RenderParams::validate() const {
  if (int(mode) > int(Mode::FirstOpaque)) bad("mode: value " + std::to_string(int(mode)) + " out of range");
  if (int(gradient) > int(Gradient::N26)) bad("gradient: value out of range (expected 6, 10 or 26)");
  tf.validate();
  if (!std::isfinite(sample_distance) || sample_distance < 0.0)
    bad("sample_distance = " + std::to_string(sample_distance) + " must be positive (or 0 for automatic)");
  if (!std::isfinite(depth_cue_weight) || depth_cue_weight <= 0.0 || depth_cue_weight > 1.0)
    bad("depth_cue_weight = " + std::to_string(depth_cue_weight) + " must be in (0, 1]");
  if (!std::isfinite(opaque_threshold) || opaque_threshold <= 0.0 || opaque_threshold > 1.0)
    bad("opaque_threshold = " + std::to_string(opaque_threshold) + " must be in (0, 1]");
  const double sh[] = {shading.ambient, shading.diffuse, shading.specular, shading.specular_power};
  for (double v : sh)
    if (!std::isfinite(v) || v < 0.0) bad("shading coefficients must be finite and non-negative");
  if (lattice && (!finite(lattice_lo) || !finite(lattice_hi) || lattice_hi.x < lattice_lo.x ||
                  lattice_hi.y < lattice_lo.y || lattice_hi.z < lattice_lo.z))
    bad("sample_box must be finite with lo <= hi on every axis");
  for (int a = 0; a < 3; ++a)
    if (std::isnan(region_lo[a]) || std::isnan(region_hi[a]) || !(region_lo[a] < region_hi[a]))
      bad("region must have lo < hi on every axis (infinite ends allowed)");
  if (output_extremum && mode != Mode::Mip && mode != Mode::Minip) bad("output 'extremum' needs mode mip or minip");
  for (double v : unshear.m)
    if (!std::isfinite(v)) bad("unshear: every entry must be finite");
  {
    // Invertible and not nearly degenerate: |det| against the product of the row lengths.
    double rows = 1;
    for (int r = 0; r < 3; ++r)
      rows *= std::sqrt(unshear.m[3 * r] * unshear.m[3 * r] + unshear.m[3 * r + 1] * unshear.m[3 * r + 1] +
                        unshear.m[3 * r + 2] * unshear.m[3 * r + 2]);
    if (!(std::abs(unshear.det()) > 1e-6 * rows))
      bad("unshear: the matrix is singular or nearly so (determinant " + std::to_string(unshear.det()) + ")");
  }
  for (size_t i = 0; i < clip_planes.size(); ++i) {
    const auto& p = clip_planes[i];
    if (!finite(p.origin) || !finite(p.normal)) bad("clip_planes[" + std::to_string(i) + "] is not finite");
    if (norm(p.normal) == 0.0) bad("clip_planes[" + std::to_string(i) + "] has a zero normal");
  }
}

}  // namespace cube3
