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

namespace {
// A random volume and a wide perspective camera near or inside it, looking anywhere.
struct FanCase {
  VolumeDesc vol;
  Camera cam;
};
FanCase random_fan(bool inside) {
  FanCase f;
  f.vol.nx = int(uni(6, 40)), f.vol.ny = int(uni(6, 40)), f.vol.nz = int(uni(6, 40));
  f.vol.spacing = {uni(0.5, 2), uni(0.5, 2), uni(0.5, 2)};
  f.vol.origin = {uni(-5, 5), uni(-5, 5), uni(-5, 5)};
  const Vec3 ext{f.vol.spacing.x * (f.vol.nx - 1), f.vol.spacing.y * (f.vol.ny - 1), f.vol.spacing.z * (f.vol.nz - 1)};
  const Vec3 centre = f.vol.origin + 0.5 * ext;
  const Vec3 d = normalize(Vec3{uni(-1, 1), uni(-1, 1), uni(-1, 1)});
  const double r = norm(ext);
  f.cam.position = inside ? centre + Vec3{uni(-0.3, 0.3) * ext.x, uni(-0.3, 0.3) * ext.y, uni(-0.3, 0.3) * ext.z}
                          : centre - uni(0.6, 1.5) * r * d;
  f.cam.focal_point = f.cam.position + d;
  f.cam.view_up = std::abs(d.z) < 0.9 ? Vec3{0, 0, 1} : Vec3{1, 0, 0};
  f.cam.view_angle = uni(30, 120);
  f.cam.parallel_projection = false;
  return f;
}
Vec3 index_dir(const Ray& r, const VolumeDesc& v) {
  return {r.dir.x / v.spacing.x, r.dir.y / v.spacing.y, r.dir.z / v.spacing.z};
}
}  // namespace

TEST(ViewUnit, EveryPixelRayIsInExactlyOneRaySetOfItsMajorAxis) {
  int multi = 0;
  for (int trial = 0; trial < 60; ++trial) {
    const FanCase f = random_fan(trial % 2 == 0);
    const int W = 24, H = 18;
    const auto sets = make_ray_sets(f.vol, f.cam, W, H, 0.5, 2.5);
    CameraRays rays(f.cam, W, H);
    std::vector<int> owner(W * H, -1);
    for (size_t s = 0; s < sets.size(); ++s)
      for (int p : sets[s].pixels) {
        ASSERT_EQ(owner[p], -1) << "pixel " << p << " in two ray sets";
        owner[p] = int(s);
        // The set's major axis and direction are the pixel ray's own (z-, x- or y-major).
        const Vec3 di = index_dir(rays.ray(p / W, p % W), f.vol);
        const int c = sets[s].ax.c;
        for (int k = 0; k < 3; ++k) ASSERT_LE(std::abs(di[k]), std::abs(di[c]) + 1e-12);
        ASSERT_EQ(sets[s].sign, di[c] > 0 ? 1 : -1);
        ASSERT_FALSE(sets[s].parallel);
      }
    // Every pixel that sees the box has a set.
    const Vec3 lo = f.vol.origin;
    const Vec3 hi{lo.x + f.vol.spacing.x * (f.vol.nx - 1), lo.y + f.vol.spacing.y * (f.vol.ny - 1),
                  lo.z + f.vol.spacing.z * (f.vol.nz - 1)};
    for (int p = 0; p < W * H; ++p) {
      double t0, t1;
      const bool hit = intersect_box(rays.ray(p / W, p % W), lo, hi, t0, t1, 1e-6 * f.vol.spacing) &&
                       t1 >= std::max(t0, 0.0);
      ASSERT_EQ(hit, owner[p] >= 0) << "pixel " << p;
    }
    multi += sets.size() > 1;
  }
  EXPECT_GT(multi, 0);  // wide fans do need separate x-, y- and z-major sets
}

TEST(ViewUnit, FanRaySpacingIsTheBeamScaleOfEveryPrp) {
  for (int trial = 0; trial < 60; ++trial) {
    const FanCase f = random_fan(trial % 3 == 0);
    const auto sets = make_ray_sets(f.vol, f.cam, 20, 16, 0.5, 2.5);
    for (const auto& rs : sets) {
      const int dims[3] = {f.vol.nx, f.vol.ny, f.vol.nz};
      // The base plane is the fan's front: the near face, or one voxel beyond the eye.
      const double ec = rs.eye_index[rs.ax.c];
      ASSERT_GE(rs.sign * (rs.c_ref - ec), 1.0 - 1e-9);
      const double near = rs.sign > 0 ? 0 : dims[rs.ax.c] - 1;
      ASSERT_TRUE(rs.c_ref == near || std::abs(rs.c_ref - (ec + rs.sign)) < 1e-9);
      EXPECT_NEAR(rs.ray_spacing(rs.c_ref), rs.h, 1e-12);
      for (int rep = 0; rep < 20; ++rep) {
        const int alpha = int(uni(0, rs.na - 1)), beta = int(uni(0, rs.nb - 1));  // one PRP, one ray in it
        const double c = uni(0, dims[rs.ax.c] - 1);
        if (rs.sign * (c - ec) <= 0) continue;  // behind the eye
        // Where this ray and its neighbours in the PRP (alpha + 1) and across PRPs
        // (beta + 1) cross slice c, in index space.
        auto cross = [&](int a, int b) {
          double tb;
          const Ray r = rs.world_ray(a, b, tb);
          const Vec3 di = index_dir(r, f.vol);
          Vec3 oi;
          for (int k = 0; k < 3; ++k) oi[k] = (r.origin[k] - f.vol.origin[k]) / f.vol.spacing[k];
          return oi + ((c - oi[rs.ax.c]) / di[rs.ax.c]) * di;
        };
        const Vec3 p = cross(alpha, beta), pa = cross(alpha + 1, beta), pb = cross(alpha, beta + 1);
        const double s = rs.ray_spacing(c);
        ASSERT_NEAR(norm(pa - p), s, 1e-9 * (1 + s));
        ASSERT_NEAR(norm(pb - p), s, 1e-9 * (1 + s));
        ASSERT_NEAR(pa[rs.ax.a] - p[rs.ax.a], s, 1e-9 * (1 + s));  // the scale acts along a ...
        ASSERT_NEAR(pb[rs.ax.b] - p[rs.ax.b], s, 1e-9 * (1 + s));  // ... and across the PRPs along b
        // Averaging level: 2^L beams into one with 2^L <= spacing < 2^(L+1) (none below 2).
        const int L = rs.averaging_level(c);
        if (s < 2) {
          ASSERT_EQ(L, 0);
        } else {
          ASSERT_LE(double(1 << L), s);
          if (L < kMaxAveragingLevel) {
            ASSERT_LT(s, double(2 << L));
          }
        }
      }
    }
  }
}

TEST(ViewUnit, ParallelRaySetsKeepTheirSpacingAndAreNeverAveraged) {
  FanCase f = random_fan(false);
  f.cam.parallel_projection = true;
  f.cam.parallel_scale = 10;
  const auto sets = make_ray_sets(f.vol, f.cam, 20, 16, 0.5, 2.5);
  ASSERT_EQ(sets.size(), 1u);
  for (double c : {0.0, 3.0, 100.0}) {
    EXPECT_EQ(sets[0].ray_spacing(c), sets[0].h);
    EXPECT_EQ(sets[0].averaging_level(c), 0);
  }
}
