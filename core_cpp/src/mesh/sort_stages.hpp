// Stages shared by the two sort methods (nns_sort.cpp, adjacency_sort.cpp): the cells'
// screen geometry by rank, the screen extent that sets the tolerances and the bins, and
// the two methods' entry points (called by visibility_sort in sort.cpp).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <vector>

#include "cube3/mesh_sort.hpp"
#include "mesh/bins.hpp"
#include "mesh/face_planes.hpp"
#include "mesh/pair_tests.hpp"

namespace cube3::mesh::detail {

// The screen extent of a set of cells: Z range, X and Y bounds, summed box sizes.
struct Extent {
  double zlo = std::numeric_limits<double>::infinity(), zhi = -zlo;
  double gx0 = zlo, gx1 = -zlo, gy0 = zlo, gy1 = -zlo, ext = 0;
  void add(const Box& b) {
    zlo = std::min(zlo, b.rear), zhi = std::max(zhi, b.front);
    gx0 = std::min(gx0, b.x0), gx1 = std::max(gx1, b.x1);
    gy0 = std::min(gy0, b.y0), gy1 = std::max(gy1, b.y1);
    ext += std::max(b.x1 - b.x0, b.y1 - b.y0);
  }
  // The scale of the tolerances: the largest of the image's sides and the extents.
  double scale(int width, int height) const {
    return std::max({double(width), double(height), gx1 - gx0, gy1 - gy0, zhi - zlo});
  }
  // Bins for `count` cells of this extent.
  void fit(Bins& B, size_t count, double scale) const { B.fit(gx0, gx1, gy0, gy1, ext, count, scale); }
};

// The screen vertices and face planes of the cells of H, by rank (the tests read them
// in about that order), and, if asked for, their projected edges' axes (make_axes).
struct RankGeometry {
  std::vector<int64_t> fbeg, vbeg, ebeg;  // per rank + 1 (ebeg only with axes)
  std::vector<Face> faces;
  std::vector<Vec3> rv;
  std::vector<Axis> axes;  // empty without axes
  // With lazy faces: per rank, whether its faces are made (PairTester::faces_of), and the
  // screen points to make them from.
  std::unique_ptr<std::atomic<uint8_t>[]> made;
  size_t made_size = 0;
  bool lazy = false;
  const std::vector<Vec3>* sp = nullptr;
  PairTester tester(const Mesh& m, const ListH& H, const Tol& tol) const {
    return PairTester{m, H, faces, fbeg, rv, vbeg, axes, ebeg, tol, lazy ? made.get() : nullptr, sp};
  }
};
// Faces are made for ranks from face_from on (the earlier ones are not tested).
RankGeometry rank_geometry(const Mesh& m, const ListH& H, const std::vector<Vec3>& sp, const Tol& tol, size_t face_from,
                           ThreadPool& pool, size_t grain);
// The same into G, reusing its storage; with_axes: also the axes of every rank;
// lazy_faces: no faces made here, the tests make them when needed (the adjacency sort's
// z-ordered pairs, most of its pairs, need none; sp must outlive the tests); alongside, if
// given: a serial job run by one worker of the pool while the others start on the ranks (it
// must not use the pool, nor write what the ranks' geometry reads).
void rank_geometry(const Mesh& m, const ListH& H, const std::vector<Vec3>& sp, const Tol& tol, size_t face_from,
                   ThreadPool& pool, size_t grain, RankGeometry& G, bool with_axes = false, bool lazy_faces = false,
                   const std::function<void()>& alongside = {});

// The screen box of cell c.
Box cell_box(const Mesh& m, size_t c, const std::vector<Vec3>& sp);

// Adds the pair-test counts of the workers' statistics to st.
void add_pair_counts(const std::vector<SortStats>& parts, SortStats& st);

// The two methods (SortMethod::NNS and SortMethod::Adjacency).
std::vector<int64_t> nns_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                              int height);
std::vector<int64_t> adjacency_sort(const Mesh& m, const Camera& camera, ThreadPool& pool, SortStats& st, int width,
                                    int height);

}  // namespace cube3::mesh::detail
