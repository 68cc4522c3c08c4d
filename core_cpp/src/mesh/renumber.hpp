// The mesh's internal numbering: cells along the Z-order (Morton) curve of their
// centroids, points by their first use in that cell order (docs/mesh.md, "Numbering").
// Cells that are near in space get near ids, so the face adjacency, the topological
// walk, the pair tests, the tetrahedra's setup and the tiles read memory in runs
// instead of at random. Mesh keeps the maps back to the caller's ids.
#pragma once

#include <cstdint>
#include <vector>

#include "cube3/types.hpp"

namespace cube3::mesh::detail {

// The cells' order along the Morton curve of their centroids (16 bits per axis of the
// points' bounding cube; ties keep the input order): order[new id] = input id.
// offsets: n_cells + 1 starts into conn; conn: point ids into points.
std::vector<int32_t> morton_cell_order(const std::vector<Vec3>& points, const std::vector<int64_t>& offsets,
                                       const std::vector<int32_t>& conn);

// The cells taken in cell_order with their points numbered by first use: the new
// offsets and connectivity (one pass over the cells, the input's read once), and the
// points' order (the points no cell uses last, in their input order): order[new id] =
// input id.
struct FirstUse {
  std::vector<int64_t> offsets;
  std::vector<int32_t> conn;
  std::vector<int32_t> point_order;
};
FirstUse first_use_renumbering(size_t n_points, const std::vector<int64_t>& offsets, const std::vector<int32_t>& conn,
                               const std::vector<int32_t>& cell_order);

// Whether the caller's numbering is already local, as a structured grid's lexicographic
// one is (then it is kept: its regular strides suit the passes over the cells as well as
// the curve's order, measured better on the jittered grid): the median span of a cell's
// point ids and the median step between consecutive cells' smallest point ids are both at
// most 4 n_points^(2/3) (a lexicographic grid's span is one slab of points, n^(2/3); a
// random numbering's is a fraction of n).
bool numbering_is_local(size_t n_points, const std::vector<int64_t>& offsets, const std::vector<int32_t>& conn);

// The inverse of a permutation: inv[order[i]] = i.
std::vector<int32_t> inverse_permutation(const std::vector<int32_t>& order);

// Interleaves the low 16 bits of x, y, z (x in bit 0): the 48-bit Morton code.
uint64_t morton3(uint32_t x, uint32_t y, uint32_t z);

}  // namespace cube3::mesh::detail
