// The screen-space grid of bins through which the sorts find the candidate pairs: each
// bin lists the ranks (in H, or among the tested cells) of the cells whose screen box
// meets it, ascending.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "mesh/pair_tests.hpp"

namespace cube3::mesh::detail {

struct Bins {
  double ox = 0, oy = 0, inv = 1;
  int nx = 1, ny = 1;
  std::vector<int64_t> start;  // nx * ny + 1
  std::vector<int32_t> rank;   // ranks, ascending within a bin
  // Per entry of rank (fill_nearest_first): its cell's first bin (Box::bx0, by0), so
  // that the pairs seen again in a later bin are skipped without reading the cell's box.
  std::vector<std::array<int32_t, 2>> first;
  // Per entry (fill_nearest_first): its cell's nearest screen Z (Box::front), descending
  // within a bin.
  std::vector<double> front;
  std::vector<int64_t> at;  // fill's cursors (kept for reuse)
  int bx(double x) const { return std::clamp(int(std::floor((x - ox) * inv)), 0, nx - 1); }
  int by(double y) const { return std::clamp(int(std::floor((y - oy) * inv)), 0, ny - 1); }
  size_t count() const { return size_t(nx) * size_t(ny); }
  // Bins over [x0, x1] x [y0, y1] for `count` cells of summed extent `ext`: about a mean
  // extent wide, at most ~8 bins per cell; `start` sized, still zero.
  void fit(double x0, double x1, double y0, double y1, double ext, size_t count, double scale) {
    double s = std::max(ext / double(count), 1e-12 * scale);
    const double W = std::max(x1 - x0, s), H = std::max(y1 - y0, s);
    while ((W / s + 1) * (H / s + 1) > 8.0 * double(count) + 16) s *= 1.25;
    ox = x0, oy = y0, inv = 1.0 / s;
    nx = int(W / s) + 1, ny = int(H / s) + 1;
    start.assign(size_t(nx) * size_t(ny) + 1, 0);
  }
  // fn(bin, column, row) for every bin that box b meets, row by row.
  template <typename Fn>
  void for_bins(const Box& b, Fn&& fn) const {
    const int xa = bx(b.x0), xb = bx(b.x1), ya = by(b.y0), yb = by(b.y1);
    for (int y = ya; y <= yb; ++y)
      for (int x = xa; x <= xb; ++x) fn(size_t(y) * size_t(nx) + size_t(x), x, y);
  }
  // Lists the ranks r in [r0, r1) with keep(r) in the bins their boxes meet (after fit).
  template <typename Keep>
  void fill(const ListH& H, size_t r0, size_t r1, Keep&& keep) {
    fill_from(H, false, [&](auto&& fn) {
      for (size_t r = r0; r < r1; ++r)
        if (keep(r)) fn(int32_t(r));
    });
  }
  // Lists the ranks in `order` (by front descending, the nearest first), so that each bin lists
  // its cells nearest first, with their first bins in `first` and fronts in `front` (after
  // mark_first_bins): a scan of a bin may stop at the first cell wholly behind the one it looks
  // from.
  void fill_nearest_first(const ListH& H, const std::vector<int32_t>& order) {
    fill_from(H, true, [&](auto&& fn) {
      for (const int32_t r : order) fn(r);
    });
  }
  // Records in every box of H[r0, r1) its first bin (the pairs are counted there once).
  void mark_first_bins(ListH& H, size_t r0, size_t r1) const {
    for (size_t r = r0; r < r1; ++r) H.b[r].bx0 = bx(H.b[r].x0), H.b[r].by0 = by(H.b[r].y0);
  }
  // Whether (x, y) is the first bin that boxes p and q share (p's first bin is (xa, ya)).
  static bool first_shared(int xa, int ya, const Box& q, int x, int y) {
    return std::max(xa, q.bx0) == x && std::max(ya, q.by0) == y;
  }
  // The same with q's first bin (qx0, qy0).
  static bool first_shared(int xa, int ya, int32_t qx0, int32_t qy0, int x, int y) {
    return std::max(xa, qx0) == x && std::max(ya, qy0) == y;
  }

 private:
  // The counting sort behind both fills: each_rank(fn) calls fn(rank) for every rank to list,
  // in the order each bin is to list them (twice: counts, then places); with_boxes: also each
  // entry's first bin and front.
  template <typename EachRank>
  void fill_from(const ListH& H, bool with_boxes, EachRank&& each_rank) {
    each_rank([&](int32_t r) { for_bins(H.b[size_t(r)], [&](size_t bin, int, int) { ++start[bin + 1]; }); });
    const size_t nb = count();
    for (size_t k = 0; k < nb; ++k) start[k + 1] += start[k];
    rank.resize(size_t(start[nb]));
    first.resize(with_boxes ? rank.size() : 0);
    front.resize(with_boxes ? rank.size() : 0);
    at.assign(start.begin(), start.end() - 1);
    each_rank([&](int32_t r) {
      const Box& b = H.b[size_t(r)];
      for_bins(b, [&](size_t bin, int, int) {
        const size_t k = size_t(at[bin]++);
        rank[k] = r;
        if (with_boxes) first[k] = {b.bx0, b.by0}, front[k] = b.front;
      });
    });
  }
};

}  // namespace cube3::mesh::detail
