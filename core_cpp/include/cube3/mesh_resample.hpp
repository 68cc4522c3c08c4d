// A mesh's piecewise-linear field sampled at the points of a regular grid: the level of
// detail that interactive frames of a large mesh ray-cast instead of projecting every
// tetrahedron (cube3/mesh_proxy.py; the full-quality frame is always the projected
// tetrahedra in the exact visibility order).
#pragma once

#include <array>

#include "cube3/mesh.hpp"
#include "cube3/thread_pool.hpp"
#include "cube3/types.hpp"

namespace cube3::mesh {

// Writes, for every grid point p = origin + spacing * (i, j, k), i < dims[0], j < dims[1],
// k < dims[2], the field at p (barycentric interpolation in the tetrahedron of the split that
// holds it), or `outside` where no tetrahedron holds it, into out[(k * dims[1] + j) * dims[0] + i]
// (x fastest: the volumes' array order, data[z, y, x]). A point on a face shared by two
// tetrahedra takes either's value (the field is continuous there). Degenerate tetrahedra
// (zero volume) hold no point. Throws std::invalid_argument on dims < 1 or a spacing <= 0.
void resample_to_grid(const Mesh& mesh, std::array<int, 3> dims, Vec3 origin, Vec3 spacing, float outside, float* out,
                      ThreadPool& pool);

}  // namespace cube3::mesh
