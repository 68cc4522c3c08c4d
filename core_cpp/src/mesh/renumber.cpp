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
  std::vector<Vec3> ctr(n);
  Vec3 lo{INFINITY, INFINITY, INFINITY}, hi{-INFINITY, -INFINITY, -INFINITY};
  for (size_t c = 0; c < n; ++c) {
    Vec3 s{0, 0, 0};
    for (int64_t i = offsets[c]; i < offsets[c + 1]; ++i) s = s + points[size_t(conn[size_t(i)])];
    const int64_t k = offsets[c + 1] - offsets[c];
    ctr[c] = k ? (1.0 / double(k)) * s : s;
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], ctr[c][a]), hi[a] = std::max(hi[a], ctr[c][a]);
  }
  const double ext = std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z});
  const double scale = ext > 0 ? 65535.0 / ext : 0.0;  // one cube: the curve's cells stay cubes
  std::vector<uint64_t> key(n), key2(n);
  std::vector<int32_t> idx(n), idx2(n);
  for (size_t c = 0; c < n; ++c) {
    uint32_t q[3];
    for (int a = 0; a < 3; ++a) q[a] = uint32_t(std::clamp(std::floor((ctr[c][a] - lo[a]) * scale), 0.0, 65535.0));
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

std::vector<int32_t> first_use_point_order(size_t n_points, const std::vector<int64_t>& offsets,
                                           const std::vector<int32_t>& conn, const std::vector<int32_t>& cell_order) {
  std::vector<uint8_t> used(n_points, 0);
  std::vector<int32_t> order;
  order.reserve(n_points);
  for (const int32_t c : cell_order)
    for (int64_t i = offsets[size_t(c)]; i < offsets[size_t(c) + 1]; ++i) {
      const int32_t p = conn[size_t(i)];
      if (!used[size_t(p)]) used[size_t(p)] = 1, order.push_back(p);
    }
  for (size_t p = 0; p < n_points; ++p)
    if (!used[p]) order.push_back(int32_t(p));
  return order;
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
    for (int64_t i = offsets[c]; i < offsets[c + 1]; ++i) lo = std::min(lo, conn[size_t(i)]), hi = std::max(hi, conn[size_t(i)]);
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
