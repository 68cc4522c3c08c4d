// The SIMD setup of tetrahedra (every kernel this CPU runs, tet_setup-inl.h) against
// setup_tet, one at a time, on fresh random tetrahedra: sizes over five decades, partly or
// wholly off the image, flat ones and ones with a face seen edge-on or nearly.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "mesh/raster.hpp"
#include "mesh/tet_setup.hpp"

namespace cube3::mesh::raster {
namespace {

void expect_same(const TetRec& a, const TetRec& b, const std::string& what) {
  ASSERT_EQ(int(a.kind), int(b.kind)) << what;
  ASSERT_EQ(int(a.cls), int(b.cls)) << what;
  EXPECT_EQ(a.px0, b.px0) << what;
  EXPECT_EQ(a.px1, b.px1) << what;
  EXPECT_EQ(a.py0, b.py0) << what;
  EXPECT_EQ(a.py1, b.py1) << what;
  if (a.kind != kFloat) return;
  ASSERT_EQ(int(a.nf), int(b.nf)) << what;
  auto near = [&](float x, float y, float scale, const char* f) {
    EXPECT_NEAR(x, y, 2e-6f * (std::abs(x) + scale)) << what << " " << f;
  };
  for (int q = 0; q < 4; ++q) {
    const float slope = std::abs(a.cx[q]) + std::abs(a.cy[q]);
    near(a.cx[q], b.cx[q], 1e-3f, "cx");
    near(a.cy[q], b.cy[q], 1e-3f, "cy");
    near(a.c0[q], b.c0[q], 1e-3f + slope * float(a.px1 - a.px0 + a.py1 - a.py0 + 2), "c0");
  }
  const float sg = std::abs(a.sx) + std::abs(a.sy) + std::abs(a.sz);
  near(a.sx, b.sx, 1e-3f, "sx");
  near(a.sy, b.sy, 1e-3f, "sy");
  near(a.sz, b.sz, 1e-3f, "sz");
  near(a.s0, b.s0, 1.0f + sg * float(a.px1 - a.px0 + a.py1 - a.py0 + 2), "s0");
  near(a.zref, b.zref, 1e-3f, "zref");
}

TEST(TetSetup, SimdSetupMatchesSetupTet) {
  std::random_device rd;
  const unsigned seed = rd();
  SCOPED_TRACE("seed " + std::to_string(seed));
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(0, 1);
  const int W = 300, H = 200;
  std::vector<std::array<Vec3, 4>> pts;
  std::vector<std::array<double, 4>> sc;
  for (int t = 0; t < 20000; ++t) {
    const double size = std::pow(10.0, -1.5 + 4.5 * U(rng));
    const Vec3 c{-40 + (W + 80) * U(rng), -40 + (H + 80) * U(rng), 1 + 10 * U(rng)};
    std::array<Vec3, 4> p;
    std::array<double, 4> s;
    for (int k = 0; k < 4; ++k)
      p[size_t(k)] = {c.x + size * (U(rng) - 0.5), c.y + size * (U(rng) - 0.5), c.z + 0.01 * size * (U(rng) - 0.5)},
      s[size_t(k)] = U(rng);
    const int kind = t % 10;
    if (kind == 1) p[3] = 0.5 * (p[0] + p[1]) + Vec3{0, 0, 1e-12};  // flat: four points in a plane
    if (kind == 2) p[3] = {p[0].x + (p[1].x - p[0].x) * 0.3, p[0].y + (p[1].y - p[0].y) * 0.3, p[3].z};  // edge-on face
    if (kind == 3) p[2].x = p[0].x + (p[1].x - p[0].x) * 0.7 + 1e-6 * size, p[2].y = p[0].y + (p[1].y - p[0].y) * 0.7;
    pts.push_back(p), sc.push_back(s);
  }
  int tested = 0;
  for (const auto& k : simd_kernels_built()) {
    if (!cpu_runs(k)) continue;
    ++tested;
    int kinds[3] = {0, 0, 0};
    for (size_t t0 = 0; t0 < pts.size(); t0 += 13) {  // batches of 13: not a multiple of any width
      SetupBatch B;
      std::vector<TetRec> got(SetupBatch::kMax), want(SetupBatch::kMax);
      TetRec* out[SetupBatch::kMax];
      B.n = int(std::min<size_t>(13, pts.size() - t0));
      for (int l = 0; l < SetupBatch::kMax; ++l) {
        const size_t t = t0 + size_t(l < B.n ? l : 0);
        for (int v = 0; v < 4; ++v)
          B.x[v][l] = pts[t][size_t(v)].x, B.y[v][l] = pts[t][size_t(v)].y, B.z[v][l] = pts[t][size_t(v)].z,
          B.s[v][l] = sc[t][size_t(v)];
        out[l] = &got[size_t(l)];
      }
      k.setup(B, W, H, out);
      for (int l = 0; l < B.n; ++l) {
        const size_t t = t0 + size_t(l);
        setup_tet(pts[t].data(), sc[t].data(), W, H, want[size_t(l)]);
        ++kinds[want[size_t(l)].kind];
        expect_same(want[size_t(l)], got[size_t(l)], std::string(k.name) + " tetrahedron " + std::to_string(t));
      }
    }
    // Every outcome was drawn, each many times: skipped (flat, off the image; ~11,600 of the
    // 20,000), the double path (the edge-on draws: ~1,000), the float kernels (~7,400).
    EXPECT_GT(kinds[kSkip], 5000) << k.name;
    EXPECT_GT(kinds[kExact], 500) << k.name;
    EXPECT_GT(kinds[kFloat], 4000) << k.name;
  }
  if (!tested) GTEST_SKIP() << "this CPU runs none of the SIMD kernels built";
}

}  // namespace
}  // namespace cube3::mesh::raster
