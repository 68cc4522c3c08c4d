// The `fast` engine (issue 4): an optimised CPU ray caster behind the device API.
//
// Per frame: the view-independent min-max brick grid comes from a per-volume cache
// (rebuilt only where a 4D update dirtied it, fast/brick_grid.hpp); the transfer
// function is turned into LUTs and a per-brick skip table (fast/frame.hpp); then both
// cores cast the rays of 16 x 16 image tiles (dynamic scheduling, so cheap empty tiles
// do not unbalance the threads). Each ray samples at t0 + k dt exactly as
// docs/conventions.md, in float, with early termination and empty-space skipping.
// 2D transfer functions go to the exact double-precision caster. Sort-last brick requests
// (RenderParams::lattice, region, output_extremum) take the same kernels (the SIMD march in
// the modes it covers, else the scalar kernel), which place their samples on the whole
// volume's lattice (fast/frame.hpp, Frame::bounded).
#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "cube3/camera.hpp"
#include "cube3/engine.hpp"
#include "cube3/thread_pool.hpp"
#include "fast/brick_grid.hpp"
#include "fast/exact_caster.hpp"
#include "fast/frame.hpp"
#include "fast/simd_kernels.hpp"

namespace cube3 {
namespace {

constexpr int kTile = 16;  // 256 rays: the SIMD kernels' ray queue (Packet::kMaxRays)

// Which kernel renders: CUBE3_FAST_KERNEL = auto (default: the widest SIMD kernel the CPU
// and the frame allow), avx512, avx2, neon (fast/simd_kernels.hpp) or scalar (the
// portable kernel; tests run each). A SIMD kernel the CPU does not have falls back to the next
// narrower one the build has, and to the scalar kernel where there is none or the frame is not
// covered.
const char* const kKernelNames[] = {"avx512", "avx2", "neon"};
const fast::SimdKernel* kernel_choice() {  // nullptr: the scalar kernel
  const char* e = std::getenv("CUBE3_FAST_KERNEL");
  if (!e || !*e || !std::strcmp(e, "auto")) return fast::choose_simd_kernel(nullptr);
  if (!std::strcmp(e, "scalar")) return nullptr;
  for (const char* name : kKernelNames)
    if (!std::strcmp(e, name)) return fast::choose_simd_kernel(name);
  throw std::invalid_argument(std::string("CUBE3_FAST_KERNEL = '") + e +
                              "' (expected auto, avx512, avx2, neon or scalar)");
}

class FastEngine final : public Engine {
 public:
  explicit FastEngine(ThreadPool& pool) : pool_(pool) {}
  const char* name() const override { return "fast"; }
  bool renders_bricks() const override { return true; }  // every kernel (Frame::bounded)

  void render(const VolumeData& vol, const RenderRequest& req, float* rgba, Counters& counters) override {
    if (!req.params.tf.table2d.empty()) {
      render_exact(pool_, vol, req, rgba, counters);
      counters["exact_path"] = 1;
      return;
    }
    const fast::BrickGrid& bricks = cache_.get(vol, pool_, counters);
    CameraRays rays(req.camera, req.width, req.height);
    fast::setup_frame(frame_, vol, req, rays, bricks, &pool_);
    const fast::SimdKernel* choice = kernel_choice();
    const fast::SimdKernel* simd = fast::simd_covers(frame_) ? choice : nullptr;
    const fast::TileKernel kernel = simd ? simd->run : fast::render_tile_scalar;
    const int tw = (req.width + kTile - 1) / kTile, th = (req.height + kTile - 1) / kTile;
    std::vector<double> samples(size_t(tw) * th, 0.0);
    std::atomic<size_t> tiles_done{0};
    pool_.parallel_for(samples.size(), 1, [&](size_t a, size_t b, int) {
      for (size_t t = a; t < b; ++t) {
        if (req.cancelled()) return;  // cancellation: skip the remaining tiles (Device throws)
        tiles_done.fetch_add(1, std::memory_order_relaxed);
        const int r0 = int(t / tw) * kTile, c0 = int(t % tw) * kTile;
        samples[t] = kernel(frame_, r0, std::min(r0 + kTile, req.height), c0, std::min(c0 + kTile, req.width), rgba);
      }
    });
    double total = 0;
    for (double s : samples) total += s;
    counters["samples"] = total;
    counters["tiles"] = double(samples.size());
    counters["tiles_rendered"] = double(tiles_done.load());
    counters["rays"] = double(req.width) * req.height;
    counters["bricks"] = double(bricks.size());
    counters["simd_lanes"] = simd ? simd->lanes() : 1;
    if (frame_.bounded) counters["brick_path"] = 1;
    // Memory the engine holds beyond the volume: brick grids and this frame's tables.
    counters["engine_bytes"] = double(cache_.bytes() + frame_.bytes());
  }

 private:
  ThreadPool& pool_;
  fast::BrickCache cache_;
  fast::Frame frame_;  // reused between frames to keep its tables' memory
};

}  // namespace

std::unique_ptr<Engine> make_fast_engine(ThreadPool& pool) { return std::make_unique<FastEngine>(pool); }

}  // namespace cube3
