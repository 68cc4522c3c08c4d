// The device driver (cube3/device.hpp): engine selection and frame dispatch.
#include "cube3/device.hpp"

#include "fast/exact_caster.hpp"

#include <stdexcept>
#include <string>

namespace cube3 {

void RenderRequest::validate() const {
  camera.validate();
  if (width <= 0 || height <= 0 || width > kMaxImageSide || height > kMaxImageSide)
    throw std::invalid_argument("image size " + std::to_string(width) + " x " + std::to_string(height) +
                                " must be within 1.." + std::to_string(kMaxImageSide));
  params.validate();
}

Device::Device(const std::string& engine, int threads) : engine_name_(engine) {
  if (threads < 0) throw std::invalid_argument("threads = " + std::to_string(threads) + " must be >= 0");
  pool_ = std::make_unique<ThreadPool>(threads);
  if (engine == "fast") engine_ = make_fast_engine(*pool_);
  else if (engine == "sim") engine_ = make_sim_engine(*pool_);
  else throw std::invalid_argument("engine: unknown engine '" + engine + "' (expected 'fast' or 'sim')");
}

Device::~Device() = default;

void Device::render(const Volume& volume, const RenderRequest& request, float* rgba) {
  request.validate();
  if (request.cancelled()) throw RenderCancelled();
  auto snap = volume.snapshot();
  std::lock_guard<std::mutex> lock(mu_);
  if (request.cancelled()) throw RenderCancelled();  // cancelled while waiting for the device
  Counters counters;
  if (request.params.is_brick_request() && !engine_->renders_bricks()) {
    // Sort-last bricks on engines without a brick path go through the exact
    // (double-precision) caster, so every rank places and owns samples identically; the
    // fast engine's scalar kernel renders them itself (fast/frame.hpp, Frame::bounded).
    render_exact(*pool_, *snap, request, rgba, counters);
    counters["brick_path"] = 1;
  } else {
    engine_->render(*snap, request, rgba, counters);
  }
  counters["volume_version"] = double(snap->version);
  const bool cancelled = request.cancelled();
  if (cancelled) counters["cancelled"] = 1;
  last_ = std::move(counters);
  if (cancelled) throw RenderCancelled();  // the image may be partial: never returned
}

Counters Device::stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return last_;
}

}  // namespace cube3
