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

// A sheared volume (make_ray_sets with an unshear U): the sets are those of the pixel rays
// mapped into the grid frame, and every lattice ray is the grid-frame image of a world ray of
// the camera, parametrised by world distance.
TEST(ViewUnit, ShearedRaySetsHoldTheWorldRaysMappedIntoTheGridFrame) {
  int checked[2] = {0, 0};  // lattice rays checked, perspective and parallel
  for (int trial = 0; trial < 40; ++trial) {
    FanCase f = random_fan(trial % 4 == 0);
    const bool parallel = trial % 2 == 1;
    if (parallel) {
      f.cam.parallel_projection = true;
      f.cam.parallel_scale = uni(2, 20);
      f.cam.position = f.cam.focal_point - uni(30, 60) * normalize(f.cam.focal_point - f.cam.position);
    }
    Mat3 U;
    U.m = {1, uni(-0.4, 0.4), uni(-0.4, 0.4), 0, uni(0.7, 1.3), uni(-0.4, 0.4), uni(-0.3, 0.3), 0, uni(0.7, 1.3)};
    const Mat3 Ui = U.inverse();
    const int W = 20, H = 16;
    const GridRays rays(f.cam, W, H, U);
    const CameraRays world(f.cam, W, H);
    ASSERT_TRUE(rays.mapped());
    for (int p = 0; p < W * H; p += 7) {  // a grid ray is U times the world ray
      const Ray g = rays.ray(p / W, p % W), w = world.ray(p / W, p % W);
      for (int k = 0; k < 3; ++k) {
        ASSERT_NEAR(g.origin[k], (U * w.origin)[k], 1e-9 * (1 + norm(w.origin)));
        ASSERT_NEAR(g.dir[k], (U * w.dir)[k], 1e-12);
      }
    }
    const auto sets = make_ray_sets(f.vol, f.cam, W, H, 0.5, 2.5, U);
    std::vector<int> owner(W * H, -1);
    const Vec3 lo = f.vol.origin;
    const Vec3 hi{lo.x + f.vol.spacing.x * (f.vol.nx - 1), lo.y + f.vol.spacing.y * (f.vol.ny - 1),
                  lo.z + f.vol.spacing.z * (f.vol.nz - 1)};
    for (size_t s = 0; s < sets.size(); ++s) {
      const RaySet& rs = sets[s];
      ASSERT_TRUE(rs.sheared);
      ASSERT_EQ(rs.parallel, parallel);
      for (int p : rs.pixels) {  // classified by the mapped ray's major axis in index space
        ASSERT_EQ(owner[p], -1);
        owner[p] = int(s);
        const Vec3 di = index_dir(rays.ray(p / W, p % W), f.vol);
        for (int k = 0; k < 3; ++k) ASSERT_LE(std::abs(di[k]), std::abs(di[rs.ax.c]) + 1e-12);
        ASSERT_EQ(rs.sign, di[rs.ax.c] > 0 ? 1 : -1);
      }
      for (int rep = 0; rep < 10; ++rep) {
        const int a = int(uni(0, rs.na - 1)), b = int(uni(0, rs.nb - 1));
        double tb;
        const Ray r = rs.world_ray(a, b, tb);
        const Vec3 q = rs.base_index(a, b);
        const Vec3 base{lo.x + f.vol.spacing.x * q.x, lo.y + f.vol.spacing.y * q.y, lo.z + f.vol.spacing.z * q.z};
        const Vec3 at = r.origin + tb * r.dir;  // t_base is the lattice point's crossing
        for (int k = 0; k < 3; ++k) ASSERT_NEAR(at[k], base[k], 1e-9 * (1 + norm(base)));
        // In the world: a unit direction, t the world distance from the camera plane or the eye.
        const Vec3 wo = Ui * r.origin, wd = Ui * r.dir;
        ASSERT_NEAR(norm(wd), 1.0, 1e-12);
        if (parallel) {
          for (int k = 0; k < 3; ++k) ASSERT_NEAR(wd[k], world.direction()[k], 1e-12);
          ASSERT_NEAR(dot(wo - f.cam.position, world.direction()), 0.0, 1e-9 * (1 + norm(wo)));
        } else {
          for (int k = 0; k < 3; ++k) ASSERT_NEAR(wo[k], f.cam.position[k], 1e-9 * (1 + norm(wo)));
          ASSERT_NEAR(norm(Ui * at - f.cam.position), tb, 1e-9 * (1 + tb));
        }
        ++checked[parallel];
      }
    }
    for (int p = 0; p < W * H; ++p) {  // every pixel whose mapped ray meets the grid box has a set
      double t0, t1;
      const bool hit = intersect_box(rays.ray(p / W, p % W), lo, hi, t0, t1, 1e-6 * f.vol.spacing) &&
                       t1 >= std::max(t0, 0.0);
      ASSERT_EQ(hit, owner[p] >= 0) << "pixel " << p;
    }
  }
  EXPECT_GT(checked[0], 100);
  EXPECT_GT(checked[1], 100);
}

TEST(ViewUnit, IdentityGridRaysAreTheCameraRays) {
  const FanCase f = random_fan(false);
  const GridRays g(f.cam, 12, 10);
  const CameraRays c(f.cam, 12, 10);
  EXPECT_FALSE(g.mapped());
  for (int i = 0; i < 10; ++i)
    for (int j = 0; j < 12; ++j) {
      const Ray a = g.ray(i, j), b = c.ray(i, j);
      for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(a.origin[k], b.origin[k]);
        EXPECT_EQ(a.dir[k], b.dir[k]);
      }
    }
  for (const auto& rs : make_ray_sets(f.vol, f.cam, 12, 10, 0.5, 2.5, Mat3{})) EXPECT_FALSE(rs.sheared);
}
