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
#include <cstdlib>
#include <cstring>
#include <functional>
#include <limits>
#include <map>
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

// unshear (RenderParams::unshear): the volume and its box are drawn in its grid frame; the camera
// and clip planes are placed in the world frame, around the world box of its corners.
// sparse: sides of side_lo to side_hi voxels.
Case random_case(std::mt19937_64& rng, Mode mode, bool shade, DType dtype, bool sparse, uint64_t id,
                 const Mat3& unshear = Mat3{}, int side_lo = 20, int side_hi = 40) {
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  auto pick = [&](int a, int b) { return std::uniform_int_distribution<int>(a, b)(rng); };
  Case c;
  VolumeDesc& d = c.vol.desc;
  d.nx = pick(3, 23), d.ny = pick(2, 21), d.nz = pick(2, 19), d.dtype = dtype;
  if (sparse) d.nx = pick(side_lo, side_hi), d.ny = pick(side_lo, side_hi), d.nz = pick(side_lo, side_hi);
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
  Vec3 mid = 0.5 * (lo + hi);
  double diag = std::sqrt((hi.x - lo.x) * (hi.x - lo.x) + (hi.y - lo.y) * (hi.y - lo.y) +
                          (hi.z - lo.z) * (hi.z - lo.z));
  p.unshear = unshear;
  if (!unshear.is_identity()) {  // world point w = unshear^-1 g
    const Mat3 to_world = unshear.inverse();
    Vec3 wlo{HUGE_VAL, HUGE_VAL, HUGE_VAL}, whi{-HUGE_VAL, -HUGE_VAL, -HUGE_VAL};
    for (int i = 0; i < 8; ++i) {
      const Vec3 w = to_world * Vec3{i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z};
      for (int a = 0; a < 3; ++a) wlo[a] = std::min(wlo[a], w[a]), whi[a] = std::max(whi[a], w[a]);
    }
    mid = to_world * mid, diag = norm(whi - wlo);
  }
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
  std::snprintf(buf, sizeof buf, "mode %s dtype %s %dx%dx%d%s%s%s%s%s", mode_name(mode), dtype_name(dtype), d.nx, d.ny,
                d.nz, sparse ? " sparse" : "", p.shading.enabled ? " shaded" : "",
                cam.parallel_projection ? " parallel" : " perspective", p.clip_planes.empty() ? "" : " clipped",
                unshear.is_identity() ? "" : " sheared");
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
// Every mode: the SIMD march's looks (the first five, as kLooks), then the scalar kernel's alone.
const Look kAllLooks[] = {{Mode::Composite, false},   {Mode::Composite, true},  {Mode::Mip, false},
                          {Mode::Minip, false},       {Mode::Xray, false},      {Mode::DepthCue, false},
                          {Mode::FirstOpaque, false}, {Mode::FirstOpaque, true}};
bool simd_mode(Mode m) { return m != Mode::DepthCue && m != Mode::FirstOpaque; }

// A kernel's image of a frame, with its sample count.
struct Rendered {
  std::vector<float> img;
  double samples = 0;
};

// The image of one kernel, tile by tile as the engine renders it.
// force_sheared: the frame takes the sheared path (Frame::sheared) whatever its unshear.
Rendered render_with(fast::TileKernel kernel, const Case& c, ThreadPool& pool, fast::Frame& f,
                     bool force_sheared = false) {
  Counters counters;
  fast::BrickCache cache;
  const fast::BrickGrid& bricks = cache.get(c.vol, pool, counters);
  CameraRays rays(c.req.camera, c.req.width, c.req.height);
  fast::setup_frame(f, c.vol, c.req, rays, bricks, &pool);
  if (force_sheared) f.sheared = true;
  Rendered out;
  out.img.assign(size_t(kW) * kH * 4, -1.f);
  for (int r0 = 0; r0 < kH; r0 += 16)
    for (int c0 = 0; c0 < kW; c0 += 16)
      out.samples += kernel(f, r0, std::min(r0 + 16, kH), c0, std::min(c0 + 16, kW), out.img.data());
  return out;
}

// Sets an environment variable for a scope, then restores it.
struct ScopedEnv {
  std::string name, old;
  bool had;
  ScopedEnv(const char* n, const char* value) : name(n) {
    const char* o = std::getenv(n);
    had = o != nullptr, old = o ? o : "";
    setenv(n, value, 1);
  }
  void set(const char* value) const { setenv(name.c_str(), value, 1); }
  ~ScopedEnv() {
    if (had) setenv(name.c_str(), old.c_str(), 1);
    else unsetenv(name.c_str());
  }
};

uint64_t fresh_seed() {
  std::random_device rd;
  return (uint64_t(rd()) << 32) | rd();
}

// Test names of the (look, dtype, sparse) parameters.
std::string look_name(const ::testing::TestParamInfo<std::tuple<int, DType, bool>>& info) {
  const Look& l = kAllLooks[std::get<0>(info.param)];  // kLooks' indices are the same looks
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
  std::vector<Vec3> own_lo, own_hi;  // owned boxes (grid frame), cut to the whole box (for the order)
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
      Ray ray = rays.ray(double(r), double(c));
      const Mat3& U = sp.whole.req.params.unshear;  // owned boxes are in the grid frame
      if (!U.is_identity()) ray = {U * ray.origin, U * ray.dir};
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

Mat3 random_unshear(std::mt19937_64& rng);

class RaycastSimdBricks : public ::testing::TestWithParam<std::tuple<int, DType, bool>> {};

// Every SIMD kernel the CPU runs: the bricks' composite equals the brick path's one-brick image
// (composite, x-ray within 1e-6: double sums; MIP / MinIP exactly) and for MIP / MinIP exactly
// the whole (non-brick) frame of the same kernel (the same samples at bit-identical positions);
// it agrees with the exact caster (45 dB, median of 5) and with the scalar kernel's bricks; every
// brick's extremum u* is the scalar kernel's (the same samples in float: 80 dB). sheared: every
// draw with a random unshear (RenderParams::unshear; bricks, lattice and regions in the grid frame).
void check_bricks(int look, DType dtype, bool sparse, bool sheared) {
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
      Case c = random_case(rng, mode, kLooks[look].shade, dtype, sparse, ++id, sheared ? random_unshear(rng) : Mat3{});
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

TEST_P(RaycastSimdBricks, BricksCompositeToTheWholeFrameAndMatchTheScalarKernelAndTheExactCaster) {
  const auto [look, dtype, sparse] = GetParam();
  check_bricks(look, dtype, sparse, false);
}

TEST_P(RaycastSimdBricks, ShearedBricksCompositeToTheWholeFrameAndMatchTheScalarKernelAndTheExactCaster) {
  const auto [look, dtype, sparse] = GetParam();
  check_bricks(look, dtype, sparse, true);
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
// whole frame's samples, on every SIMD kernel the CPU runs and on the scalar kernel, also in
// sheared volumes.
TEST(RaycastSimdBricks, TheBricksTakeExactlyTheWholeFramesSamples) {
  const auto kernels = runnable();
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 500000;
  std::vector<std::pair<fast::TileKernel, std::string>> all = {{fast::render_tile_scalar, "scalar"}};
  for (const fast::SimdKernel* k : kernels) all.push_back({k->run, k->name});
  const DType dtypes[] = {DType::U8, DType::U16, DType::F32};
  const ScopedEnv exact("CUBE3_FAST_ADAPTIVE", "off");  // whole frames sample every k, as bricks do
  for (int draw = 0; draw < 24; ++draw) {               // the second 12 sheared (RenderParams::unshear)
    const Mode mode = draw % 2 ? Mode::Xray : Mode::Composite;
    Case c = random_case(rng, mode, draw % 4 == 0, dtypes[draw % 3], draw % 3 == 1, ++id,
                         draw >= 12 ? random_unshear(rng) : Mat3{});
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

// ---- Sheared volumes (RenderParams::unshear): rays, gradients and clip planes mapped into the grid frame.

Mat3 mul(const Mat3& a, const Mat3& b) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      r.m[3 * i + j] = a.m[3 * i] * b.m[j] + a.m[3 * i + 1] * b.m[3 + j] + a.m[3 * i + 2] * b.m[6 + j];
  return r;
}

// A uniformly random rotation (from a unit quaternion).
Mat3 random_rotation(std::mt19937_64& rng) {
  std::normal_distribution<double> n01;
  double q[4], s = 0;
  for (double& x : q) x = n01(rng), s += x * x;
  s = 1 / std::sqrt(s);
  const double w = q[0] * s, x = q[1] * s, y = q[2] * s, z = q[3] * s;
  Mat3 r;
  r.m = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
         2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
         2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
  return r;
}

// A unit upper-triangular shear (off-diagonals in [-0.4, 0.4]), times a random rotation half the time.
Mat3 random_unshear(std::mt19937_64& rng) {
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  Mat3 s;
  s.m[1] = uni(-0.4, 0.4), s.m[2] = uni(-0.4, 0.4), s.m[5] = uni(-0.4, 0.4);
  return uni(0, 1) < 0.5 ? s : mul(s, random_rotation(rng));
}

// The kernels that render a look: the scalar kernel, and every SIMD kernel the CPU runs where
// the march covers the mode.
std::vector<std::pair<fast::TileKernel, std::string>> kernels_for(Mode mode) {
  std::vector<std::pair<fast::TileKernel, std::string>> all = {{fast::render_tile_scalar, "scalar"}};
  if (simd_mode(mode))
    for (const fast::SimdKernel* k : runnable()) all.push_back({k->run, k->name});
  return all;
}

std::vector<float> render_exact_image(const Case& c, ThreadPool& pool) {
  std::vector<float> img(size_t(kW) * kH * 4);
  Counters counters;
  render_exact(pool, c.vol, c.req, img.data(), counters);
  return img;
}

class RaycastSheared : public ::testing::TestWithParam<std::tuple<int, DType, bool>> {};

// A random unshear (shear, half the time times a rotation), volume and camera: every kernel
// (scalar; each SIMD kernel the CPU runs, in the modes it covers) against the exact caster, with
// the unsheared tests' bound (45 dB, median of 5 draws); MIP / MinIP SIMD against scalar at 80 dB.
TEST_P(RaycastSheared, EveryKernelMatchesTheExactCaster) {
  const auto [look, dtype, sparse] = GetParam();
  const Look l = kAllLooks[look];
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 2000000;
  for (const auto& [kernel, name] : kernels_for(l.mode)) {
    const bool simd = name != "scalar";
    std::vector<double> ps;
    std::string worst;
    double worst_p = std::numeric_limits<double>::infinity();
    for (int draw = 0; draw < 5; ++draw) {
      Case c = random_case(rng, l.mode, l.shade, dtype, sparse, ++id, random_unshear(rng));
      const std::vector<float> want = render_exact_image(c, pool);
      fast::Frame f;
      const std::vector<float> got = render_with(kernel, c, pool, f).img;
      ASSERT_TRUE(f.sheared) << c.what;
      if (simd) {
        ASSERT_TRUE(fast::simd_covers(f)) << c.what;
      }
      const double p = psnr(got, want);
      ps.push_back(p);
      if (p < worst_p) worst_p = p, worst = c.what;
      if (simd && (l.mode == Mode::Mip || l.mode == Mode::Minip)) {
        fast::Frame fs;
        EXPECT_GE(psnr(got, render_with(fast::render_tile_scalar, c, pool, fs).img), 80.0)
            << name << " vs scalar, " << c.what << ", seed " << seed;
      }
    }
    std::sort(ps.begin(), ps.end());
    std::printf("%s sheared: PSNR vs exact %.1f / %.1f / %.1f dB (min / median / max of 5)\n", name.c_str(), ps[0],
                ps[2], ps[4]);
    EXPECT_GE(ps[2], 45.0) << name << ": median PSNR of 5 draws; worst " << worst_p << " dB: " << worst << ", seed "
                           << seed;
  }
}

INSTANTIATE_TEST_SUITE_P(AllModes, RaycastSheared,
                         ::testing::Combine(::testing::Range(0, int(std::size(kAllLooks))),
                                            ::testing::Values(DType::U8, DType::U16, DType::F32), ::testing::Bool()),
                         look_name);

// A pair of requests that must render the same image: `a` sheared, `b` the same picture without.
struct Pair {
  Case a, b;
};

// Renders both of a pair on every kernel and on the exact caster; the kernels' images must agree
// within `kernel_db` (median of the draws' PSNR; a grazing silhouette ray may gain or lose a
// sample by rounding, as against the exact caster), the exact caster's within `exact_db`.
void check_pairs(const char* what,
                 const std::function<Pair(std::mt19937_64&, const Look&, DType, bool, uint64_t)>& make,
                 double kernel_db, double exact_db) {
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 3000000;
  const DType dtypes[] = {DType::U8, DType::U16, DType::F32};
  for (int look = 0; look < int(std::size(kAllLooks)); ++look) {
    const Look& l = kAllLooks[look];
    std::map<std::string, std::vector<double>> ps;
    for (int draw = 0; draw < 5; ++draw) {
      const Pair pr = make(rng, l, dtypes[(look + draw) % 3], draw % 2 == 1, ++id);
      for (const auto& [kernel, name] : kernels_for(l.mode)) {
        fast::Frame fa, fb;
        const std::vector<float> ia = render_with(kernel, pr.a, pool, fa).img,
                                 ib = render_with(kernel, pr.b, pool, fb).img;
        EXPECT_TRUE(fa.sheared && !fb.sheared);
        ps[name].push_back(psnr(ia, ib));
      }
      ps["exact"].push_back(psnr(render_exact_image(pr.a, pool), render_exact_image(pr.b, pool)));
    }
    for (const auto& [name, v] : ps) {
      const double bound = name == "exact" ? exact_db : kernel_db;
      std::vector<double> s = v;
      std::sort(s.begin(), s.end());
      std::printf("%s, %s%s, %s: PSNR %.1f / %.1f dB (min / median of 5)\n", what, mode_name(l.mode),
                  l.shade ? " shaded" : "", name.c_str(), s[0], s[2]);
      EXPECT_GE(s[2], bound) << what << ", " << mode_name(l.mode) << (l.shade ? " shaded" : "") << ", " << name
                             << ", seed " << seed;
    }
  }
}

// Independent of the mapping's formulas: unshear = diag(1/a, 1/b, 1/c) with grid-frame origin o and
// spacing s is the axis-aligned volume with origin diag(a, b, c) o and spacing (a s_x, b s_y, c s_z),
// seen by the same camera (with the same clip planes and sample distance).
TEST(RaycastSheared, AScaleUnshearIsTheVolumeWithScaledOriginAndSpacing) {
  check_pairs(
      "scale",
      [](std::mt19937_64& rng, const Look& l, DType dtype, bool sparse, uint64_t id) {
        auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
        Pair pr;
        pr.b = random_case(rng, l.mode, l.shade, dtype, sparse, id);  // world = grid: the axis-aligned volume
        const double k[3] = {uni(0.5, 2), uni(0.5, 2), uni(0.5, 2)};
        pr.a = pr.b;
        VolumeDesc& d = pr.a.vol.desc;
        for (int a = 0; a < 3; ++a)
          d.origin[a] = pr.b.vol.desc.origin[a] / k[a], d.spacing[a] = pr.b.vol.desc.spacing[a] / k[a];
        pr.a.req.params.unshear.m = {1 / k[0], 0, 0, 0, 1 / k[1], 0, 0, 0, 1 / k[2]};
        return pr;
      },
      60.0, 90.0);
}

// Independent of the mapping's formulas: unshear = a rotation R is the unrotated volume seen by the
// camera (position, focal point, view-up) and clip planes (origin, normal) multiplied by R.
TEST(RaycastSheared, ARotationUnshearIsTheRotatedCamera) {
  check_pairs(
      "rotation",
      [](std::mt19937_64& rng, const Look& l, DType dtype, bool sparse, uint64_t id) {
        const Mat3 R = random_rotation(rng);
        Pair pr;
        // Drawn in the world frame of `a` (camera around the rotated volume), `b` rotated back by R.
        pr.a = random_case(rng, l.mode, l.shade, dtype, sparse, id, R);
        pr.b = pr.a;
        pr.b.req.params.unshear = Mat3{};
        Camera& cam = pr.b.req.camera;
        cam.position = R * cam.position, cam.focal_point = R * cam.focal_point, cam.view_up = R * cam.view_up;
        for (auto& cp : pr.b.req.params.clip_planes) cp.origin = R * cp.origin, cp.normal = R * cp.normal;
        return pr;
      },
      60.0, 90.0);
}

// The identity is not mapped at all, and maps to itself: a near-identity unshear (I plus entries of
// about 1e-7) renders nearly the unsheared image on every kernel and the exact caster, and the
// sheared path forced on with unshear = I renders it bit for bit (the arithmetic reduces to the
// unsheared one exactly).
TEST(RaycastSheared, NearIdentityIsNearlyTheUnshearedImageAndIdentityExactlyIt) {
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 4000000;
  const DType dtypes[] = {DType::U8, DType::U16, DType::F32};
  for (int look = 0; look < int(std::size(kAllLooks)); ++look)
    for (int draw = 0; draw < 3; ++draw) {
      const Look& l = kAllLooks[look];
      const Case c = random_case(rng, l.mode, l.shade, dtypes[(look + draw) % 3], draw == 1, ++id);
      Case near = c;
      for (double& v : near.req.params.unshear.m) v += std::uniform_real_distribution<double>(-1e-7, 1e-7)(rng);
      ASSERT_FALSE(near.req.params.unshear.is_identity());
      const std::string what = c.what + ", seed " + std::to_string(seed);
      for (const auto& [kernel, name] : kernels_for(l.mode)) {
        fast::Frame f, fn, ff;
        const std::vector<float> img = render_with(kernel, c, pool, f).img;
        EXPECT_FALSE(f.sheared);
        EXPECT_TRUE(render_with(kernel, c, pool, ff, true).img == img) << name << ", forced sheared, " << what;
        const std::vector<float> ni = render_with(kernel, near, pool, fn).img;
        EXPECT_TRUE(fn.sheared);
        EXPECT_GE(psnr(ni, img), 60.0) << name << ", near identity, " << what;
      }
      EXPECT_GE(psnr(render_exact_image(near, pool), render_exact_image(c, pool)), 60.0) << "exact, " << what;
    }
}

// Adaptive step (Frame::smooth, CUBE3_FAST_ADAPTIVE): every SIMD kernel the CPU runs with the
// switch on and off against the exact caster on fresh random volumes of three kinds: smooth (a
// low-frequency field, with a transfer function nearly constant over part of its range), labels
// (constant regions: quadrants and a sphere) and white noise. Both must keep the bound (45 dB, median
// of 5 draws); on the label volumes, and the smooth ones unshaded, `on` takes fewer samples than
// `off`; on white noise (no brick qualifies) and shaded smooth volumes (shading takes only bricks
// of one value in one-value neighbourhoods) `on` is `off` bit for bit with the same samples.
enum class Kind { Smooth, Labels, Noise };

// Refills c's volume with v(x, y, z) in [0, 1] (random_case's mapping per dtype).
void refill(Case& c, const std::function<double(int, int, int)>& v) {
  const VolumeDesc& d = c.vol.desc;
  const double top = d.dtype == DType::U8 ? 255 : d.dtype == DType::U16 ? 65535 : 1;
  for (int z = 0; z < d.nz; ++z)
    for (int y = 0; y < d.ny; ++y)
      for (int x = 0; x < d.nx; ++x) {
        const size_t i = (size_t(z) * d.ny + y) * d.nx + x;
        const double w = v(x, y, z);
        if (d.dtype == DType::U8) reinterpret_cast<uint8_t*>(c.vol.storage.get())[i] = uint8_t(std::lround(w * top));
        if (d.dtype == DType::U16) reinterpret_cast<uint16_t*>(c.vol.storage.get())[i] = uint16_t(std::lround(w * top));
        if (d.dtype == DType::F32) reinterpret_cast<float*>(c.vol.storage.get())[i] = float(w * 3 - 1);
      }
}

Case adaptive_case(std::mt19937_64& rng, Kind kind, bool shade, DType dtype, uint64_t id) {
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  Case c = random_case(rng, Mode::Composite, shade, dtype, kind != Kind::Noise, id, Mat3{}, 40, 64);
  const VolumeDesc& d = c.vol.desc;
  if (kind == Kind::Smooth) {
    const double f[3] = {uni(0.03, 0.1), uni(0.03, 0.1), uni(0.03, 0.1)}, ph = uni(0, 6);
    refill(c, [&](int x, int y, int z) {
      return 0.5 + 0.25 * std::sin(f[0] * x + ph) * std::cos(f[1] * y) + 0.2 * std::sin(f[2] * z + f[0] * y);
    });
    // Opacity and colour nearly constant above a random u (smooth bricks), a ramp below.
    auto& tf = c.req.params.tf;
    const double u1 = uni(0.25, 0.45), a = uni(0.05, 0.5);
    tf.opacity = {{0, 0}, {u1 - 0.2, 0.5 * a}, {u1, a}, {1, a * 1.0005}};
    tf.color = {{0, uni(0, 1), uni(0, 1), uni(0, 1)}, {u1, 0.2, 0.6, 0.9}, {1, 0.2, 0.6, 0.9}};
    c.what += " smooth";
  } else if (kind == Kind::Labels) {
    const double cx = uni(0.2, 0.8) * d.nx, cy = uni(0.2, 0.8) * d.ny, cz = uni(0.2, 0.8) * d.nz, r = uni(4, 12);
    double lv[5];
    for (double& l : lv) l = std::round(uni(0, 1) * 16) / 16;
    refill(c, [&](int x, int y, int z) {
      if (std::hypot(x - cx, y - cy, z - cz) < r) return lv[4];
      return lv[(x >= cx) + 2 * (z >= cz)];
    });
    c.what += " labels";
  } else {
    c.what += " noise";
  }
  return c;
}

// Case c by kernel k with CUBE3_FAST_ADAPTIVE (env) first `a` (frame fa), then `off` (frame foff).
std::pair<Rendered, Rendered> render_and_off(const fast::SimdKernel* k, const Case& c, ThreadPool& pool,
                                             const ScopedEnv& env, const char* a, fast::Frame& fa, fast::Frame& foff) {
  env.set(a);
  Rendered first = render_with(k->run, c, pool, fa);
  env.set("off");
  return {std::move(first), render_with(k->run, c, pool, foff)};
}

class RaycastAdaptive : public ::testing::TestWithParam<std::tuple<int, bool, DType>> {};

TEST_P(RaycastAdaptive, OnAndOffMatchTheExactCasterOnTakesFewerSamplesAndOffIsUnchangedWhereNothingQualifies) {
  const auto [kind_i, shade, dtype] = GetParam();
  const Kind kind = Kind(kind_i);
  const auto kernels = runnable();
  if (kernels.empty()) GTEST_SKIP() << "no SIMD kernel runs on this CPU";
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  static uint64_t id = 5000000;
  const ScopedEnv env("CUBE3_FAST_ADAPTIVE", "on");
  const bool fewer = kind == Kind::Labels || (kind == Kind::Smooth && !shade);
  for (const fast::SimdKernel* k : kernels) {
    std::vector<double> p_on, p_off;
    double s_on = 0, s_off = 0;
    for (int draw = 0; draw < 5; ++draw) {
      const Case c = adaptive_case(rng, kind, shade, dtype, ++id);
      const std::string what = c.what + ", " + k->name + ", seed " + std::to_string(seed);
      const std::vector<float> want = render_exact_image(c, pool);
      fast::Frame fon, foff;
      const auto [on, off] = render_and_off(k, c, pool, env, "on", fon, foff);
      ASSERT_TRUE(fast::simd_covers(fon)) << what;
      EXPECT_TRUE(!fon.smooth.empty() && !foff.adaptive && !foff.double_all && foff.smooth.empty()) << what;
      EXPECT_EQ(fon.adaptive || fon.double_all, fon.any_smooth) << what;
      p_on.push_back(psnr(on.img, want)), p_off.push_back(psnr(off.img, want));
      s_on += on.samples, s_off += off.samples;
      if (!fewer || !fon.any_smooth) {  // no lane takes a double step: the same march
        EXPECT_TRUE(on.img == off.img) << what;
        EXPECT_EQ(on.samples, off.samples) << what;
      }
      if (kind == Kind::Noise) {
        EXPECT_FALSE(fon.any_smooth) << what;
      }
    }
    std::sort(p_on.begin(), p_on.end());
    std::sort(p_off.begin(), p_off.end());
    std::printf("%s: PSNR vs exact on %.1f / %.1f, off %.1f / %.1f dB (min / median of 5), samples on/off %.3f\n",
                k->name, p_on[0], p_on[2], p_off[0], p_off[2], s_on / s_off);
    EXPECT_GE(p_on[2], 45.0) << k->name << " on: median PSNR of 5 draws, seed " << seed;
    EXPECT_GE(p_off[2], 45.0) << k->name << " off: median PSNR of 5 draws, seed " << seed;
    if (!fewer) {
      EXPECT_EQ(s_on, s_off) << k->name << ", seed " << seed;
    } else {
      EXPECT_LT(s_on, s_off) << k->name << ": on takes fewer samples, seed " << seed;
    }
  }
}

// The whole-frame double step (Frame::double_all, CUBE3_FAST_ADAPTIVE = auto, the default): a
// gently varying volume (a few radians over the volume, as a simulation's field or the bench's
// dense volume) under a transfer function linear in u, where every brick qualifies. Every SIMD
// kernel the CPU runs takes double steps in every lane (about half the samples) and keeps the
// bound against the exact caster (45 dB, median of 5 fresh draws); with a clip plane the lanes
// decide one by one (Frame::adaptive) and keep it too; `off` is the single-step march.
class RaycastDoubleStep : public ::testing::TestWithParam<DType> {};

TEST_P(RaycastDoubleStep, AGentleVolumeTakesHalfTheSamplesWithinTheBound) {
  const DType dtype = GetParam();
  const auto kernels = runnable();
  if (kernels.empty()) GTEST_SKIP() << "no SIMD kernel runs on this CPU";
  ThreadPool pool(1);
  const uint64_t seed = fresh_seed();
  std::mt19937_64 rng(seed);
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  static uint64_t id = 5500000;
  const ScopedEnv env("CUBE3_FAST_ADAPTIVE", "auto");
  for (const fast::SimdKernel* k : kernels) {
    std::vector<double> p_auto, p_off;
    double s_auto = 0, s_off = 0;
    for (int draw = 0; draw < 5; ++draw) {
      Case c = random_case(rng, Mode::Composite, false, dtype, true, ++id, Mat3{}, 40, 64);
      const double w[3] = {uni(0.01, 0.03), uni(0.01, 0.03), uni(0.01, 0.03)}, ph = uni(0, 6);
      refill(c, [&](int x, int y, int z) {
        return 0.5 + 0.2 * std::sin(w[0] * x + ph) * std::cos(w[1] * y) + 0.15 * std::sin(w[2] * z + w[0] * y);
      });
      auto& tf = c.req.params.tf;
      const double r = uni(0.2, 0.6), g = uni(0.2, 0.6), b = uni(0.2, 0.6), dc = uni(-0.3, 0.3);
      tf.color = {{0, r, g, b}, {1, r + dc, g - dc, b + dc / 2}};
      tf.opacity = {{0, uni(0.02, 0.05)}, {1, uni(0.06, 0.12)}};
      const bool clipped = !c.req.params.clip_planes.empty();
      const std::string what = c.what + " gentle, " + k->name + ", seed " + std::to_string(seed);
      const std::vector<float> want = render_exact_image(c, pool);
      fast::Frame fa, foff;
      const auto [on, off] = render_and_off(k, c, pool, env, "auto", fa, foff);
      EXPECT_TRUE(fa.all_smooth) << what;
      EXPECT_EQ(fa.double_all, !clipped) << what;
      EXPECT_EQ(fa.adaptive, clipped) << what;
      EXPECT_FALSE(foff.double_all || foff.adaptive) << what;
      p_auto.push_back(psnr(on.img, want)), p_off.push_back(psnr(off.img, want));
      s_auto += on.samples, s_off += off.samples;
    }
    std::sort(p_auto.begin(), p_auto.end());
    std::sort(p_off.begin(), p_off.end());
    std::printf("%s: PSNR vs exact auto %.1f / %.1f, off %.1f / %.1f dB (min / median of 5), samples auto/off %.3f\n",
                k->name, p_auto[0], p_auto[2], p_off[0], p_off[2], s_auto / s_off);
    EXPECT_GE(p_auto[2], 45.0) << k->name << " auto: median PSNR of 5 draws, seed " << seed;
    EXPECT_GE(p_off[2], 45.0) << k->name << " off: median PSNR of 5 draws, seed " << seed;
    EXPECT_LT(s_auto, 0.65 * s_off) << k->name << ": about half the samples, seed " << seed;
    EXPECT_GT(s_auto, 0.45 * s_off) << k->name << ": about half the samples, seed " << seed;
  }
}

// (uint8 is left out: its 1/255 steps bend a gentle field by about a step per voxel, which the
// estimate counts; such bricks take single steps, tested by RaycastAdaptive.)
INSTANTIATE_TEST_SUITE_P(Dtypes, RaycastDoubleStep, ::testing::Values(DType::U16, DType::F32),
                         [](const auto& info) { return std::string(dtype_name(info.param)); });

TEST(RaycastAdaptive, ABadSwitchValueIsRejected) {
  ThreadPool pool(1);
  std::mt19937_64 rng(fresh_seed());
  const Case c = random_case(rng, Mode::Composite, false, DType::U16, false, 5900000);
  const ScopedEnv env("CUBE3_FAST_ADAPTIVE", "maybe");
  fast::Frame f;
  EXPECT_THROW(render_with(fast::render_tile_scalar, c, pool, f), std::invalid_argument);
}

std::string adaptive_name(const ::testing::TestParamInfo<std::tuple<int, bool, DType>>& info) {
  static const char* const kinds[] = {"smooth", "labels", "noise"};
  return std::string(kinds[std::get<0>(info.param)]) + (std::get<1>(info.param) ? "_shaded_" : "_") +
         dtype_name(std::get<2>(info.param));
}

INSTANTIATE_TEST_SUITE_P(Kinds, RaycastAdaptive,
                         ::testing::Combine(::testing::Range(0, 3), ::testing::Bool(),
                                            ::testing::Values(DType::U8, DType::U16, DType::F32)),
                         adaptive_name);

}  // namespace
