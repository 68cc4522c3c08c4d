// RPC cone [Cube-3 §3.6]: the folded tree equals sequential front-to-back processing
// for every VCU operation and any start leaf.
#include "pipeline/cone.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

using namespace cube3::sim;

TEST(Cone, EqualsSequentialFrontToBack) {
  std::mt19937 rng(std::random_device{}());
  std::uniform_real_distribution<float> U(0, 1);
  for (int trial = 0; trial < 300; ++trial) {
    const int leaves = 1 + int(rng() % 40), count = int(rng() % 100), start = int(rng() % leaves);
    const double w = trial % 2 ? 1.0 : 0.9 + 0.1 * U(rng);
    std::vector<ConeSample> s(count);
    for (auto& x : s) {
      x.valid = U(rng) > 0.2;
      if (!x.valid) continue;
      x.a = U(rng) * 0.5f;
      for (auto& c : x.c) c = U(rng) * x.a;
      x.value = int(rng() % 1000);
      x.opaque = U(rng) > 0.8;
    }
    RayProjectionCone cone(leaves);
    // Composite
    double C = 0, A = 0;
    for (const auto& x : s)
      if (x.valid) C += (1 - A) * x.c[0], A += (1 - A) * x.a;
    auto r = cone.project(VcuOp::Composite, s.data(), count, start, 1.0);
    ASSERT_NEAR(r.c[0], C, 1e-5);
    ASSERT_NEAR(r.a, A, 1e-5);
    // Weighted sum with W^k
    double S = 0, SA = 0;
    for (int k = 0; k < count; ++k)
      if (s[k].valid) S += std::pow(w, k) * s[k].c[0], SA += std::pow(w, k) * s[k].a;
    r = cone.project(VcuOp::WeightedSum, s.data(), count, start, w);
    ASSERT_NEAR(r.c[0], S, 1e-4 * (1 + S));
    ASSERT_NEAR(r.a, SA, 1e-4 * (1 + SA));
    // Max / min: the first sample with the extreme value
    int best = -1, worst = -1;
    for (int k = 0; k < count; ++k) {
      if (!s[k].valid) continue;
      if (best < 0 || s[k].value > s[best].value) best = k;
      if (worst < 0 || s[k].value < s[worst].value) worst = k;
    }
    r = cone.project(VcuOp::Max, s.data(), count, start, 1.0);
    ASSERT_EQ(r.valid, best >= 0);
    if (best >= 0) {
      ASSERT_EQ(r.value, s[best].value);
    }
    r = cone.project(VcuOp::Min, s.data(), count, start, 1.0);
    if (worst >= 0) {
      ASSERT_EQ(r.value, s[worst].value);
    }
    // First opaque
    int first = -1;
    for (int k = 0; k < count && first < 0; ++k)
      if (s[k].opaque) first = k;
    r = cone.project(VcuOp::FirstOpaque, s.data(), count, start, 1.0);
    ASSERT_EQ(r.opaque, first >= 0);
    if (first >= 0) {
      ASSERT_EQ(r.value, s[first].value);
    }
  }
}
