// The SIMD kernels (fast/simd_kernels.hpp), every one this CPU runs (Highway's
// SupportedTargets), against the exact caster on fresh random inputs: volumes of every dtype
// (white noise, or blobs in zeros so that bricks and coarse bricks are skipped), spacing,
// origin, camera (perspective and parallel), transfer function, sample distance, shading and
// clip planes. The bound is the fast engine's (45 dB, tests/test_reference_agreement.py), as
// the median of 5 draws (a grazing silhouette ray may have a sample in double and none in
// float). MIP / MinIP must also equal the scalar kernel's image within float rounding.
#include <gtest/gtest.h>

#include <iterator>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <tuple>
#include <vector>

#include "cube3/camera.hpp"
#include "cube3/engine.hpp"
#include "cube3/thread_pool.hpp"
#include "fast/brick_grid.hpp"
#include "fast/exact_caster.hpp"
#include "fast/frame.hpp"
#include "fast/simd_kernels.hpp"

using namespace cube3;

namespace {

constexpr int kW = 40, kH = 32;

double psnr(const std::vector<float>& a, const std::vector<float>& b) {
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) s += (double(a[i]) - b[i]) * (double(a[i]) - b[i]);
  const double mse = s / double(a.size());
  return mse == 0 ? std::numeric_limits<double>::infinity() : 10.0 * std::log10(1.0 / mse);
}

struct Case {
  VolumeData vol;
  RenderRequest req;
  std::string what;
};

Case random_case(std::mt19937_64& rng, Mode mode, bool shade, DType dtype, bool sparse, uint64_t id) {
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  auto pick = [&](int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); };
  Case c;
  VolumeDesc& d = c.vol.desc;
  d.nx = pick(3, 23), d.ny = pick(2, 21), d.nz = pick(2, 19), d.dtype = dtype;
  if (sparse) d.nx = pick(20, 40), d.ny = pick(20, 40), d.nz = pick(20, 40);
  d.spacing = {uni(0.5, 2), uni(0.5, 2), uni(0.5, 2)};
  d.origin = {uni(-5, 5), uni(-5, 5), uni(-5, 5)};
  c.vol.volume_id = id, c.vol.version = 1;
  c.vol.storage = std::shared_ptr<std::byte[]>(new std::byte[d.bytes()]);
  const double top = dtype == DType::U8 ? 255 : dtype == DType::U16 ? 65535 : 1;
  // Blobs: a few spheres in zeros, so most bricks hold only zeros.
  double cx[3][3], rad[3];
  for (int s = 0; s < 3; ++s) {
    cx[s][0] = uni(0.2, 0.8) * d.nx, cx[s][1] = uni(0.2, 0.8) * d.ny, cx[s][2] = uni(0.2, 0.8) * d.nz;
    rad[s] = uni(2, 6);
  }
  for (int z = 0; z < d.nz; ++z)
    for (int y = 0; y < d.ny; ++y)
      for (int x = 0; x < d.nx; ++x) {
        double v = uni(0, 1);
        if (sparse) {
          double w = 0;
          for (int s = 0; s < 3; ++s) {
            const double r = std::hypot(x - cx[s][0], y - cx[s][1], z - cx[s][2]) / rad[s];
            w = std::max(w, r < 1 ? (1 - r) * v : 0.0);
          }
          v = w;
        }
        const size_t i = (size_t(z) * d.ny + y) * d.nx + x;
        if (dtype == DType::U8) reinterpret_cast<uint8_t*>(c.vol.storage.get())[i] = uint8_t(std::lround(v * top));
        if (dtype == DType::U16) reinterpret_cast<uint16_t*>(c.vol.storage.get())[i] = uint16_t(std::lround(v * top));
        if (dtype == DType::F32) reinterpret_cast<float*>(c.vol.storage.get())[i] = float(v * 3 - 1);
      }
  c.vol.dirty = {Box{0, d.nx, 0, d.ny, 0, d.nz}};

  RenderParams& p = c.req.params;
  p.mode = mode;
  TransferFunction& tf = p.tf;
  tf.range_lo = dtype == DType::F32 ? -1 : 0, tf.range_hi = dtype == DType::F32 ? 2 : top;
  tf.color = {{0, uni(0, 1), uni(0, 1), uni(0, 1)},
              {uni(0.2, 0.8), uni(0, 1), uni(0, 1), uni(0, 1)},
              {1, uni(0, 1), uni(0, 1), uni(0, 1)}};
  // Zero opacity below a random u (skippable bricks), then up to a random level.
  const double u0 = uni(0, 0.4);
  tf.opacity = {{0, 0}, {u0, 0}, {uni(u0 + 0.05, 0.9), uni(0.1, 1)}, {1, uni(0.1, 1)}};
  p.shading.enabled = shade;
  p.sample_distance = uni(0.4, 1.2) * std::min({d.spacing.x, d.spacing.y, d.spacing.z});
  const Vec3 lo = d.origin,
             hi = {lo.x + (d.nx - 1) * d.spacing.x, lo.y + (d.ny - 1) * d.spacing.y, lo.z + (d.nz - 1) * d.spacing.z};
  const Vec3 mid = 0.5 * (lo + hi);
  const double diag = std::sqrt((hi.x - lo.x) * (hi.x - lo.x) + (hi.y - lo.y) * (hi.y - lo.y) +
                                (hi.z - lo.z) * (hi.z - lo.z));
  if (pick(0, 3) == 0) {
    ClipPlane cp;
    cp.origin = mid, cp.normal = {uni(-1, 1), uni(-1, 1), uni(-1, 1)};
    p.clip_planes.push_back(cp);
  }
  Camera& cam = c.req.camera;
  const double th = uni(0, 2 * M_PI), ph = uni(-1.2, 1.2), dist = uni(1.5, 3) * diag + 1;
  cam.position = mid + dist * Vec3{std::cos(th) * std::cos(ph), std::sin(th) * std::cos(ph), std::sin(ph)};
  cam.focal_point = mid + 0.1 * diag * Vec3{uni(-1, 1), uni(-1, 1), uni(-1, 1)};
  cam.view_up = {uni(-1, 1), uni(-1, 1), 1};
  cam.parallel_projection = pick(0, 1);
  cam.parallel_scale = 0.6 * diag + 0.5;
  c.req.width = kW, c.req.height = kH;
  char buf[256];
  std::snprintf(buf, sizeof buf, "mode %s dtype %s %dx%dx%d%s%s%s%s", mode_name(mode), dtype_name(dtype), d.nx, d.ny,
                d.nz, sparse ? " sparse" : "", p.shading.enabled ? " shaded" : "",
                cam.parallel_projection ? " parallel" : " perspective", p.clip_planes.empty() ? "" : " clipped");
  c.what = buf;
  return c;
}

// What the SIMD march renders: composite (unshaded and shaded), MIP, MinIP, x-ray.
struct Look {
  Mode mode;
  bool shade;
};
const Look kLooks[] = {
    {Mode::Composite, false}, {Mode::Composite, true}, {Mode::Mip, false}, {Mode::Minip, false}, {Mode::Xray, false}};

// A kernel's image of a frame, with its sample count.
struct Rendered {
  std::vector<float> img;
  double samples = 0;
};

// The image of one kernel, tile by tile as the engine renders it.
Rendered render_with(fast::TileKernel kernel, const Case& c, ThreadPool& pool, fast::Frame& f) {
  Counters counters;
  fast::BrickCache cache;
  const fast::BrickGrid& bricks = cache.get(c.vol, pool, counters);
  CameraRays rays(c.req.camera, c.req.width, c.req.height);
  fast::setup_frame(f, c.vol, c.req, rays, bricks);
  Rendered out;
  out.img.assign(size_t(kW) * kH * 4, -1.f);
  for (int r0 = 0; r0 < kH; r0 += 16)
    for (int c0 = 0; c0 < kW; c0 += 16)
      out.samples += kernel(f, r0, std::min(r0 + 16, kH), c0, std::min(c0 + 16, kW), out.img.data());
  return out;
}

uint64_t fresh_seed() {
  std::random_device rd;
  return (uint64_t(rd()) << 32) | rd();
}

// Test names of the (look, dtype, sparse) parameters.
std::string look_name(const ::testing::TestParamInfo<std::tuple<int, DType, bool>>& info) {
  const Look& l = kLooks[std::get<0>(info.param)];
  return std::string(mode_name(l.mode)) + (l.shade ? "_shaded_" : "_") + dtype_name(std::get<1>(info.param)) +
         (std::get<2>(info.param) ? "_sparse" : "_dense");
}

std::vector<const fast::SimdKernel*> runnable() {
  std::vector<const fast::SimdKernel*> out;
  for (const auto& k : fast::simd_kernels_built())
    if (fast::cpu_runs(k)) out.push_back(&k);
  return out;
}

TEST(RaycastSimd, BuildHasKernelsAndTheCpuRunsOneWhereItHasTheIsa) {
  EXPECT_FALSE(fast::simd_kernels_built().empty());
  for (const auto& k : fast::simd_kernels_built())
    std::printf("built: %s (%s)\n", k.name, fast::cpu_runs(k) ? "runs" : "not on this CPU");
#if defined(__x86_64__)
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) {
    ASSERT_NE(fast::choose_simd_kernel("avx2"), nullptr);
    EXPECT_STREQ(fast::choose_simd_kernel("avx2")->name, "avx2");
    EXPECT_EQ(fast::choose_simd_kernel("avx2")->lanes(), 8);
    bool built512 = false;  // not in the sanitized build, which compiles the AVX2 target only
    for (const auto& k : fast::simd_kernels_built()) built512 |= !std::strcmp(k.name, "avx512");
    if (built512) ASSERT_NE(fast::choose_simd_kernel("avx512"), nullptr);  // falls back to the next narrower
    else EXPECT_EQ(fast::choose_simd_kernel("avx512"), nullptr);           // not built for this architecture
  }
#endif
  EXPECT_EQ(fast::choose_simd_kernel("no-such-isa"), nullptr);
}

class RaycastSimdModes : public ::testing::TestWithParam<std::tuple<int, DType, bool>> {};

TEST_P(RaycastSimdModes, EveryKernelTheCpuRunsMatchesTheExactCaster) {
  const auto [look, dtype, sparse] = GetParam();
  const Mode mode = kLooks[look].mode;
  const auto kernels = runnable();
  if (kernels.empty()) GTEST_SKIP() << "no SIMD kernel runs on this CPU";
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  for (const fast::SimdKernel* k : kernels) {
    std::vector<double> ps;
    std::string worst;
    double worst_p = std::numeric_limits<double>::infinity();
    for (int draw = 0; draw < 5; ++draw) {
      static uint64_t id = 1000;
      Case c = random_case(rng, mode, kLooks[look].shade, dtype, sparse, ++id);
      fast::Frame f;
      Counters counters;
      std::vector<float> want(size_t(kW) * kH * 4);
      render_exact(pool, c.vol, c.req, want.data(), counters);
      const std::vector<float> got = render_with(k->run, c, pool, f).img;
      ASSERT_TRUE(fast::simd_covers(f)) << c.what;
      const double p = psnr(got, want);
      ps.push_back(p);
      if (p < worst_p) worst_p = p, worst = c.what;
      if (mode == Mode::Mip || mode == Mode::Minip) {  // the same samples in float: equal within rounding
        fast::Frame fs;
        const std::vector<float> scalar = render_with(fast::render_tile_scalar, c, pool, fs).img;
        EXPECT_GE(psnr(got, scalar), 80.0) << k->name << " vs scalar, " << c.what << ", seed " << seed;
      }
    }
    std::sort(ps.begin(), ps.end());
    std::printf("%s: PSNR vs exact %.1f / %.1f / %.1f dB (min / median / max of 5)\n", k->name, ps[0], ps[2], ps[4]);
    EXPECT_GE(ps[2], 45.0) << k->name << ": median PSNR of 5 draws; worst " << worst_p << " dB: " << worst << ", seed "
                           << seed;
  }
}

INSTANTIATE_TEST_SUITE_P(AllModes, RaycastSimdModes,
                         ::testing::Combine(::testing::Range(0, int(std::size(kLooks))),
                                            ::testing::Values(DType::U8, DType::U16, DType::F32), ::testing::Bool()),
                         look_name);

// Sort-last brick frames (RenderParams::lattice, region, output_extremum) on the SIMD kernels:
// a random volume split into random bricks (cuts at random voxel planes, each brick holding 2
// ghost voxels beyond its owned box, as cube3.parallel.bricking), every brick rendered on the
// whole volume's lattice, and the partial images composited per pixel in the order the ray
// meets the bricks' owned boxes (convex, disjoint): over for composite, sums for x-ray, the
// brick whose extremum u* wins for MIP / MinIP (cube3.parallel.compositing).
struct Split {
  Case whole;
  std::vector<Case> bricks;          // the partial-image requests
  std::vector<Case> extrema;         // MIP / MinIP: the same with output_extremum
  std::vector<Vec3> own_lo, own_hi;  // owned world boxes, cut to the whole box (for the order)
};

// cut_axis >= 0: one cut only, through the middle of that axis (two bricks).
Split random_split(std::mt19937_64& rng, Case whole, uint64_t& id, int cut_axis = -1) {
  auto pick = [&](int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); };
  const VolumeDesc& d = whole.vol.desc;
  const int n[3] = {d.nx, d.ny, d.nz};
  // Cut planes per axis (owned boxes [lo, hi) in voxel index, the last one open), 2 to 27 bricks.
  std::vector<int> cuts[3];
  size_t count = 1;
  if (cut_axis >= 0) cuts[cut_axis] = {n[cut_axis] / 2}, count = 2;
  while (count < 2) {
    for (auto& c : cuts) c.clear();
    count = 1;
    for (int a = 0; a < 3; ++a) {
      const int m = n[a] < 2 ? 0 : pick(0, 2);
      for (int i = 0; i < m; ++i) cuts[a].push_back(pick(1, n[a] - 1));
      std::sort(cuts[a].begin(), cuts[a].end());
      cuts[a].erase(std::unique(cuts[a].begin(), cuts[a].end()), cuts[a].end());
      count *= cuts[a].size() + 1;
    }
  }
  const Vec3 box_lo = d.origin, box_hi = {d.origin.x + d.spacing.x * (d.nx - 1), d.origin.y + d.spacing.y * (d.ny - 1),
                                          d.origin.z + d.spacing.z * (d.nz - 1)};
  Split sp;
  sp.whole = whole;
  const size_t es = dtype_size(d.dtype);
  int cell[3];
  for (cell[2] = 0; cell[2] <= int(cuts[2].size()); ++cell[2])
    for (cell[1] = 0; cell[1] <= int(cuts[1].size()); ++cell[1])
      for (cell[0] = 0; cell[0] <= int(cuts[0].size()); ++cell[0]) {
        int lo[3], hi[3], hl[3], hh[3];  // owned [lo, hi), held [hl, hh]
        Case b = whole;
        RenderParams& p = b.req.params;
        p.lattice = true, p.lattice_lo = box_lo, p.lattice_hi = box_hi;
        Vec3 olo = box_lo, ohi = box_hi;
        for (int a = 0; a < 3; ++a) {
          const auto& c = cuts[a];
          lo[a] = cell[a] == 0 ? 0 : c[cell[a] - 1];
          hi[a] = cell[a] == int(c.size()) ? n[a] : c[cell[a]];
          hl[a] = std::max(0, lo[a] - 2), hh[a] = std::min(n[a] - 1, hi[a] + 2);
          p.region_lo[a] = lo[a] == 0 ? -HUGE_VAL : d.origin[a] + d.spacing[a] * lo[a];
          p.region_hi[a] = hi[a] >= n[a] ? HUGE_VAL : d.origin[a] + d.spacing[a] * hi[a];
          if (lo[a] > 0) olo[a] = p.region_lo[a];
          if (hi[a] < n[a]) ohi[a] = p.region_hi[a];
        }
        VolumeDesc& bd = b.vol.desc;
        bd.nx = hh[0] - hl[0] + 1, bd.ny = hh[1] - hl[1] + 1, bd.nz = hh[2] - hl[2] + 1;
        for (int a = 0; a < 3; ++a) bd.origin[a] = d.origin[a] + d.spacing[a] * hl[a];
        b.vol.volume_id = ++id;
        b.vol.storage = std::shared_ptr<std::byte[]>(new std::byte[bd.bytes()]);
        for (int z = 0; z < bd.nz; ++z)
          for (int y = 0; y < bd.ny; ++y)
            std::memcpy(b.vol.storage.get() + ((size_t(z) * bd.ny + y) * bd.nx) * es,
                        whole.vol.storage.get() + ((size_t(z + hl[2]) * d.ny + (y + hl[1])) * d.nx + hl[0]) * es,
                        size_t(bd.nx) * es);
        b.vol.dirty = {Box{0, bd.nx, 0, bd.ny, 0, bd.nz}};
        sp.bricks.push_back(b);
        if (p.mode == Mode::Mip || p.mode == Mode::Minip) {
          b.req.params.output_extremum = true;
          sp.extrema.push_back(b);
        }
        sp.own_lo.push_back(olo), sp.own_hi.push_back(ohi);
      }
  return sp;
}

// The whole volume as one brick (lattice set, nothing cut): the brick path's single-process image.
Case one_brick(const Case& whole) {
  Case b = whole;
  const VolumeDesc& d = whole.vol.desc;
  b.req.params.lattice = true;
  b.req.params.lattice_lo = d.origin;
  b.req.params.lattice_hi = {d.origin.x + d.spacing.x * (d.nx - 1), d.origin.y + d.spacing.y * (d.ny - 1),
                             d.origin.z + d.spacing.z * (d.nz - 1)};
  return b;
}

// The bricks' partial images (and MIP / MinIP extrema) composited as cube3.parallel does, in double.
std::vector<float> composite_bricks(const Split& sp, const std::vector<std::vector<float>>& parts,
                                    const std::vector<std::vector<float>>& ext) {
  const Mode mode = sp.whole.req.params.mode;
  CameraRays rays(sp.whole.req.camera, kW, kH);
  std::vector<float> out(size_t(kW) * kH * 4, 0.f);
  for (int r = 0; r < kH; ++r)
    for (int c = 0; c < kW; ++c) {
      const size_t px = (size_t(r) * kW + c) * 4;
      const Ray ray = rays.ray(double(r), double(c));
      // Entry into and exit from each brick's owned box: the intervals meet at most at their ends,
      // so (entry, exit) orders them (a brick owning only a face plane has entry = exit).
      std::vector<std::tuple<double, double, size_t>> order;
      for (size_t b = 0; b < parts.size(); ++b) {
        double t0, t1;
        if (!intersect_box(ray, sp.own_lo[b], sp.own_hi[b], t0, t1, 1e-6 * sp.whole.vol.desc.spacing))
          t0 = t1 = HUGE_VAL;
        order.push_back({t0, t1, b});
      }
      std::sort(order.begin(), order.end());
      double acc[4] = {0, 0, 0, 0}, best = mode == Mode::Mip ? -1 : 2;
      for (const auto& [t0, t1, b] : order) {
        const float* p = &parts[b][px];
        if (mode == Mode::Composite) {
          for (int ch = 0; ch < 4; ++ch) acc[ch] += (1 - acc[3]) * p[ch];
        } else if (mode == Mode::Xray) {
          for (int ch = 0; ch < 4; ++ch) acc[ch] += p[ch];
        } else if (ext[b][px + 3] > 0 && (mode == Mode::Mip ? ext[b][px] > best : ext[b][px] < best)) {
          best = ext[b][px];
          for (int ch = 0; ch < 4; ++ch) acc[ch] = p[ch];
        }
      }
      for (int ch = 0; ch < 4; ++ch) out[px + ch] = float(std::min(acc[ch], 1.0));
    }
  return out;
}

double max_diff(const std::vector<float>& a, const std::vector<float>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::abs(double(a[i]) - b[i]));
  return m;
}

// render_with on a fresh frame; a SIMD kernel must cover it.
Rendered render_counted(fast::TileKernel kernel, const Case& c, ThreadPool& pool, bool simd) {
  fast::Frame f;
  Rendered out = render_with(kernel, c, pool, f);
  EXPECT_TRUE(!simd || fast::simd_covers(f));
  return out;
}

class RaycastSimdBricks : public ::testing::TestWithParam<std::tuple<int, DType, bool>> {};

// Every SIMD kernel the CPU runs: the bricks' composite equals the brick path's one-brick image
// (composite, x-ray within 1e-6: double sums; MIP / MinIP exactly) and for MIP / MinIP exactly
// the whole (non-brick) frame of the same kernel (the same samples at bit-identical positions);
// it agrees with the exact caster (45 dB, median of 5) and with the scalar kernel's bricks; every
// brick's extremum u* is the scalar kernel's (the same samples in float: 80 dB).
TEST_P(RaycastSimdBricks, BricksCompositeToTheWholeFrameAndMatchTheScalarKernelAndTheExactCaster) {
  const auto [look, dtype, sparse] = GetParam();
  const Mode mode = kLooks[look].mode;
  const bool extrema = mode == Mode::Mip || mode == Mode::Minip;
  const auto kernels = runnable();
  if (kernels.empty()) GTEST_SKIP() << "no SIMD kernel runs on this CPU";
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 100000;
  for (const fast::SimdKernel* k : kernels) {
    std::vector<double> ps, pscalar;
    for (int draw = 0; draw < 5; ++draw) {
      Case c = random_case(rng, mode, kLooks[look].shade, dtype, sparse, ++id);
      if (draw == 0) {  // one draw nearly opaque: composite brick rays stop early (opacity 1 - 2^-23)
        c.req.params.tf.opacity = {{0, 0.9}, {1, 1.0}};
        c.what += " opaque";
      }
      const Split sp = random_split(rng, c, id);
      const std::string what = c.what + ", " + std::to_string(sp.bricks.size()) + " bricks, " + k->name + ", seed " +
                               std::to_string(seed);
      std::vector<std::vector<float>> parts, ext, sparts, sext;
      for (size_t b = 0; b < sp.bricks.size(); ++b) {
        parts.push_back(render_counted(k->run, sp.bricks[b], pool, true).img);
        sparts.push_back(render_counted(fast::render_tile_scalar, sp.bricks[b], pool, false).img);
        if (extrema) {
          ext.push_back(render_counted(k->run, sp.extrema[b], pool, true).img);
          sext.push_back(render_counted(fast::render_tile_scalar, sp.extrema[b], pool, false).img);
          EXPECT_GE(psnr(ext.back(), sext.back()), 80.0) << "brick " << b << " extremum vs scalar, " << what;
        }
      }
      const std::vector<float> many = composite_bricks(sp, parts, ext);
      const std::vector<float> scalar_many = composite_bricks(sp, sparts, sext);
      const Rendered one = render_counted(k->run, one_brick(c), pool, true);
      const Rendered frame = render_counted(k->run, c, pool, true);
      if (extrema) {
        EXPECT_EQ(max_diff(many, one.img), 0.0) << "bricks vs one brick, " << what;
        EXPECT_EQ(max_diff(many, frame.img), 0.0) << "bricks vs the whole frame, " << what;
      } else {
        EXPECT_LE(max_diff(many, one.img), 1e-6) << "bricks vs one brick, " << what;
        EXPECT_LE(max_diff(scalar_many, render_counted(fast::render_tile_scalar, one_brick(c), pool, false).img), 1e-6)
            << "scalar bricks vs one brick, " << what;
        EXPECT_GE(psnr(many, frame.img), 45.0) << "bricks vs the whole frame, " << what;
      }
      std::vector<float> want(size_t(kW) * kH * 4);
      Counters counters;
      render_exact(pool, c.vol, c.req, want.data(), counters);
      ps.push_back(psnr(many, want));
      pscalar.push_back(psnr(many, scalar_many));
    }
    std::sort(ps.begin(), ps.end());
    std::sort(pscalar.begin(), pscalar.end());
    std::printf("%s bricks: PSNR vs exact %.1f / %.1f / %.1f dB, vs scalar bricks %.1f / %.1f dB (min / median)\n",
                k->name, ps[0], ps[2], ps[4], pscalar[0], pscalar[2]);
    EXPECT_GE(ps[2], 45.0) << k->name << ": median PSNR of 5 draws vs the exact caster, seed " << seed;
    EXPECT_GE(pscalar[2], extrema ? 80.0 : 45.0) << k->name << ": median PSNR vs the scalar kernel, seed " << seed;
  }
}

INSTANTIATE_TEST_SUITE_P(AllModes, RaycastSimdBricks,
                         ::testing::Combine(::testing::Range(0, int(std::size(kLooks))),
                                            ::testing::Values(DType::U8, DType::U16, DType::F32), ::testing::Bool()),
                         look_name);

// Brick frames sum in double: over rays of about 350 samples (float sums of one brick and two
// differ there by 4.8e-7 to 8.9e-7, measured) two bricks composite to one brick's image within the
// rounding of their partial images to float (a pixel meets at most 2: 3 roundings of <= 2^-25).
TEST(RaycastSimdBricks, LongRaysOfTwoBricksCompositeToOneBrickWithinTheirFloatRounding) {
  const auto kernels = runnable();
  if (kernels.empty()) GTEST_SKIP() << "no SIMD kernel runs on this CPU";
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 700000;
  for (const fast::SimdKernel* k : kernels)
    for (int draw = 0; draw < 4; ++draw) {
      Case c = random_case(rng, draw % 2 ? Mode::Xray : Mode::Composite, draw == 2, DType::U16, false, ++id);
      VolumeDesc& d = c.vol.desc;  // a larger dense volume, rays of about 300-500 samples
      d.nx = d.ny = d.nz = 150, d.spacing = {1, 1, 1};
      c.vol.storage = std::shared_ptr<std::byte[]>(new std::byte[d.bytes()]);
      auto* v = reinterpret_cast<uint16_t*>(c.vol.storage.get());
      for (size_t i = 0; i < d.voxels(); ++i) v[i] = uint16_t(rng() >> 48);
      c.vol.dirty = {Box{0, d.nx, 0, d.ny, 0, d.nz}};
      c.what = std::string(mode_name(c.req.params.mode)) + " 150^3 uint16" + (draw == 2 ? " shaded" : "");
      RenderParams& p = c.req.params;
      p.sample_distance = 0.5, p.clip_planes.clear();
      p.tf.opacity = {{0, 0.0}, {0.3, 0.002}, {1, 0.01}};  // transparent: no ray stops early
      const Vec3 mid = d.origin + Vec3{74.5, 74.5, 74.5};
      c.req.camera.focal_point = mid;
      c.req.camera.position = mid + Vec3{300, 200, 150 + 50.0 * draw};
      c.req.camera.parallel_projection = draw % 2 == 0, c.req.camera.parallel_scale = 40;
      c.req.camera.view_angle = 12;
      const Split sp = random_split(rng, c, id, draw % 3);
      std::vector<std::vector<float>> parts, ext;
      for (const Case& b : sp.bricks) parts.push_back(render_counted(k->run, b, pool, true).img);
      const Rendered one = render_counted(k->run, one_brick(c), pool, true);
      std::printf("%s: %.0f samples per pixel\n", c.what.c_str(), one.samples / (kW * kH));
      EXPECT_GT(one.samples, 200.0 * kW * kH) << c.what;  // rays of 300-500 samples in most pixels
      EXPECT_LE(max_diff(composite_bricks(sp, parts, ext), one.img), 1e-7)
          << k->name << ", " << c.what << ", seed " << seed;
    }
}

// Ownership partitions the samples: with nothing to skip (opacity > 0 everywhere) and nothing
// to stop a ray early (composite at low opacity, x-ray), the bricks together take exactly the
// whole frame's samples, on every SIMD kernel the CPU runs and on the scalar kernel.
TEST(RaycastSimdBricks, TheBricksTakeExactlyTheWholeFramesSamples) {
  const auto kernels = runnable();
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 500000;
  std::vector<std::pair<fast::TileKernel, std::string>> all = {{fast::render_tile_scalar, "scalar"}};
  for (const fast::SimdKernel* k : kernels) all.push_back({k->run, k->name});
  const DType dtypes[] = {DType::U8, DType::U16, DType::F32};
  for (int draw = 0; draw < 12; ++draw) {
    const Mode mode = draw % 2 ? Mode::Xray : Mode::Composite;
    Case c = random_case(rng, mode, draw % 4 == 0, dtypes[draw % 3], draw % 3 == 1, ++id);
    c.req.params.tf.opacity = {{0, 0.001}, {0.5, 0.004}, {1, 0.002}};
    const Split sp = random_split(rng, c, id);
    for (const auto& [kernel, name] : all) {
      const bool simd = name != "scalar";
      double sum = 0;
      for (const Case& b : sp.bricks) sum += render_counted(kernel, b, pool, simd).samples;
      const Rendered frame = render_counted(kernel, c, pool, simd);
      const Rendered one = render_counted(kernel, one_brick(c), pool, simd);
      EXPECT_GT(frame.samples, 0) << c.what;
      EXPECT_EQ(sum, frame.samples) << name << ", " << c.what << ", " << sp.bricks.size() << " bricks, seed " << seed;
      EXPECT_EQ(one.samples, frame.samples) << name << ", " << c.what << ", seed " << seed;
    }
  }
}

}  // namespace
