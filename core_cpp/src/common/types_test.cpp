#include "cube3/types.hpp"
#include "cube3/thread_pool.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <random>
#include <string>

using namespace cube3;

TEST(TransferFunction, PiecewiseLinearAndClamped) {
  TransferFunction tf;
  tf.color = {{0.0, 0, 0, 0}, {0.5, 1, 0, 0}, {1.0, 1, 1, 1}};
  tf.opacity = {{0.2, 0.0}, {0.8, 1.0}};
  tf.validate();
  EXPECT_DOUBLE_EQ(tf.eval_color(0.25)[0], 0.5);
  EXPECT_DOUBLE_EQ(tf.eval_color(0.75)[1], 0.5);
  EXPECT_DOUBLE_EQ(tf.eval_opacity(0.1), 0.0);
  EXPECT_DOUBLE_EQ(tf.eval_opacity(0.5), 0.5);
  EXPECT_DOUBLE_EQ(tf.eval_opacity(0.9), 1.0);
}

TEST(TransferFunction, RejectsUnsortedAndOutOfRange) {
  TransferFunction tf;
  tf.opacity = {{0.5, 0.0}, {0.4, 1.0}};
  EXPECT_THROW(tf.validate(), std::invalid_argument);
  tf.opacity = {{0.0, 0.0}, {1.5, 1.0}};
  EXPECT_THROW(tf.validate(), std::invalid_argument);
  tf.opacity = {{0.0, 0.0}, {1.0, 1.0}};
  tf.range_lo = tf.range_hi = 3;
  EXPECT_THROW(tf.validate(), std::invalid_argument);
}

TEST(RenderParams, RejectsZeroNormalClipPlane) {
  RenderParams p;
  p.clip_planes.push_back({{0, 0, 0}, {0, 0, 0}});
  EXPECT_THROW(p.validate(), std::invalid_argument);
  EXPECT_THROW(mode_from_name("maximum"), std::invalid_argument);
  EXPECT_EQ(mode_from_name("depth_cue"), Mode::DepthCue);
}

// Mat3::inverse on fresh random matrices (well conditioned: the identity plus a random part of
// norm < 1): M M^-1 = M^-1 M = I within 1e-12; a singular matrix throws.
TEST(Mat3, InverseOfRandomMatricesAndSingularThrows) {
  std::mt19937_64 rng(std::random_device{}());
  std::uniform_real_distribution<double> uni(-0.3, 0.3);
  for (int draw = 0; draw < 100; ++draw) {
    Mat3 m;
    for (double& v : m.m) v += uni(rng);
    const Mat3 inv = m.inverse();
    for (int c = 0; c < 3; ++c) {
      Vec3 e;
      e[c] = 1;
      const Vec3 a = m * (inv * e), b = inv * (m * e);
      for (int r = 0; r < 3; ++r) {
        EXPECT_NEAR(a[r], r == c ? 1.0 : 0.0, 1e-12);
        EXPECT_NEAR(b[r], r == c ? 1.0 : 0.0, 1e-12);
      }
    }
    // transposed_times is M^T v: e_r . (M^T e_c) = M[c][r].
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) {
        Vec3 e;
        e[c] = 1;
        EXPECT_EQ(m.transposed_times(e)[r], m.m[3 * c + r]);
      }
  }
  EXPECT_TRUE(Mat3{}.is_identity());
  EXPECT_TRUE(Mat3{}.inverse().is_identity());
  Mat3 s;
  s.m = {1, 2, 3, 2, 4, 6, 0, 0, 1};  // row 2 = 2 row 1
  EXPECT_THROW(s.inverse(), std::invalid_argument);
  s.m = {0, 0, 0, 0, 0, 0, 0, 0, 0};
  EXPECT_THROW(s.inverse(), std::invalid_argument);
}

// RenderParams::validate: a shear (and a rotation) passes; a singular, nearly singular or
// non-finite unshear is refused, naming the field.
TEST(RenderParams, RefusesASingularUnshear) {
  RenderParams p;
  p.validate();
  p.unshear.m = {1, 0.4, -0.3, 0, 1, 0.25, 0, 0, 1};
  p.validate();
  p.unshear.m = {0, -1, 0, 1, 0, 0, 0, 0, 1};
  p.validate();
  auto refused = [&](std::array<double, 9> m) {
    p.unshear.m = m;
    try {
      p.validate();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what()).find("unshear") != std::string::npos;
    }
    return false;
  };
  EXPECT_TRUE(refused({1, 2, 3, 2, 4, 6, 0, 0, 1}));         // dependent rows
  EXPECT_TRUE(refused({1, 0, 0, 0, 1, 0, 0, 0, 0}));         // a zero row
  EXPECT_TRUE(refused({1, 0, 0, 0, 1, 0, 0, 1, 1e-9}));      // nearly singular
  EXPECT_TRUE(refused({1, 0, 0, 0, 1, 0, 0, 0, HUGE_VAL}));  // not finite
  EXPECT_TRUE(refused({1, 0, 0, 0, NAN, 0, 0, 0, 1}));
}

TEST(ThreadPool, CoversEveryIndexOnceAndRethrows) {
  ThreadPool pool(2);
  for (int rep = 0; rep < 50; ++rep) {
    std::vector<std::atomic<int>> hits(1000);
    pool.parallel_for(hits.size(), 7, [&](size_t b, size_t e, int) {
      for (size_t i = b; i < e; ++i) hits[i]++;
    });
    for (auto& h : hits) ASSERT_EQ(h.load(), 1);
  }
  EXPECT_THROW(pool.parallel_for(100, 1,
                                 [](size_t b, size_t, int) {
                                   if (b == 42) throw std::runtime_error("x");
                                 }),
               std::runtime_error);
}
