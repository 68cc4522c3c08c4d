// The radix presort; see presort.hpp.
#include "mesh/presort.hpp"

#include <algorithm>

namespace cube3::mesh::detail {

std::vector<int32_t> radix_order(const std::vector<uint64_t>& keys) {
  const size_t n = keys.size();
  std::vector<int32_t> a(n), b(n);
  for (size_t i = 0; i < n; ++i) a[i] = int32_t(i);
  if (n == 0) return a;
  // 16-bit digits for long lists; 11-bit ones below 65536 keys, whose passes would otherwise
  // be mostly the clearing and summing of 65536 counters.
  const int bits = n >= 65536 ? 16 : 11;
  const uint64_t mask = (uint64_t(1) << bits) - 1;
  std::vector<size_t> cnt(size_t(mask) + 2);
  for (int sh = 0; sh < 64; sh += bits) {
    std::fill(cnt.begin(), cnt.end(), 0);
    for (size_t i = 0; i < n; ++i) ++cnt[((keys[i] >> sh) & mask) + 1];
    if (cnt[1 + ((keys[0] >> sh) & mask)] == n) continue;  // all equal in this digit
    for (size_t k = 1; k < cnt.size(); ++k) cnt[k] += cnt[k - 1];
    for (size_t i = 0; i < n; ++i) {
      const int32_t e = a[i];
      b[cnt[(keys[e] >> sh) & mask]++] = e;
    }
    a.swap(b);
  }
  return a;
}

}  // namespace cube3::mesh::detail
