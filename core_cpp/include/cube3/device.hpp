// The device driver API [DESIGN §3]: what the host calls. Volumes are written
// and committed, a frame is rendered for a view into a caller-provided buffer,
// and counters are read back; meshes are sorted and rendered the same way
// (cube3/mesh_sort.hpp, cube3/mesh_render.hpp). One frame at a time per device.
// Long calls are safe to run with the GIL released.
#pragma once

#include <memory>
#include <mutex>
#include <string>

#include "cube3/engine.hpp"
#include "cube3/mesh.hpp"
#include "cube3/mesh_render.hpp"
#include "cube3/mesh_sort.hpp"
#include "cube3/thread_pool.hpp"
#include "cube3/volume.hpp"

namespace cube3 {

// The statistics of the last mesh sort and render of a device (a render given no order
// sorts first: then both are set).
struct MeshStats {
  bool sorted = false, rendered = false;
  mesh::SortStats sort;
  mesh::MeshRenderStats render;
};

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
  // Counters of the last frame rendered by this device (a volume's, or a mesh's tets,
  // fragments and stage times).
  Counters stats() const;

  // Mesh cell ids back to front (every id once), by the exact visibility sort.
  std::vector<int64_t> sort_cells(const mesh::Mesh& mesh, const Camera& camera,
                                  mesh::SortMethod method = mesh::SortMethod::Auto);
  // Projected tetrahedra into rgba (height * width * 4 floats, premultiplied), drawing
  // the cells in `order` (back to front, each id at most once), or sorted first when
  // order is null.
  void render_mesh(const mesh::Mesh& mesh, const Camera& camera, int width, int height, const TransferFunction& tf,
                   const std::vector<int64_t>* order, float* rgba);
  // Statistics of the last sort_cells / render_mesh.
  MeshStats mesh_stats() const;

  ThreadPool& pool() { return *pool_; }

 private:
  std::string engine_name_;
  std::unique_ptr<ThreadPool> pool_;
  std::unique_ptr<Engine> engine_;
  mutable std::mutex mu_;  // one frame at a time per device
  Counters last_;
  MeshStats mesh_last_;
};

}  // namespace cube3
