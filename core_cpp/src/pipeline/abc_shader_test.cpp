// ABC shader [Cube-3 §3.5]: the gradient estimators recover a linear field exactly
// from oblique (non-orthogonal) stencils; the light LUT matches Phong.
#include "pipeline/abc_shader.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

using namespace cube3;
using namespace cube3::sim;

TEST(AbcShader, EstimatorsAreExactForLinearFields) {
  std::mt19937 rng(std::random_device{}());
  std::uniform_real_distribution<double> U(-1, 1);
  for (int trial = 0; trial < 100; ++trial) {
    const Vec3 g{U(rng), U(rng), U(rng)};
    // Neighbour-ray steps along a and b, and an oblique step along the ray.
    const Vec3 e[3] = {{0.5, 0, 0}, {0, 0.7, 0}, {0.3 * U(rng), 0.3 * U(rng), 0.8}};
    Vec3 dp[3];
    double du[3];
    for (int i = 0; i < 3; ++i) dp[i] = 2.0 * e[i], du[i] = dot(g, dp[i]);
    const Vec3 r = gradient_from_pairs(dp, du);
    for (int i = 0; i < 3; ++i) ASSERT_NEAR(r[i], g[i], 1e-9);
    Vec3 dq[26];
    double dv[26];
    int m = 0;
    for (int a = -1; a <= 1; ++a)
      for (int b = -1; b <= 1; ++b)
        for (int c = -1; c <= 1; ++c)
          if (a || b || c) dq[m] = double(a) * e[0] + double(b) * e[1] + double(c) * e[2], dv[m] = dot(g, dq[m]), ++m;
    const Vec3 q = gradient_least_squares(dq, dv, m);
    for (int i = 0; i < 3; ++i) ASSERT_NEAR(q[i], g[i], 1e-9);
  }
}

TEST(AbcShader, LightLutMatchesPhong) {
  Shading s;
  s.enabled = true;
  LightLUT lut(s);
  std::mt19937 rng(std::random_device{}());
  std::uniform_real_distribution<double> U(-1, 1);
  for (int trial = 0; trial < 1000; ++trial) {
    const Vec3 g{U(rng), U(rng), U(rng)}, L = normalize(Vec3{U(rng), U(rng), U(rng)});
    double rgb[3] = {0.3, 0.6, 0.9};
    lut.shade(rgb, g, L);
    const double nl = std::abs(dot(g, L)) / norm(g);
    for (int c = 0; c < 3; ++c) {
      const double want = std::clamp(
          (0.3 + 0.3 * c) * (s.ambient + s.diffuse * nl) + s.specular * std::pow(nl, s.specular_power), 0.0, 1.0);
      ASSERT_NEAR(rgb[c], want, 2e-5);
    }
  }
}
