// The per-view buffers of the adjacency sort (adjacency_sort.cpp), kept by the mesh
// between sorts (Mesh::borrow_sort_scratch): a steady sort of a 1.6M-cell mesh uses
// ~70 MB of them, which, allocated afresh, the kernel faulted in and zeroed page by page
// on every sort. Each stage sizes them with assign / resize, which keep the capacity.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "cube3/mesh.hpp"
#include "mesh/bins.hpp"
#include "mesh/sort_stages.hpp"

namespace cube3::mesh::detail {

using Edge = std::pair<int32_t, int32_t>;  // (before, after), cell ids

struct SortScratch {
  // View transform and validity (per point, per cell).
  std::vector<Vec3> sp;
  std::vector<uint8_t> ok, valid;
  // Shared faces' facing (per slot), cells' roles and predecessor counts.
  std::vector<int8_t> facing;
  std::vector<uint8_t> role;
  std::vector<int32_t> indeg;
  std::vector<int32_t> fsucc;      // per slot: the cell's successors through shared faces first
  std::vector<uint8_t> nfront;     // per cell: their count
  std::vector<int64_t> undecided;  // per worker
  // The tested cells, their geometry and bins; the pairs' edges (per worker, then all).
  ListH H;
  RankGeometry G;
  Bins B;
  std::vector<int32_t> qorder;  // the Qs' ranks, nearest front first (Bins::fill_nearest_first)
  std::vector<int32_t> qrank;   // the Qs' ranks in rank order, and their keys (-front)
  std::vector<uint64_t> qkeys;
  std::vector<std::vector<Edge>> wedges;
  std::vector<std::array<size_t, 4>> chunks;  // (first rank, worker, edges' range)
  std::vector<Edge> edges;
  // The topological walk.
  std::vector<uint8_t> emitted, tagged;
  std::vector<int32_t> obeg, ibeg, osucc, ipred, fo, fi;
  std::vector<int32_t> stack, path;
};

// Borrows the mesh's scratch for one sort and gives it back at the end of the scope.
class ScratchLease {
 public:
  explicit ScratchLease(const Mesh& m) : m_(m), s_(m.borrow_sort_scratch()) {}
  ~ScratchLease() { m_.give_back_sort_scratch(std::move(s_)); }
  ScratchLease(const ScratchLease&) = delete;
  ScratchLease& operator=(const ScratchLease&) = delete;
  SortScratch& operator*() const { return *s_; }

 private:
  const Mesh& m_;
  std::shared_ptr<SortScratch> s_;
};

}  // namespace cube3::mesh::detail
