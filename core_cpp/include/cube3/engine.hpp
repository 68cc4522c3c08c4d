// The engine interface: one frame of a volume for one view. Two engines sit
// behind the same device API [DESIGN §3]: `sim`, the faithful architectural
// simulation of Cube-3, and `fast`, the optimised CPU engine.
#pragma once

#include <atomic>
#include <memory>
#include <stdexcept>
#include <string>

#include "cube3/types.hpp"
#include "cube3/volume.hpp"

namespace cube3 {

class ThreadPool;

// Render cancellation: the host sets the token (from any thread) on an in-flight render; the
// fast engine checks it between image tiles and skips the remaining ones. Device::render
// then throws RenderCancelled (never returning a partial image) whenever the token is set
// before the render returns. Paths that do not check it (the sim engine, the exact caster
// of 2D transfer functions and of the sim engine's brick requests, meshes) run to the end
// and are cancelled at the end.
class CancelToken {
 public:
  void cancel() noexcept { flag_.store(true, std::memory_order_release); }
  bool cancelled() const noexcept { return flag_.load(std::memory_order_acquire); }

 private:
  std::atomic<bool> flag_{false};
};

class RenderCancelled : public std::runtime_error {
 public:
  RenderCancelled() : std::runtime_error("render cancelled") {}
};

struct RenderRequest {
  Camera camera;
  int width = 0, height = 0;
  RenderParams params;
  const CancelToken* cancel = nullptr;  // optional; owned by the caller, alive for the render
  bool cancelled() const { return cancel && cancel->cancelled(); }
  void validate() const;  // throws std::invalid_argument naming the bad value
};

// Largest image side the device renders.
constexpr int kMaxImageSide = 16384;

class Engine {
 public:
  virtual ~Engine() = default;
  virtual const char* name() const = 0;
  // Renders into `rgba` (height * width * 4 floats, premultiplied RGBA, row 0
  // at the top). `counters` receives what the engine counts for this frame.
  virtual void render(const VolumeData& volume, const RenderRequest& request, float* rgba, Counters& counters) = 0;
  // Whether render() takes sort-last brick requests (RenderParams::is_brick_request) itself;
  // otherwise the device sends them to the exact caster (fast/exact_caster.hpp).
  virtual bool renders_bricks() const { return false; }
};

// Factories, one per engine (src/engines/<name>_engine.cpp).
std::unique_ptr<Engine> make_sim_engine(ThreadPool& pool);
std::unique_ptr<Engine> make_fast_engine(ThreadPool& pool);

}  // namespace cube3
