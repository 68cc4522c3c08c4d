// The `sim` engine: the faithful architectural simulation of Cube-3
// (CFB -> PRP beams -> Fast Bus -> 2DSB -> TRILIN -> ABC shader -> RPC cone -> 2D warp),
// with a 16-bit data path and counted transfers. See pipeline/frame.hpp.
#include <memory>
#include <mutex>

#include "cube3/engine.hpp"
#include "pipeline/frame.hpp"
#include "volume/cfb.hpp"

namespace cube3 {
namespace {

class SimEngine final : public Engine {
 public:
  explicit SimEngine(ThreadPool& pool) : pool_(pool) {}
  const char* name() const override { return "sim"; }
  void render(const VolumeData& vol, const RenderRequest& req, float* rgba, Counters& counters) override {
    // The CFB is loaded once per committed volume state (the host's volume download). A
    // state is (volume_id, version): versions count per volume, and a new volume's memory
    // may sit where a freed one's was, so neither the version nor the address alone names it.
    if (!cfb_ || volume_id_ != vol.volume_id || version_ != vol.version || storage_ != vol.storage.get()) {
      cfb_ = std::make_unique<sim::CFB>(vol, 16);
      volume_id_ = vol.volume_id;
      version_ = vol.version;
      storage_ = vol.storage.get();
    }
    sim::render_frame(*cfb_, vol.desc, req, rgba, counters, &pool_);
    counters["cfb_modules"] = double(cfb_->modules());
  }

 private:
  ThreadPool& pool_;  // the PRP spans of a frame run on the device's threads
  std::unique_ptr<sim::CFB> cfb_;
  uint64_t volume_id_ = 0, version_ = 0;
  const void* storage_ = nullptr;
};

}  // namespace

std::unique_ptr<Engine> make_sim_engine(ThreadPool& pool) { return std::make_unique<SimEngine>(pool); }

}  // namespace cube3
