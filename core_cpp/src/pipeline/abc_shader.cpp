// ABC shader: gradients, light LUT and transfer-function LUTs [Cube-3 §3.5].
#include "pipeline/abc_shader.hpp"

#include <algorithm>
#include <cmath>

namespace cube3::sim {

namespace {
double det3(const double m[3][3]) {
  return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
         m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}
// Cramer's rule for m x = r.
Vec3 solve3(const double m[3][3], const double r[3]) {
  const double d = det3(m);
  if (!(std::abs(d) > 1e-300)) return {0, 0, 0};
  Vec3 x;
  for (int k = 0; k < 3; ++k) {
    double t[3][3];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) t[i][j] = j == k ? r[i] : m[i][j];
    x[k] = det3(t) / d;
  }
  return x;
}
}  // namespace

Vec3 gradient_from_pairs(const Vec3 dp[3], const double du[3]) {
  double m[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m[i][j] = dp[i][j];
  return solve3(m, du);
}

Vec3 gradient_least_squares(const Vec3* dp, const double* du, int count) {
  double m[3][3] = {{0, 0, 0}, {0, 0, 0}, {0, 0, 0}}, r[3] = {0, 0, 0};
  for (int k = 0; k < count; ++k)
    for (int i = 0; i < 3; ++i) {
      r[i] += dp[k][i] * du[k];
      for (int j = 0; j < 3; ++j) m[i][j] += dp[k][i] * dp[k][j];
    }
  return solve3(m, r);
}

ClassifyLUT::ClassifyLUT(const TransferFunction& tf, double offset, double scale, double dt) : tf_(tf), dt_(dt) {
  u0_ = (offset - tf.range_lo) / (tf.range_hi - tf.range_lo);
  du_ = scale / (tf.range_hi - tf.range_lo);
  rgb_.resize(65536 * 3);
  a_.resize(65536);
  alpha_.resize(65536);
  u_.resize(65536);
  for (int w = 0; w < 65536; ++w) {
    const double u = std::clamp(tf.normalize(offset + scale * w), 0.0, 1.0);
    u_[w] = u;
    const auto c = tf.eval_color(u);
    const double a = tf.eval_opacity(u);
    for (int k = 0; k < 3; ++k) rgb_[size_t(w) * 3 + k] = float(c[k]);
    a_[w] = float(a);
    alpha_[w] = float(1.0 - std::pow(1.0 - a, dt));
  }
}

void ClassifyLUT::lookup2d(int word, double g, double rgb[3], double& a) const {
  const auto o = tf_.eval_table2d(u_[word], g);
  rgb[0] = o[0], rgb[1] = o[1], rgb[2] = o[2], a = o[3];
}

LightLUT::LightLUT(const Shading& s) : ambient_(s.ambient) {
  for (int i = 0; i <= kSize; ++i) {
    const double x = double(i) / kSize;
    diffuse_[i] = s.ambient + s.diffuse * x;
    specular_[i] = s.specular * std::pow(x, s.specular_power);
  }
}

void LightLUT::shade(double rgb[3], const Vec3& g, const Vec3& light) const {
  const double gm = norm(g);
  double dif = ambient_, spec = 0;
  if (gm > 0) {
    const double x = std::min(std::abs(dot(g, light)) / gm, 1.0) * kSize;
    const int i = std::min(int(x), kSize - 1);
    const double f = x - i;
    dif = diffuse_[i] + f * (diffuse_[i + 1] - diffuse_[i]);
    spec = specular_[i] + f * (specular_[i + 1] - specular_[i]);
  }
  for (int c = 0; c < 3; ++c) rgb[c] = std::clamp(rgb[c] * dif + spec, 0.0, 1.0);
}

}  // namespace cube3::sim
