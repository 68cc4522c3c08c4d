// The `sim` engine: the faithful architectural simulation of Cube-3
// (CFB -> PRP beams -> Fast Bus -> 2DSB -> TRILIN -> ABC shader -> RPC cone).
// Until its units are wired in, asking for it is a clear error.
#include <stdexcept>

#include "cube3/engine.hpp"

namespace cube3 {
namespace {

class PendingSimEngine final : public Engine {
 public:
  const char* name() const override { return "sim"; }
  void render(const VolumeData&, const RenderRequest&, float*, Counters&) override {
    throw std::runtime_error("engine 'sim' is not built yet in this version; use engine='fast'");
  }
};

}  // namespace

std::unique_ptr<Engine> make_sim_engine(ThreadPool&) { return std::make_unique<PendingSimEngine>(); }

}  // namespace cube3
