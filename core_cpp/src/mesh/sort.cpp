// The visibility sort of convex polyhedra [Stein, Becker, Max: "The Sorting
// Algorithm", "Non-planar Faces"]; see cube3/mesh_sort.hpp for the stages. The choice
// of method; the methods are in nns_sort.cpp and adjacency_sort.cpp.
#include "cube3/mesh_sort.hpp"

#include <stdexcept>

#include "mesh/clock.hpp"
#include "mesh/sort_stages.hpp"

namespace cube3::mesh {

SortMethod sort_method_from_name(const std::string& name) {
  if (name == "auto") return SortMethod::Auto;
  if (name == "nns") return SortMethod::NNS;
  if (name == "adjacency") return SortMethod::Adjacency;
  throw std::invalid_argument("method must be 'auto', 'nns' or 'adjacency', not '" + name + "'");
}

std::vector<int64_t> visibility_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                                     int height, SortMethod method) {
  auto ids = visibility_sort_internal(m, camera, pool, st, width, height, method);
  const auto t = detail::Clock::now();
  m.to_user(ids);
  st.ms_total += detail::ms_since(t);
  return ids;
}

std::vector<int64_t> visibility_sort_internal(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st,
                                              int width, int height, SortMethod method) {
  using detail::Clock;
  using detail::ms_since;
  st = SortStats{};
  camera.validate();
  if (m.n_cells() == 0) return {};
  if (method == SortMethod::NNS) return detail::nns_sort(m, camera, pool, st, width, height);
  const auto t = Clock::now();
  const FaceAdjacency& A = m.adjacency(pool);
  const double ms_adj = ms_since(t);
  if (method == SortMethod::Auto && 2 * A.boundary_cells > int64_t(m.n_cells()))
    return detail::nns_sort(m, camera, pool, st, width, height);
  auto ids = detail::adjacency_sort(m, camera, pool, st, width, height);
  st.ms_adjacency = ms_adj > 0.5 * A.ms_build ? A.ms_build : 0.0;
  st.ms_total += ms_adj;
  return ids;
}

}  // namespace cube3::mesh
