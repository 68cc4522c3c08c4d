// TRILIN [Cube-3 §3.4] against float64 tri-linear interpolation, with the bound
// derived in trilin.hpp: |err| <= R (3/256 + 3/256 + 1/256) + 2.
#include "pipeline/trilin.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>

using namespace cube3::sim;

TEST(Trilin, LutIsThePapersSizeAndAPartitionOfUnity) {
  EXPECT_EQ(Trilin::lut_bytes(), size_t(64 * 1024));
  Trilin t;
  for (int fa = 0; fa < 128; ++fa)
    for (int fb = 0; fb < 128; ++fb) {
      const auto& w = t.weights(fa, fb);
      ASSERT_EQ(w[0] + w[1] + w[2] + w[3], 128);
    }
}

TEST(Trilin, WithinTheDerivedBoundOfExactInterpolation) {
  Trilin t;
  std::mt19937 rng(std::random_device{}());
  double worst = 0;
  for (int trial = 0; trial < 200000; ++trial) {
    uint16_t cube[2][2][2];
    const int spread = trial % 3 == 0 ? 65535 : int(rng() % 4096);
    const int base = int(rng() % (65536 - spread));
    uint16_t lo = 65535, hi = 0;
    for (auto& p : cube)
      for (auto& r : p)
        for (auto& v : r)
          v = uint16_t(base + (spread ? rng() % (spread + 1) : 0)), lo = std::min(lo, v), hi = std::max(hi, v);
    const double a = std::uniform_real_distribution<double>(0, 127.0 / 128)(rng);
    const double b = std::uniform_real_distribution<double>(0, 127.0 / 128)(rng);
    const double c = std::uniform_real_distribution<double>(0, 127.0 / 128)(rng);
    int ia, fa, ib, fb, ic, fc;
    fixed_position(a, 2, ia, fa), fixed_position(b, 2, ib, fb), fixed_position(c, 2, ic, fc);
    if (ia || ib || ic) continue;  // rounded onto the next voxel: not this cube
    double exact = 0;
    for (int dc = 0; dc < 2; ++dc)
      for (int db = 0; db < 2; ++db)
        for (int da = 0; da < 2; ++da)
          exact += cube[dc][db][da] * (da ? a : 1 - a) * (db ? b : 1 - b) * (dc ? c : 1 - c);
    const double err = std::abs(t.interpolate(cube, fa, fb, fc) - exact);
    const double bound = double(hi - lo) * 7.0 / 256.0 + 2.0;
    ASSERT_LE(err, bound) << "trial " << trial;
    worst = std::max(worst, err / (double(hi - lo) + 1));
  }
  RecordProperty("worst_relative_error", std::to_string(worst));
}

TEST(Trilin, ConstantCubesAndCornersAreExact) {
  Trilin t;
  uint16_t cube[2][2][2];
  for (auto& p : cube)
    for (auto& r : p)
      for (auto& v : r) v = 54321;
  EXPECT_EQ(t.interpolate(cube, 77, 3, 101), 54321);
  uint16_t k = 0;
  for (auto& p : cube)
    for (auto& r : p)
      for (auto& v : r) v = uint16_t(1000 * ++k);
  EXPECT_EQ(t.interpolate(cube, 0, 0, 0), 1000);
}

TEST(Trilin, PerPlaneFractionsAreTwoBilinearsAndOneLinear) {
  // A perspective fan's two buffer planes may be averaged at different levels, so each
  // plane has its own (fa, fb); equal fractions give the one-weight result bit for bit.
  Trilin t;
  std::mt19937 rng(std::random_device{}());
  for (int trial = 0; trial < 20000; ++trial) {
    uint16_t cube[2][2][2];
    uint16_t lo = 65535, hi = 0;
    for (auto& p : cube)
      for (auto& r : p)
        for (auto& v : r) v = uint16_t(rng() % 65536), lo = std::min(lo, v), hi = std::max(hi, v);
    const int fa[2] = {int(rng() % 128), int(rng() % 128)}, fb[2] = {int(rng() % 128), int(rng() % 128)};
    const int fc = int(rng() % 128);
    const int same_a[2] = {fa[0], fa[0]}, same_b[2] = {fb[0], fb[0]};
    ASSERT_EQ(t.interpolate(cube, same_a, same_b, fc), t.interpolate(cube, fa[0], fb[0], fc));
    double plane[2];
    for (int c = 0; c < 2; ++c) {
      const double a = fa[c] / 128.0, b = fb[c] / 128.0;
      plane[c] = cube[c][0][0] * (1 - a) * (1 - b) + cube[c][0][1] * a * (1 - b) + cube[c][1][0] * (1 - a) * b +
                 cube[c][1][1] * a * b;
    }
    const double exact = plane[0] + (plane[1] - plane[0]) * (fc / 128.0);
    // The rounded products and integer rounding only (positions are exact here).
    ASSERT_LE(std::abs(t.interpolate(cube, fa, fb, fc) - exact), double(hi - lo) * 4.0 / 256.0 + 2.0);
  }
}
