// The radix presort; see presort.hpp.
#include "mesh/presort.hpp"

#include <algorithm>

namespace cube3::mesh::detail {

std::vector<int32_t> radix_order(const std::vector<uint64_t>& keys) {
  const size_t n = keys.size();
  std::vector<int32_t> a(n), b(n);
  for (size_t i = 0; i < n; ++i) a[i] = int32_t(i);
  std::vector<size_t> cnt(65537);
  for (int pass = 0; pass < 4; ++pass) {
    const int sh = 16 * pass;
    std::fill(cnt.begin(), cnt.end(), 0);
    for (size_t i = 0; i < n; ++i) ++cnt[((keys[i] >> sh) & 0xffff) + 1];
    if (cnt[1 + ((keys[0] >> sh) & 0xffff)] == n) continue;  // all equal in this digit
    for (size_t k = 1; k < cnt.size(); ++k) cnt[k] += cnt[k - 1];
    for (size_t i = 0; i < n; ++i) {
      const int32_t e = a[i];
      b[cnt[(keys[e] >> sh) & 0xffff]++] = e;
    }
    a.swap(b);
  }
  return a;
}

}  // namespace cube3::mesh::detail
