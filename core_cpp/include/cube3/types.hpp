// Plain types shared by the host (Python) and every device unit: vectors,
// the VTK camera model, transfer functions, render parameters and counters.
// Conventions are those of ../shared/DESIGN.md §4 and docs/conventions.md.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace cube3 {

struct Vec3 {
  double x = 0, y = 0, z = 0;
  constexpr double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  double& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline Vec3 operator*(Vec3 a, double s) { return s * a; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) { return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x}; }
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalize(Vec3 a) { return (1.0 / norm(a)) * a; }
inline bool finite(Vec3 a) { return std::isfinite(a.x) && std::isfinite(a.y) && std::isfinite(a.z); }

// A 3x3 matrix, row-major: m[3 * row + col]. Identity by default.
struct Mat3 {
  std::array<double, 9> m{1, 0, 0, 0, 1, 0, 0, 0, 1};
  Vec3 operator*(Vec3 v) const {  // M v
    return {m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z,
            m[6] * v.x + m[7] * v.y + m[8] * v.z};
  }
  Vec3 transposed_times(Vec3 v) const {  // M^T v
    return {m[0] * v.x + m[3] * v.y + m[6] * v.z, m[1] * v.x + m[4] * v.y + m[7] * v.z,
            m[2] * v.x + m[5] * v.y + m[8] * v.z};
  }
  double det() const {
    return m[0] * (m[4] * m[8] - m[5] * m[7]) - m[1] * (m[3] * m[8] - m[5] * m[6]) + m[2] * (m[3] * m[7] - m[4] * m[6]);
  }
  Mat3 inverse() const;  // throws std::invalid_argument if singular
  bool is_identity() const { return m == Mat3{}.m; }
};

enum class DType : uint8_t { U8 = 0, U16 = 1, F32 = 2 };
inline size_t dtype_size(DType t) { return t == DType::U8 ? 1 : (t == DType::U16 ? 2 : 4); }
const char* dtype_name(DType t);

// VTK's camera (vtkCamera): the same values frame the same picture in pyvista.
struct Camera {
  Vec3 position{0, 0, 1};
  Vec3 focal_point{0, 0, 0};
  Vec3 view_up{0, 1, 0};
  double view_angle = 30.0;  // degrees, vertical, perspective only
  bool parallel_projection = false;
  double parallel_scale = 1.0;  // half the viewport height in world units
  // Throws std::invalid_argument naming the bad field.
  void validate() const;
};

// The VCU operations of the Ray Projection Cone [Cube-3 §3.6].
enum class Mode : uint8_t { Composite = 0, Mip = 1, Minip = 2, Xray = 3, DepthCue = 4, FirstOpaque = 5 };
const char* mode_name(Mode m);
Mode mode_from_name(const std::string& name);  // throws std::invalid_argument

// ABC-shader gradient estimators [Cube-3 §3.5].
enum class Gradient : uint8_t { N6 = 0, N10 = 1, N26 = 2 };

struct Shading {
  bool enabled = false;
  double ambient = 0.1, diffuse = 0.7, specular = 0.2, specular_power = 10.0;
};

// Keeps the half space n . (p - origin) >= 0 (the side the normal points to).
struct ClipPlane {
  Vec3 origin;
  Vec3 normal{0, 0, 1};
};

// vtkColorTransferFunction + vtkPiecewiseFunction over the normalised scalar
// u = (v - range_lo) / (range_hi - range_lo), clamped to [0, 1]. Opacity is per
// unit world distance; samples correct it for their step length dt as
// alpha = 1 - (1 - a)^dt.  An optional 2D table over (u, |grad u|) replaces the
// 1D functions when table2d is non-empty (nv * ng RGBA, u fastest).
struct TransferFunction {
  std::vector<std::array<double, 4>> color{{0, 0, 0, 0}, {1, 1, 1, 1}};  // (x, r, g, b)
  std::vector<std::array<double, 2>> opacity{{0, 0}, {1, 1}};            // (x, a)
  double range_lo = 0.0, range_hi = 1.0;
  std::vector<float> table2d;  // RGBA, index (g * nv + v) * 4
  int table2d_nv = 0, table2d_ng = 0;
  double gradient_max = 1.0;  // |grad u| (per world unit) mapped to the last table2d row
  void validate() const;
  // Exact piecewise-linear evaluation (clamped at the end points).
  std::array<double, 3> eval_color(double u) const;
  double eval_opacity(double u) const;
  // (r, g, b, a) of table2d, bilinear at u and g = |grad u| / gradient_max, both clamped to [0, 1].
  std::array<double, 4> eval_table2d(double u, double g) const;
  double normalize(double v) const;
};

struct RenderParams {
  Mode mode = Mode::Composite;
  TransferFunction tf;
  Shading shading;
  Gradient gradient = Gradient::N6;
  std::vector<ClipPlane> clip_planes;
  double sample_distance = 0.0;    // world units; <= 0 means min(spacing)
  double depth_cue_weight = 0.99;  // W per unit world distance (mode DepthCue)
  double opaque_threshold = 0.5;   // first_opaque: first sample with a(u) >= this
  // Sort-last bricks (cube3.parallel): with `lattice` set, samples are placed as for a volume
  // filling [lattice_lo, lattice_hi] (the whole volume's box) and only samples p with
  // region_lo <= p < region_hi are kept, so bricks of one volume share its sample lattice.
  bool lattice = false;
  Vec3 lattice_lo, lattice_hi;
  Vec3 region_lo{-HUGE_VAL, -HUGE_VAL, -HUGE_VAL}, region_hi{HUGE_VAL, HUGE_VAL, HUGE_VAL};
  // mip/minip only: output (u*, u*, u*, 1) where the ray has samples, for max/min compositing.
  bool output_extremum = false;
  // A volume whose axes are not at right angles (a sheared grid: a CT gantry tilt, a sheared
  // NIfTI sform; docs/conventions.md "Oriented volumes"). The camera and the clip planes are in
  // the world frame; the volume (origin, spacing), lattice and region are in its grid frame,
  // where its axes are the coordinate axes. A world point p is the grid-frame point unshear * p
  // (linear). Every ray o + t d (unit d, t world distance) is mapped to (unshear o) + t (unshear d),
  // so samples stay at t0 + k dt in world distance and opacity correction is unchanged; box
  // entry and exit are found in the grid frame; a gradient g found in the grid frame is the
  // world gradient unshear^T g (shading normals, |grad u| of 2D transfer functions); a clip
  // plane (o, n) is (unshear o, unshear^-T n) there. Identity (the default): nothing is mapped,
  // and every image is bit-identical to a build without this field.
  Mat3 unshear;
  bool is_brick_request() const {
    return lattice || output_extremum || region_lo.x > -HUGE_VAL || region_lo.y > -HUGE_VAL ||
           region_lo.z > -HUGE_VAL || region_hi.x < HUGE_VAL || region_hi.y < HUGE_VAL || region_hi.z < HUGE_VAL;
  }
  void validate() const;
};

// Counters read after a frame (bus transfers, samples, ...). Engines add what they count.
using Counters = std::map<std::string, double>;

}  // namespace cube3
