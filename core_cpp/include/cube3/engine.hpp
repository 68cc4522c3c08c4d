// The engine interface: one frame of a volume for one view. Two engines sit
// behind the same device API [DESIGN §3]: `sim`, the faithful architectural
// simulation of Cube-3, and `fast`, the optimised CPU engine.
#pragma once

#include <memory>
#include <string>

#include "cube3/types.hpp"
#include "cube3/volume.hpp"

namespace cube3 {

class ThreadPool;

struct RenderRequest {
  Camera camera;
  int width = 0, height = 0;
  RenderParams params;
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
  virtual void render(const VolumeData& volume, const RenderRequest& request, float* rgba,
                      Counters& counters) = 0;
};

// Factories, one per engine (src/engines/<name>_engine.cpp).
std::unique_ptr<Engine> make_sim_engine(ThreadPool& pool);
std::unique_ptr<Engine> make_fast_engine(ThreadPool& pool);

}  // namespace cube3
