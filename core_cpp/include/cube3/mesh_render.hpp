// Projected tetrahedra (Shirley-Tuchman) in software, with the opacity and colour
// of Stein, Becker and Max (sections on the projected tetrahedra artifacts):
//  - every cell is split into tetrahedra (Mesh::tets), drawn in the visibility
//    order of the cells (mesh_sort.hpp), the tetrahedra of one cell in their own
//    exact order (across their shared faces);
//  - each tetrahedron is classified by its projection: class 1 (one vertex inside
//    the triangle of the others: 3 triangles) or class 2 (two edges cross: 4
//    triangles); the "thick" vertex is the inner vertex or the crossing point, where
//    the ray through the tetrahedron is longest; the other vertices are thin;
//  - per pixel the front and back depths and scalars are interpolated over the
//    triangle (perspective-correct: screen depth Z = k / depth and scalar * Z are
//    linear in screen space), giving the exact length l of the ray in the cell. Over
//    each Shirley-Tuchman triangle the front depth is the plane of one front-facing
//    face and the back depth that of one back-facing face, so the scan conversion
//    evaluates, per pixel of the outline's row spans, the nearest front plane and the
//    farthest back plane (the same values, without per-triangle setup or shared-edge
//    tie rules: the thickness is zero on the outline); the class comes from the faces'
//    facing (one against three: class 1, two against two: class 2);
//  - opacity is 1 - exp(-tau l): from a 1D table over tau l when the transfer
//    function's opacity is constant, else from a 2D table over (tau, l) with tau
//    the mean of its front and back values (tau varying linearly along the ray);
//  - colour is the Williams-Max integral of a colour varying linearly from front to
//    back: C = c_f alpha + (c_b - c_f) beta(tau l), beta(x) = (1 - e^-x) / x - e^-x
//    (exact for constant tau), from a 1D table. It is the thick vertex's colour at
//    the thick vertex; in software it costs no more to evaluate it at every pixel
//    than to interpolate it from there, so every pixel gets its own;
//  - tau = -ln(1 - a) per unit distance from the transfer function's opacity a, so
//    that a mesh and a volume of the same field agree (conventions.md);
//  - scan conversion is multi-threaded over 32 x 32 tiles, each tile compositing its
//    tetrahedra back to front in the global order.
#pragma once

#include <cstdint>
#include <vector>

#include "cube3/mesh.hpp"
#include "cube3/mesh_sort.hpp"
#include "cube3/thread_pool.hpp"
#include "cube3/types.hpp"

namespace cube3::mesh {

struct MeshRenderStats {
  int64_t tets = 0, tets_drawn = 0, tets_behind_camera = 0, class1 = 0, class2 = 0, fragments = 0;
  bool constant_tau = false;
  double ms_transform = 0;
  double ms_setup = 0;  // the drawing sequence and the tetrahedra's once-per-frame setup
  double ms_bin = 0;    // the tiles' lists
  double ms_raster = 0, ms_total = 0;
};

// Renders into rgba (height * width * 4 floats, premultiplied, row 0 at the top),
// drawing cells in `order` (back to front; the caller's ids of cells, each at most once).
void render_mesh(const Mesh& mesh, const Camera& camera, int width, int height, const TransferFunction& tf,
                 const std::vector<int64_t>& order, ThreadPool& pool, float* rgba, MeshRenderStats& stats);
// The same with `order` in the mesh's internal numbering (visibility_sort_internal's).
void render_mesh_internal(const Mesh& mesh, const Camera& camera, int width, int height, const TransferFunction& tf,
                          const std::vector<int64_t>& order, ThreadPool& pool, float* rgba, MeshRenderStats& stats);

// The back-to-front order of the tetrahedra of cell c (indices into Mesh::tets).
void cell_tet_order(const Mesh& mesh, size_t c, const std::vector<Vec3>& screen, int32_t* out);

}  // namespace cube3::mesh
