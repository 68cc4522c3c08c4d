// The preliminary sort of the NNS method (the list H by rear-most Z): an
// order-preserving integer key of a double and a stable LSD radix sort.
#pragma once

#include <cstdint>
#include <cstring>
#include <vector>

namespace cube3::mesh::detail {

// Order-preserving map of a double to an unsigned key.
inline uint64_t sort_key(double v) {
  uint64_t u;
  std::memcpy(&u, &v, 8);
  return (u & 0x8000000000000000ull) ? ~u : (u | 0x8000000000000000ull);
}

// The indices 0..n-1 of `keys` in ascending key order (stable: equal keys keep their
// order; LSD radix sort, 16-bit digits, 11-bit ones for fewer than 65536 keys).
std::vector<int32_t> radix_order(const std::vector<uint64_t>& keys);

}  // namespace cube3::mesh::detail
