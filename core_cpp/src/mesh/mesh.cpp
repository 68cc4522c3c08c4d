// Mesh storage, validation and the consistent split of cells into tetrahedra.
#include "cube3/mesh.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>

#include <sys/mman.h>

#include "mesh/clock.hpp"
#include "mesh/huge_pages.hpp"
#include "mesh/renumber.hpp"

namespace cube3::mesh {
namespace {

// Faces in VTK's order (outward for a positively oriented cell) and the unique edges.
// clang-format off
const CellShape kTetra{4, 4, 6,
                       {{{0, 1, 3, -1}, {1, 2, 3, -1}, {2, 0, 3, -1}, {0, 2, 1, -1}}},
                       {{{0, 1}, {1, 2}, {2, 0}, {0, 3}, {1, 3}, {2, 3}}}};
const CellShape kPyramid{5, 5, 8,
                         {{{0, 3, 2, 1}, {0, 1, 4, -1}, {1, 2, 4, -1}, {2, 3, 4, -1}, {3, 0, 4, -1}}},
                         {{{0, 1}, {1, 2}, {2, 3}, {3, 0}, {0, 4}, {1, 4}, {2, 4}, {3, 4}}}};
const CellShape kWedge{6, 5, 9,
                       {{{0, 1, 2, -1}, {3, 5, 4, -1}, {0, 3, 4, 1}, {1, 4, 5, 2}, {2, 5, 3, 0}}},
                       {{{0, 1}, {1, 2}, {2, 0}, {3, 4}, {4, 5}, {5, 3}, {0, 3}, {1, 4}, {2, 5}}}};
const CellShape kHexahedron{
    8, 6, 12,
    {{{0, 4, 7, 3}, {1, 2, 6, 5}, {0, 1, 5, 4}, {3, 7, 6, 2}, {0, 3, 2, 1}, {4, 5, 6, 7}}},
    {{{0, 1}, {1, 2}, {2, 3}, {3, 0}, {4, 5}, {5, 6}, {6, 7}, {7, 4}, {0, 4}, {1, 5}, {2, 6}, {3, 7}}}};
// clang-format on

double signed_tet_volume(const Vec3& a, const Vec3& b, const Vec3& c, const Vec3& d) {
  return dot(cross(b - a, c - a), d - a) / 6.0;
}

}  // namespace

bool supported_cell_type(int t) { return t == 10 || t == 12 || t == 13 || t == 14; }

const CellShape& cell_shape(CellType t) {
  switch (t) {
    case CellType::Tetra: return kTetra;
    case CellType::Pyramid: return kPyramid;
    case CellType::Wedge: return kWedge;
    case CellType::Hexahedron: return kHexahedron;
  }
  throw std::invalid_argument("cell type " + std::to_string(int(t)) + " is not supported");
}

Mesh::Mesh(View<double> points, View<double> scalars, View<uint8_t> types, View<int64_t> offsets,
           View<int64_t> connectivity, MeshOrder order) {
  if (points.size() % 3 != 0) throw std::invalid_argument("points must be (n, 3)");
  const size_t np = points.size() / 3;
  if (scalars.size() != np)
    throw std::invalid_argument("scalars has " + std::to_string(scalars.size()) + " values; expected one per point (" +
                                std::to_string(np) + ")");
  if (offsets.size() != types.size() + 1) throw std::invalid_argument("offsets must have n_cells + 1 entries");
  if (np >= size_t(std::numeric_limits<int32_t>::max()))
    throw std::invalid_argument("too many points (" + std::to_string(np) + ")");
  points_.resize(np);
  for (size_t i = 0; i < np; ++i) {
    points_[i] = {points[3 * i], points[3 * i + 1], points[3 * i + 2]};
    if (!finite(points_[i]))
      throw std::invalid_argument("point " + std::to_string(i) + " is not finite (NaN or infinite coordinate)");
    if (!std::isfinite(scalars[i]))
      throw std::invalid_argument("scalar of point " + std::to_string(i) + " is not finite");
  }
  scalars_.assign(scalars.begin(), scalars.end());
  types_.assign(types.begin(), types.end());
  offsets_.assign(offsets.begin(), offsets.end());
  if (offsets_.front() != 0 || offsets_.back() != int64_t(connectivity.size()))
    throw std::invalid_argument("offsets must start at 0 and end at len(connectivity)");
  for (size_t c = 0; c < types_.size(); ++c) {
    if (!supported_cell_type(types_[c]))
      throw std::invalid_argument("cell " + std::to_string(c) + " has unsupported VTK cell type " +
                                  std::to_string(int(types_[c])) +
                                  " (supported: tetra 10, hexahedron 12, wedge 13, pyramid 14)");
    const int want = cell_shape(CellType(types_[c])).n_points;
    if (offsets_[c + 1] - offsets_[c] != want)
      throw std::invalid_argument("cell " + std::to_string(c) + " has " +
                                  std::to_string(offsets_[c + 1] - offsets_[c]) + " points; its type needs " +
                                  std::to_string(want));
  }
  conn_.resize(connectivity.size());
  for (size_t i = 0; i < connectivity.size(); ++i) {
    const int64_t id = connectivity[i];
    if (id < 0 || size_t(id) >= np)
      throw std::invalid_argument("connectivity[" + std::to_string(i) + "] = " + std::to_string(id) +
                                  " is not a point id (0.." + std::to_string(np - 1) + ")");
    conn_[i] = int32_t(id);
  }
  if (np) {
    smin_ = *std::min_element(scalars_.begin(), scalars_.end());
    smax_ = *std::max_element(scalars_.begin(), scalars_.end());
    bounds_ = {points_[0].x, points_[0].x, points_[0].y, points_[0].y, points_[0].z, points_[0].z};
    for (const Vec3& p : points_)
      for (int a = 0; a < 3; ++a) {
        bounds_[2 * a] = std::min(bounds_[2 * a], p[a]);
        bounds_[2 * a + 1] = std::max(bounds_[2 * a + 1], p[a]);
      }
  }
  renumber(order);
  split_cells();
}

// The internal numbering (renumber.hpp): cells along the Morton curve of their
// centroids, points by first use; the constructor validated the caller's arrays first,
// so its messages name the caller's ids.
void Mesh::renumber(MeshOrder order) {
  const auto t = detail::Clock::now();
  if (order == MeshOrder::Default) {
    const char* env = std::getenv("CUBE3_MESH_ORDER");
    if (env && std::strcmp(env, "input") == 0) order = MeshOrder::Input;
    else if (env && std::strcmp(env, "morton") == 0) order = MeshOrder::Morton;
    else order = detail::numbering_is_local(n_points(), offsets_, conn_) ? MeshOrder::Input : MeshOrder::Morton;
  }
  const size_t n = n_cells(), np = n_points();
  renumbered_ = order == MeshOrder::Morton;
  if (!renumbered_) {
    cell_user_.resize(n);
    point_user_.resize(np);
    for (size_t c = 0; c < n; ++c) cell_user_[c] = int32_t(c);
    for (size_t p = 0; p < np; ++p) point_user_[p] = int32_t(p);
    cell_internal_ = cell_user_;
    ms_renumber_ = detail::ms_since(t);
    return;
  }
  cell_user_ = detail::morton_cell_order(points_, offsets_, conn_);
  cell_internal_ = detail::inverse_permutation(cell_user_);
  detail::FirstUse f = detail::first_use_renumbering(np, offsets_, conn_, cell_user_);
  point_user_ = std::move(f.point_order);
  std::vector<uint8_t> types(n);
  for (size_t c = 0; c < n; ++c) types[c] = types_[size_t(cell_user_[c])];
  std::vector<Vec3> pts(np);
  std::vector<double> sc(np);
  for (size_t p = 0; p < np; ++p) pts[p] = points_[size_t(point_user_[p])], sc[p] = scalars_[size_t(point_user_[p])];
  types_.swap(types), offsets_.swap(f.offsets), conn_.swap(f.conn), points_.swap(pts), scalars_.swap(sc);
  ms_renumber_ = detail::ms_since(t);
}

void Mesh::to_user(std::vector<int64_t>& ids) const {
  for (int64_t& c : ids) c = cell_user_[size_t(c)];
}

std::vector<int64_t> Mesh::to_internal(const std::vector<int64_t>& user_ids) const {
  std::vector<int64_t> out;
  to_internal(user_ids, out);
  return out;
}

void Mesh::to_internal(const std::vector<int64_t>& user_ids, std::vector<int64_t>& out) const {
  out.resize(user_ids.size());
  std::vector<uint8_t> seen(n_cells(), 0);
  for (size_t i = 0; i < user_ids.size(); ++i) {
    const int64_t u = user_ids[i];
    if (u < 0 || size_t(u) >= n_cells() || seen[size_t(u)])
      throw std::invalid_argument("order has a bad or repeated cell id " + std::to_string(u));
    seen[size_t(u)] = 1;
    out[i] = cell_internal_[size_t(u)];
  }
}

std::vector<std::array<int32_t, 4>> Mesh::user_tets() const {
  std::vector<std::array<int32_t, 4>> out;
  out.reserve(tets_.size());
  for (size_t u = 0; u < n_cells(); ++u) {
    const size_t c = size_t(cell_internal_[u]);
    for (int32_t t = tet_offsets_[c]; t < tet_offsets_[c + 1]; ++t) {
      const auto& q = tets_[size_t(t)];
      out.push_back({all_point_user_[size_t(q[0])], all_point_user_[size_t(q[1])], all_point_user_[size_t(q[2])],
                     all_point_user_[size_t(q[3])]});
    }
  }
  return out;
}

std::vector<int64_t> Mesh::user_tet_offsets() const {
  std::vector<int64_t> out(n_cells() + 1, 0);
  for (size_t u = 0; u < n_cells(); ++u) {
    const size_t c = size_t(cell_internal_[u]);
    out[u + 1] = out[u] + (tet_offsets_[c + 1] - tet_offsets_[c]);
  }
  return out;
}

std::vector<Vec3> Mesh::user_all_points() const {
  std::vector<Vec3> out(all_points_.size());
  for (size_t i = 0; i < out.size(); ++i) out[size_t(all_point_user_[i])] = all_points_[i];
  return out;
}

std::vector<double> Mesh::user_all_scalars() const {
  std::vector<double> out(all_scalars_.size());
  for (size_t i = 0; i < out.size(); ++i) out[size_t(all_point_user_[i])] = all_scalars_[i];
  return out;
}

// Consistent split: every quadrilateral face is cut by the diagonal through its
// vertex of smallest point id (the caller's id, so that the split does not depend on
// the internal numbering), so two cells sharing a face cut it the same way and
// the piecewise-linear field is continuous. Pyramids give 2 tetrahedra, wedges 3
// (Dompierre et al.'s rule, always possible with this diagonal choice), hexahedra
// 12 around an added centroid (some diagonal patterns of a hexahedron admit no
// split without an extra point, so every hexahedron gets one).
void Mesh::split_cells() {
  all_points_ = points_;
  all_scalars_ = scalars_;
  tet_offsets_.assign(n_cells() + 1, 0);
  tets_.reserve(n_cells());
  const auto uid = [this](int32_t p) { return point_user_[size_t(p)]; };
  std::vector<int32_t> centroid_cell;  // per added centroid: its (internal) cell
  for (size_t c = 0; c < n_cells(); ++c) {
    tet_offsets_[c] = int32_t(tets_.size());
    const int32_t* g = cell_points(c);
    const CellShape& sh = cell_shape(type(c));
    switch (type(c)) {
      case CellType::Tetra: tets_.push_back({g[0], g[1], g[2], g[3]}); break;
      case CellType::Pyramid: {
        const int32_t m = std::min({uid(g[0]), uid(g[1]), uid(g[2]), uid(g[3])});
        if (m == uid(g[0]) || m == uid(g[2])) {
          tets_.push_back({g[0], g[1], g[2], g[4]});
          tets_.push_back({g[0], g[2], g[3], g[4]});
        } else {
          tets_.push_back({g[0], g[1], g[3], g[4]});
          tets_.push_back({g[1], g[2], g[3], g[4]});
        }
        break;
      }
      case CellType::Wedge: {
        int m = int(std::min_element(g, g + 6, [&](int32_t a, int32_t b) { return uid(a) < uid(b); }) - g);
        int v[6];
        const int j = m % 3, base = m < 3 ? 0 : 3, other = 3 - base;
        for (int k = 0; k < 3; ++k) {
          v[k] = g[base + (j + k) % 3];
          v[3 + k] = g[other + (j + k) % 3];
        }
        if (std::min(uid(v[1]), uid(v[5])) < std::min(uid(v[2]), uid(v[4]))) {
          tets_.push_back({v[0], v[1], v[2], v[5]});
          tets_.push_back({v[0], v[1], v[5], v[4]});
        } else {
          tets_.push_back({v[0], v[1], v[2], v[4]});
          tets_.push_back({v[0], v[4], v[2], v[5]});
        }
        tets_.push_back({v[0], v[4], v[5], v[3]});
        break;
      }
      case CellType::Hexahedron: {
        Vec3 ctr{0, 0, 0};
        double s = 0;
        for (int k = 0; k < 8; ++k) {
          ctr = ctr + points_[g[k]];
          s += scalars_[g[k]];
        }
        const int32_t ci = int32_t(all_points_.size());
        all_points_.push_back((1.0 / 8.0) * ctr);
        centroid_cell.push_back(int32_t(c));
        all_scalars_.push_back(s / 8.0);
        for (int f = 0; f < sh.n_faces; ++f) {
          const int32_t a = g[sh.faces[f][0]], b = g[sh.faces[f][1]], cc = g[sh.faces[f][2]], d = g[sh.faces[f][3]];
          const int32_t m = std::min({uid(a), uid(b), uid(cc), uid(d)});
          if (m == uid(a) || m == uid(cc)) {
            tets_.push_back({a, b, cc, ci});
            tets_.push_back({a, cc, d, ci});
          } else {
            tets_.push_back({a, b, d, ci});
            tets_.push_back({b, cc, d, ci});
          }
        }
        break;
      }
    }
    // Orientation and degeneracy, for the record (sort and renderer do not depend on
    // the orientation; a zero-volume cell renders nothing).
    double vol = 0, edge = 0;
    for (int32_t t = tet_offsets_[c]; t < int32_t(tets_.size()); ++t) {
      const auto& q = tets_[t];
      double v = signed_tet_volume(all_points_[q[0]], all_points_[q[1]], all_points_[q[2]], all_points_[q[3]]);
      vol += std::abs(v);
      for (int i = 0; i < 4; ++i)
        for (int k = i + 1; k < 4; ++k) edge = std::max(edge, norm(all_points_[q[i]] - all_points_[q[k]]));
    }
    max_tet_edge_ = std::max(max_tet_edge_, edge);
    if (vol <= 1e-12 * edge * edge * edge) ++n_degenerate_;
    // Signed volume by the divergence theorem over VTK's outward faces.
    Vec3 o = points_[g[0]];
    double sv = 0;
    for (int f = 0; f < sh.n_faces; ++f) {
      const int nv = sh.faces[f][3] < 0 ? 3 : 4;
      for (int k = 1; k + 1 < nv; ++k)
        sv += signed_tet_volume(o, points_[g[sh.faces[f][0]]], points_[g[sh.faces[f][k]]],
                                points_[g[sh.faces[f][k + 1]]]);
    }
    if (sv < 0 && vol > 1e-12 * edge * edge * edge) ++n_inverted_;
  }
  tet_offsets_[n_cells()] = int32_t(tets_.size());
  // The caller's ids of all_points_: its points, then the centroids in its cell order.
  std::vector<int32_t> hex_rank(n_cells(), 0);  // per caller's cell: hexahedra before it
  for (size_t u = 0, k = 0; u < n_cells(); ++u) {
    hex_rank[u] = int32_t(k);
    if (type(size_t(cell_internal_[u])) == CellType::Hexahedron) ++k;
  }
  all_point_user_.resize(all_points_.size());
  std::copy(point_user_.begin(), point_user_.end(), all_point_user_.begin());
  for (size_t k = 0; k < centroid_cell.size(); ++k)
    all_point_user_[n_points() + k] = int32_t(n_points()) + hex_rank[size_t(cell_user_[size_t(centroid_cell[k])])];
}

void advise_huge_pages(const void* p, size_t bytes) {
#ifdef MADV_HUGEPAGE
  const uintptr_t a = (uintptr_t(p) + kHugePage - 1) & ~(kHugePage - 1);
  const uintptr_t e = (uintptr_t(p) + bytes) & ~(kHugePage - 1);
  if (e > a) (void)madvise(reinterpret_cast<void*>(a), e - a, MADV_HUGEPAGE);
#endif
}

}  // namespace cube3::mesh
