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

// The image of one kernel, tile by tile as the engine renders it.
std::vector<float> render_with(fast::TileKernel kernel, const Case& c, ThreadPool& pool, fast::Frame& f) {
  Counters counters;
  fast::BrickCache cache;
  const fast::BrickGrid& bricks = cache.get(c.vol, pool, counters);
  CameraRays rays(c.req.camera, c.req.width, c.req.height);
  fast::setup_frame(f, c.vol, c.req, rays, bricks);
  std::vector<float> img(size_t(kW) * kH * 4, -1.f);
  for (int r0 = 0; r0 < kH; r0 += 16)
    for (int c0 = 0; c0 < kW; c0 += 16) kernel(f, r0, std::min(r0 + 16, kH), c0, std::min(c0 + 16, kW), img.data());
  return img;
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
    ASSERT_NE(fast::choose_simd_kernel("avx512"), nullptr);  // falls back to the next narrower
  }
#endif
  EXPECT_EQ(fast::choose_simd_kernel("no-such-isa"), nullptr);
}

// What the SIMD march renders: composite (unshaded and shaded), MIP, MinIP, x-ray.
struct Look {
  Mode mode;
  bool shade;
};
const Look kLooks[] = {
    {Mode::Composite, false}, {Mode::Composite, true}, {Mode::Mip, false}, {Mode::Minip, false}, {Mode::Xray, false}};

class RaycastSimdModes : public ::testing::TestWithParam<std::tuple<int, DType, bool>> {};

TEST_P(RaycastSimdModes, EveryKernelTheCpuRunsMatchesTheExactCaster) {
  const auto [look, dtype, sparse] = GetParam();
  const Mode mode = kLooks[look].mode;
  const auto kernels = runnable();
  if (kernels.empty()) GTEST_SKIP() << "no SIMD kernel runs on this CPU";
  ThreadPool pool(1);
  std::random_device rd;
  const uint64_t seed = (uint64_t(rd()) << 32) | rd();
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
      const std::vector<float> got = render_with(k->run, c, pool, f);
      ASSERT_TRUE(fast::simd_covers(f)) << c.what;
      const double p = psnr(got, want);
      ps.push_back(p);
      if (p < worst_p) worst_p = p, worst = c.what;
      if (mode == Mode::Mip || mode == Mode::Minip) {  // the same samples in float: equal within rounding
        fast::Frame fs;
        const std::vector<float> scalar = render_with(fast::render_tile_scalar, c, pool, fs);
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
                         [](const ::testing::TestParamInfo<RaycastSimdModes::ParamType>& info) {
                           const Look& l = kLooks[std::get<0>(info.param)];
                           return std::string(mode_name(l.mode)) + (l.shade ? "_shaded_" : "_") +
                                  dtype_name(std::get<1>(info.param)) +
                                  (std::get<2>(info.param) ? "_sparse" : "_dense");
                         });

}  // namespace
