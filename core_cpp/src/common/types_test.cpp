#include "cube3/types.hpp"
#include "cube3/thread_pool.hpp"

#include <gtest/gtest.h>

#include <atomic>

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
