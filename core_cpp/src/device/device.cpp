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

std::vector<int64_t> Device::sort_cells(const mesh::Mesh& m, const Camera& camera, mesh::SortMethod method) {
  std::lock_guard<std::mutex> lock(mu_);
  MeshStats st;
  auto ids = mesh::visibility_sort(m, camera, *pool_, st.sort, 512, 512, method);
  st.sorted = true;
  mesh_last_ = st;
  return ids;
}

void Device::render_mesh(const mesh::Mesh& m, const Camera& camera, int width, int height, const TransferFunction& tf,
                         const std::vector<int64_t>* order, float* rgba) {
  camera.validate();
  tf.validate();
  std::lock_guard<std::mutex> lock(mu_);
  MeshStats st;
  if (order) {
    mesh::render_mesh(m, camera, width, height, tf, *order, *pool_, rgba, st.render);
  } else {  // sorted and drawn in the mesh's internal numbering
    const auto sorted = mesh::visibility_sort_internal(m, camera, *pool_, st.sort);
    st.sorted = true;
    mesh::render_mesh_internal(m, camera, width, height, tf, sorted, *pool_, rgba, st.render);
  }
  st.rendered = true;
  const auto& r = st.render;
  last_ = Counters{{"mesh_tets", double(r.tets)},
                   {"fragments", double(r.fragments)},
                   {"ms_setup", r.ms_setup},
                   {"ms_bin", r.ms_bin},
                   {"ms_raster", r.ms_raster},
                   {"ms_total", r.ms_total},
                   {"ms_sort", st.sorted ? st.sort.ms_total : 0.0}};
  mesh_last_ = st;
}

MeshStats Device::mesh_stats() const {
  std::lock_guard<std::mutex> lock(mu_);
  return mesh_last_;
}

}  // namespace cube3
