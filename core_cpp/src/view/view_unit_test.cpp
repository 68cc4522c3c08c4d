// View unit [Cube-3 §3.2-3.3]: discrete rays, slope templates, PRP beam lists, bus maps.
#include "view/view_unit.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>

using namespace cube3;
using namespace cube3::sim;

namespace {
std::mt19937 rng(std::random_device{}());
double uni(double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); }
}  // namespace

TEST(ViewUnit, MajorAndFetchAxes) {
  Axes ax = choose_axes({0.1, -0.3, 0.9});
  EXPECT_EQ(ax.c, 2);
  EXPECT_EQ(ax.a, 0);  // the smaller remaining component: least shear inside the PRP
  EXPECT_EQ(ax.b, 1);
  ax = choose_axes({-0.8, 0.5, 0.2});
  EXPECT_EQ(ax.c, 0);
  EXPECT_EQ(ax.a, 2);
}

TEST(ViewUnit, DiscreteRaysAre26ConnectedAndFollowTheLine) {
  for (int trial = 0; trial < 500; ++trial) {
    const Vec3 p0{uni(-5, 20), uni(-5, 20), uni(-5, 20)}, p1{uni(-5, 20), uni(-5, 20), uni(-5, 20)};
    const auto r = discrete_ray(p0, p1);
    const Vec3 D = p1 - p0;
    int c = 2;
    for (int i = 1; i >= 0; --i)
      if (std::abs(D[i]) > std::abs(D[c])) c = i;
    const long expect = long(std::floor(std::max(p0[c], p1[c]))) - long(std::ceil(std::min(p0[c], p1[c]))) + 1;
    ASSERT_EQ(long(r.size()), std::max(expect, 0L));
    for (size_t k = 0; k < r.size(); ++k) {
      // The voxel is the floor of the line's point on its slice.
      const double t = (r[k][c] - p0[c]) / D[c];
      for (int i = 0; i < 3; ++i) {
        const double x = p0[i] + t * D[i];
        ASSERT_GE(x - r[k][i], -1e-9) << "trial " << trial;
        ASSERT_LT(x - r[k][i], 1.0 + 1e-9) << "trial " << trial;
      }
      if (k) {  // 26-connected: one step on the major axis, at most one on the others
        ASSERT_EQ(std::abs(r[k][c] - r[k - 1][c]), 1);
        for (int i = 0; i < 3; ++i) ASSERT_LE(std::abs(r[k][i] - r[k - 1][i]), 1);
      }
    }
  }
}

TEST(ViewUnit, SlopeTemplateHoldsForEveryLatticeRay) {
  for (int trial = 0; trial < 50; ++trial) {
    const double sa = uni(-1, 1), sb = uni(-1, 1);
    const int n = 1 + int(uni(1, 40));
    const auto t = slope_template(sa, sb, n);
    for (int ia = -3; ia <= 3; ++ia)
      for (int ib = -3; ib <= 3; ++ib) {
        const auto r = discrete_ray({double(ia), double(ib), 0}, {ia + sa * (n - 1), ib + sb * (n - 1), double(n - 1)});
        ASSERT_EQ(int(r.size()), n);
        for (int k = 0; k < n; ++k) {
          ASSERT_EQ(r[k][0], ia + t.da[k]);
          ASSERT_EQ(r[k][1], ib + t.db[k]);
        }
      }
  }
}

TEST(ViewUnit, PrpBeamListsCoverEachBeamOncePerView) {
  // Unit-lattice PRPs of a parallel view: every (b, c) beam of the volume belongs to
  // exactly one PRP (the scan lines partition the volume).
  for (int trial = 0; trial < 20; ++trial) {
    const int nb = 1 + int(uni(1, 30)), nc = 1 + int(uni(1, 30));
    const auto t = slope_template(0.0, uni(-1, 1), nc);
    std::set<std::pair<int, int>> seen;
    for (int beta = -nc - 1; beta <= nb + nc; ++beta)
      for (const auto& bm : prp_beams(beta, t, nb, nc)) ASSERT_TRUE(seen.insert({bm.b, bm.c}).second);
    EXPECT_EQ(int(seen.size()), nb * nc);
  }
}

TEST(ViewUnit, BusMapsNeverSendTwoVoxelsToOneGroupInOneTimeSlice) {
  for (int n : {16, 32, 64, 512})
    for (int m : {1, 2, 4, 8, 16}) {
      if (n % m) continue;
      for (int trial = 0; trial < 40; ++trial) {
        const int len = 1 + int(uni(0, n - 1)), k0 = int(uni(0, 3 * n)), off = int(uni(0, 3 * n));
        const BusMap map = bus_channel_map(n, m, len, k0, off);
        ASSERT_TRUE(bus_map_conflict_free(map)) << n << " " << m;
        int carried = 0;
        for (int s : map.src) carried += s >= 0;
        ASSERT_EQ(carried, len);
        // Table 1: module k is on channel k / m in time slice k % m.
        for (int s = 0; s < m; ++s)
          for (int g = 0; g < map.channels; ++g) {
            const int k = map.src[size_t(s) * map.channels + g];
            if (k >= 0) {
              ASSERT_EQ(k, g * m + s);
            }
          }
      }
    }
  // A map that does send two voxels to one group at once is caught.
  BusMap bad = bus_channel_map(32, 16, 32, 0, 0);
  bad.dst[0] = 0, bad.dst[1] = 1;  // slice 0: channels 0 and 1 both into group 0
  EXPECT_FALSE(bus_map_conflict_free(bad));
}

TEST(ViewUnit, AxisAlignedFrameMovesNSquaredBeams) {
  for (int n : {16, 32, 48}) {
    const auto f = count_parallel_frame(n, n, n, {0, 0, 1}, 16);
    EXPECT_EQ(f.prps, uint64_t(n));
    EXPECT_EQ(f.beams, uint64_t(n) * n);
    EXPECT_EQ(f.voxels, uint64_t(n) * n * n);
    EXPECT_EQ(f.time_slices, uint64_t(n) * n * 16);
  }
}
