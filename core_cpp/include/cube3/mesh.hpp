// Unstructured meshes of convex polyhedra (Stein, Becker and Max, "Sorting and
// hardware assisted rendering for volume visualization"): tetrahedra, pyramids,
// wedges (prisms) and hexahedra (bricks), with VTK's cell types and point order,
// and one scalar per point.
//
// The scalar field is piecewise linear over a consistent split of every cell into
// tetrahedra (split_cells below); the renderer and the float64 reference
// (cube3/mesh_reference.py) integrate that same field.
#pragma once

#include <array>
#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include "cube3/thread_pool.hpp"
#include "cube3/types.hpp"

namespace cube3::mesh {

// A read-only view of caller memory (the bindings are built as C++17, so no std::span).
template <typename T>
struct View {
  const T* ptr = nullptr;
  size_t n = 0;
  size_t size() const { return n; }
  const T& operator[](size_t i) const { return ptr[i]; }
  const T* begin() const { return ptr; }
  const T* end() const { return ptr + n; }
  const T& front() const { return ptr[0]; }
  const T& back() const { return ptr[n - 1]; }
};

// VTK cell type ids.
enum class CellType : uint8_t { Tetra = 10, Hexahedron = 12, Wedge = 13, Pyramid = 14 };

// Faces and edges of each cell type, in VTK's point order. A face is up to four
// local point ids (-1 pads triangles).
struct CellShape {
  int n_points;
  int n_faces;
  int n_edges;
  std::array<std::array<int8_t, 4>, 6> faces;
  std::array<std::array<int8_t, 2>, 12> edges;
};
const CellShape& cell_shape(CellType t);  // throws std::invalid_argument on other types
bool supported_cell_type(int vtk_type);

// Face adjacency of a mesh (view-independent, built once per mesh on first use, in
// parallel: mesh/face_adjacency.cpp).
// Every cell c has face slots slot_begin[c] .. slot_begin[c + 1] (one per face of its
// shape, in the shape's face order). Two slots are partners when their faces have
// the same point ids (a conforming shared face); a face met more than twice
// (non-manifold) or once (the boundary, or a non-conforming neighbour) has none.
struct FaceAdjacency {
  std::vector<int32_t> slot_begin;    // n_cells + 1
  std::vector<int32_t> cell_of_slot;  // per slot
  std::vector<int32_t> partner;       // per slot: the partner slot, or -1
  std::vector<int32_t> nbr;           // per slot: the partner slot's cell, or -1
  std::vector<int32_t> interior;      // one slot of every shared face (the lower one)
  // Per shared face (as interior): its kind and, for a triangle, its plane with the unit
  // normal pointing from the cell of the lower slot to the other one (n . p = d).
  enum Kind : uint8_t { kTriangle = 0, kQuad = 1, kFlat = 2 };  // kFlat: a cell's centre in its plane
  std::vector<uint8_t> kind;
  struct Plane {
    double nx, ny, nz, d;
  };
  std::vector<Plane> plane;
  // Every face without a partner (its slot, in slot order), with its kind and, for a
  // triangle, its plane with the unit normal pointing out of its cell (n . p = d).
  std::vector<int32_t> boundary;
  std::vector<uint8_t> boundary_kind;
  std::vector<Plane> boundary_plane;
  int64_t boundary_cells = 0;  // cells with at least one face without a partner
  double ms_build = 0;
};

class Mesh;
namespace detail {
struct SortScratch;    // the per-view buffers of the adjacency sort (mesh/sort_scratch.hpp)
struct RenderScratch;  // what a frame builds (mesh/projected_tetra.cpp)
}  // namespace detail
// The face adjacency of a mesh, built over the pool (Mesh::adjacency caches it).
std::unique_ptr<FaceAdjacency> build_face_adjacency(const Mesh& mesh, ThreadPool& pool);

// The mesh's internal numbering of its cells and points (docs/mesh.md, "Numbering"):
// Morton: cells along the Z-order curve of their centroids, points by first use;
// Input: the caller's. Default: the caller's when it is already local (a structured
// grid's lexicographic order: detail::numbering_is_local), else Morton; the environment's
// CUBE3_MESH_ORDER = "input" or "morton" forces one (for A/B measurements).
enum class MeshOrder { Default, Input, Morton };

// Ids: a Mesh keeps its cells and points in its internal numbering; every accessor
// below that takes or returns a cell or point id (type, cell_points, tets, tet_begin,
// points, all_points, the adjacency) is in that numbering. The caller's ("user") ids
// are those of the arrays given to the constructor; user_cell / internal_cell map
// between the two, and the user_* accessors give the split in the caller's numbering.
// visibility_sort and render_mesh (mesh_sort.hpp, mesh_render.hpp) take and return
// user ids.
class Mesh {
 public:
  // points: n*3 world coordinates; scalars: one per point; types: one VTK type per
  // cell; offsets: n_cells+1 indices into connectivity. Throws std::invalid_argument
  // naming the first bad value (unsupported type, wrong point count, id out of range,
  // non-finite point or scalar), by the caller's ids.
  Mesh(View<double> points, View<double> scalars, View<uint8_t> types, View<int64_t> offsets,
       View<int64_t> connectivity, MeshOrder order = MeshOrder::Default);

  size_t n_points() const { return points_.size(); }
  size_t n_cells() const { return types_.size(); }
  const std::vector<Vec3>& points() const { return points_; }
  const std::vector<double>& scalars() const { return scalars_; }
  CellType type(size_t c) const { return CellType(types_[c]); }
  const int32_t* cell_points(size_t c) const { return conn_.data() + offsets_[c]; }
  int cell_size(size_t c) const { return int(offsets_[c + 1] - offsets_[c]); }
  std::array<double, 2> scalar_range() const { return {smin_, smax_}; }
  std::array<double, 6> bounds() const { return bounds_; }

  // The tetrahedra of the split: tets()[tet_begin(c) .. tet_begin(c+1)) belong to
  // cell c. Ids index points_ followed by split_points() (hexahedron centroids).
  const std::vector<std::array<int32_t, 4>>& tets() const { return tets_; }
  int32_t tet_begin(size_t c) const { return tet_offsets_[c]; }
  // All points the tets refer to (mesh points then added centroids) and their scalars.
  const std::vector<Vec3>& all_points() const { return all_points_; }
  const std::vector<double>& all_scalars() const { return all_scalars_; }
  size_t n_degenerate() const { return n_degenerate_; }  // cells of (near) zero volume
  size_t n_inverted() const { return n_inverted_; }      // cells given with inside-out orientation
  double max_tet_edge() const { return max_tet_edge_; }
  // The face adjacency; built over the pool on the first call (thread-safe), then cached.
  const FaceAdjacency& adjacency(ThreadPool& pool) const;
  // The sort's per-view buffers, kept between sorts so that a steady sort allocates
  // (and the kernel zeroes) nothing big: borrow takes the mesh's set (a new one when
  // another sort holds it), give_back keeps it for the next sort (thread-safe).
  std::shared_ptr<detail::SortScratch> borrow_sort_scratch() const;
  void give_back_sort_scratch(std::shared_ptr<detail::SortScratch> s) const;
  // The same for a frame's records (render_mesh).
  std::shared_ptr<detail::RenderScratch> borrow_render_scratch() const;
  void give_back_render_scratch(std::shared_ptr<detail::RenderScratch> s) const;

  // The numbering: cell_user()[c] is the caller's id of internal cell c, and
  // cell_internal()[u] the internal id of the caller's cell u (likewise the points).
  bool renumbered() const { return renumbered_; }
  double ms_renumber() const { return ms_renumber_; }
  const std::vector<int32_t>& cell_user() const { return cell_user_; }
  const std::vector<int32_t>& cell_internal() const { return cell_internal_; }
  const std::vector<int32_t>& point_user() const { return point_user_; }
  // Internal cell ids (an order) to the caller's, in place.
  void to_user(std::vector<int64_t>& ids) const;
  // The caller's cell ids to internal ones; std::invalid_argument names the first id
  // out of range or repeated.
  std::vector<int64_t> to_internal(const std::vector<int64_t>& user_ids) const;
  void to_internal(const std::vector<int64_t>& user_ids, std::vector<int64_t>& out) const;  // into out
  // The split in the caller's numbering (what the constructor's arrays would give
  // without renumbering): tetrahedra with ids into user_all_points(), the first
  // tetrahedron of each of the caller's cells (n_cells + 1), and all the points
  // (mesh points, then the hexahedra's centroids in the caller's cell order).
  std::vector<std::array<int32_t, 4>> user_tets() const;
  std::vector<int64_t> user_tet_offsets() const;
  std::vector<Vec3> user_all_points() const;
  std::vector<double> user_all_scalars() const;

 private:
  void renumber(MeshOrder order);
  void split_cells();
  struct AdjCache {
    std::once_flag once;
    std::unique_ptr<FaceAdjacency> adj;
  };
  std::shared_ptr<AdjCache> adj_cache_ = std::make_shared<AdjCache>();
  struct ScratchSlot {
    std::mutex mu;
    std::shared_ptr<detail::SortScratch> scratch;
    std::shared_ptr<detail::RenderScratch> render;
  };
  std::shared_ptr<ScratchSlot> scratch_slot_ = std::make_shared<ScratchSlot>();

  std::vector<Vec3> points_;
  std::vector<double> scalars_;
  std::vector<uint8_t> types_;
  std::vector<int64_t> offsets_;
  std::vector<int32_t> conn_;
  double smin_ = 0, smax_ = 0;
  std::array<double, 6> bounds_{};
  std::vector<std::array<int32_t, 4>> tets_;
  std::vector<int32_t> tet_offsets_;
  std::vector<Vec3> all_points_;
  std::vector<double> all_scalars_;
  size_t n_degenerate_ = 0, n_inverted_ = 0;
  double max_tet_edge_ = 0;
  bool renumbered_ = false;
  double ms_renumber_ = 0;
  std::vector<int32_t> cell_user_, cell_internal_, point_user_;
  std::vector<int32_t> all_point_user_;  // per internal point of all_points_: the caller's id
};

}  // namespace cube3::mesh
