// Cells along the Morton curve of their centroids, points by first use (renumber.hpp).
#include "mesh/renumber.hpp"

#include <algorithm>
#include <cmath>
#include <cstdlib>

namespace cube3::mesh::detail {
namespace {

// Spreads the low 16 bits of v to every third bit.
uint64_t spread3(uint32_t v) {
  uint64_t x = v & 0xffffu;
  x = (x | (x << 16)) & 0x0000ff0000ffull;
  x = (x | (x << 8)) & 0x00f00f00f00full;
  x = (x | (x << 4)) & 0x0c30c30c30c3ull;
  x = (x | (x << 2)) & 0x249249249249ull;
  return x;
}

}  // namespace

uint64_t morton3(uint32_t x, uint32_t y, uint32_t z) { return spread3(x) | (spread3(y) << 1) | (spread3(z) << 2); }

std::vector<int32_t> morton_cell_order(const std::vector<Vec3>& points, const std::vector<int64_t>& offsets,
                                       const std::vector<int32_t>& conn) {
  const size_t n = offsets.empty() ? 0 : offsets.size() - 1;
  Vec3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (const Vec3& p : points)
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
  const double ext = std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z});
  const double scale = ext > 0 ? 65535.0 / ext : 0.0;  // one cube: the curve's cells stay cubes
  std::vector<uint64_t> key(n), key2(n);
  std::vector<int32_t> idx(n), idx2(n);
  for (size_t c = 0; c < n; ++c) {
    Vec3 s{0, 0, 0};
    for (int64_t i = offsets[c]; i < offsets[c + 1]; ++i) s = s + points[size_t(conn[size_t(i)])];
    const int64_t k = offsets[c + 1] - offsets[c];
    const Vec3 ctr = k ? (1.0 / double(k)) * s : lo;
    uint32_t q[3];
    for (int a = 0; a < 3; ++a) q[a] = uint32_t(std::clamp(std::floor((ctr[a] - lo[a]) * scale), 0.0, 65535.0));
    key[c] = morton3(q[0], q[1], q[2]);
    idx[c] = int32_t(c);
  }
  // LSD radix sort of the 48-bit keys, 12 bits a pass (stable: ties keep the input order);
  // the histograms of all four digits in one pass over the keys.
  constexpr int kBits = 12, kPasses = 4;
  constexpr size_t kBuckets = size_t(1) << kBits;
  std::vector<size_t> count(kPasses * kBuckets, 0);
  for (size_t i = 0; i < n; ++i)
    for (int p = 0; p < kPasses; ++p) ++count[size_t(p) * kBuckets + ((key[i] >> (p * kBits)) & (kBuckets - 1))];
  for (int p = 0; p < kPasses; ++p) {
    size_t* cnt = count.data() + size_t(p) * kBuckets;
    if (std::any_of(cnt, cnt + kBuckets, [n](size_t x) { return x == n; })) continue;  // one digit: nothing to do
    size_t sum = 0;
    for (size_t d = 0; d < kBuckets; ++d) {
      const size_t t = cnt[d];
      cnt[d] = sum, sum += t;
    }
    const int shift = p * kBits;
    for (size_t i = 0; i < n; ++i) {
      const size_t d = cnt[(key[i] >> shift) & (kBuckets - 1)]++;
      key2[d] = key[i], idx2[d] = idx[i];
    }
    key.swap(key2), idx.swap(idx2);
  }
  return idx;
}

FirstUse first_use_renumbering(size_t n_points, const std::vector<int64_t>& offsets, const std::vector<int32_t>& conn,
                               const std::vector<int32_t>& cell_order) {
  FirstUse r;
  r.offsets.assign(cell_order.size() + 1, 0);
  r.conn.resize(conn.size());
  r.point_order.reserve(n_points);
  std::vector<int32_t> id(n_points, -1);  // per input point: its new id
  size_t k = 0;
  for (size_t c = 0; c < cell_order.size(); ++c) {
    const size_t u = size_t(cell_order[c]);
    for (int64_t i = offsets[u]; i < offsets[u + 1]; ++i) {
      const int32_t p = conn[size_t(i)];
      if (id[size_t(p)] < 0) id[size_t(p)] = int32_t(r.point_order.size()), r.point_order.push_back(p);
      r.conn[k++] = id[size_t(p)];
    }
    r.offsets[c + 1] = int64_t(k);
  }
  for (size_t p = 0; p < n_points; ++p)
    if (id[p] < 0) r.point_order.push_back(int32_t(p));
  return r;
}

bool numbering_is_local(size_t n_points, const std::vector<int64_t>& offsets, const std::vector<int32_t>& conn) {
  const size_t n = offsets.empty() ? 0 : offsets.size() - 1;
  if (n < 2) return true;
  const size_t stride = std::max<size_t>(1, n / 65536);  // a sample of the cells
  std::vector<int64_t> span, step;
  span.reserve(n / stride + 1), step.reserve(n / stride + 1);
  auto lowest = [&](size_t c) {
    int32_t lo = conn[size_t(offsets[c])];
    for (int64_t i = offsets[c]; i < offsets[c + 1]; ++i) lo = std::min(lo, conn[size_t(i)]);
    return lo;
  };
  for (size_t c = 0; c + 1 < n; c += stride) {
    int32_t lo = conn[size_t(offsets[c])], hi = lo;
    for (int64_t i = offsets[c]; i < offsets[c + 1]; ++i)
      lo = std::min(lo, conn[size_t(i)]), hi = std::max(hi, conn[size_t(i)]);
    span.push_back(hi - lo);
    step.push_back(std::abs(int64_t(lowest(c + 1)) - lo));
  }
  auto median = [](std::vector<int64_t>& v) {
    std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  const double bound = std::max(64.0, 4.0 * std::cbrt(double(n_points) * double(n_points)));
  return double(median(span)) <= bound && double(median(step)) <= bound;
}

std::vector<int32_t> inverse_permutation(const std::vector<int32_t>& order) {
  std::vector<int32_t> inv(order.size());
  for (size_t i = 0; i < order.size(); ++i) inv[size_t(order[i])] = int32_t(i);
  return inv;
}

}  // namespace cube3::mesh::detail
