// CRC-32C with the SSE 4.2 CRC32 instruction, optionally copying what it reads (see crc32c.cpp).
#include <nmmintrin.h>

#include <cstring>

#include "crc32c_tables.hpp"

namespace cube3::crc {

namespace {
inline uint64_t load(const unsigned char* p) {
  uint64_t v;
  std::memcpy(&v, p, 8);
  return v;
}
inline void store(unsigned char* d, uint64_t v) {
  if (d) std::memcpy(d, &v, 8);
}
}  // namespace

uint32_t copy_sse42(unsigned char* dst, const unsigned char* src, size_t n, uint32_t crc) {
  uint64_t c0 = ~crc;
  while (n >= 3 * kLong) {  // three chains over blocks A, B, C, joined: crc(ABC)
    uint64_t c1 = 0, c2 = 0;
    for (size_t i = 0; i < kLong; i += 8) {
      const uint64_t a = load(src + i), b = load(src + kLong + i), d = load(src + 2 * kLong + i);
      c0 = _mm_crc32_u64(c0, a);
      c1 = _mm_crc32_u64(c1, b);
      c2 = _mm_crc32_u64(c2, d);
      if (dst) {
        store(dst + i, a);
        store(dst + kLong + i, b);
        store(dst + 2 * kLong + i, d);
      }
    }
    c0 = shift_long(uint32_t(c0)) ^ uint32_t(c1);
    c0 = shift_long(uint32_t(c0)) ^ uint32_t(c2);
    src += 3 * kLong;
    if (dst) dst += 3 * kLong;
    n -= 3 * kLong;
  }
  for (; n >= 8; n -= 8, src += 8) {
    const uint64_t v = load(src);
    c0 = _mm_crc32_u64(c0, v);
    store(dst, v);
    if (dst) dst += 8;
  }
  uint32_t c = uint32_t(c0);
  for (; n; --n, ++src) {
    c = _mm_crc32_u8(c, *src);
    if (dst) *dst++ = *src;
  }
  return ~c;
}

}  // namespace cube3::crc
