// The device driver API [DESIGN §3]: what the host calls. Volumes are written
// and committed, a frame is rendered for a view into a caller-provided buffer,
// and counters are read back. Long calls are safe to run with the GIL released.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "cube3/engine.hpp"
#include "cube3/thread_pool.hpp"
#include "cube3/volume.hpp"

namespace cube3 {

class Device {
 public:
  // engine: "fast" or "sim"; threads: 0 means all cores.
  explicit Device(const std::string& engine = "fast", int threads = 0);
  ~Device();

  const std::string& engine_name() const { return engine_name_; }
  int threads() const { return pool_->size(); }

  // Renders one frame of the volume's current snapshot into rgba
  // (request.height * request.width * 4 floats).
  void render(const Volume& volume, const RenderRequest& request, float* rgba);
  // Counters of the last frame rendered by this device.
  Counters stats() const;
  ThreadPool& pool() { return *pool_; }

 private:
  std::string engine_name_;
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<Engine> engine_;
  mutable std::mutex mu_;  // one frame at a time per device
  Counters last_;
};

}  // namespace cube3
