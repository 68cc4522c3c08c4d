// CRC-32C: dispatch, the portable path and the stream-combining tables.
//
// The hardware path (crc32c_sse42.cpp) runs three CRC chains at once over three kLong-byte
// blocks (the CRC32 instruction has a latency of 3 cycles and a throughput of 1) and joins
// them with shift_long(): crc(A B) = shift(crc(A), |B|) ^ crc(B) for a raw (un-inverted)
// running value. The shift is a linear map on the 32 CRC bits, built once by squaring the
// one-zero-bit operator (as zlib's crc32_combine does) and applied by four table lookups.
#include "cube3/crc32c.hpp"

#include <array>
#include <cstring>

#include "crc32c_tables.hpp"

namespace cube3 {
namespace crc {
namespace {

using Matrix = std::array<uint32_t, 32>;

uint32_t times(const Matrix& m, uint32_t v) {
  uint32_t sum = 0;
  for (int i = 0; v; ++i, v >>= 1)
    if (v & 1) sum ^= m[i];
  return sum;
}

Matrix square(const Matrix& m) {
  Matrix out{};
  for (int i = 0; i < 32; ++i) out[i] = times(m, m[i]);
  return out;
}

struct Tables {
  uint32_t byte[256];
  uint32_t zeros[4][256];  // shift by kLong zero bytes, per byte of the CRC
  Tables() {
    for (uint32_t n = 0; n < 256; ++n) {
      uint32_t c = n;
      for (int k = 0; k < 8; ++k) c = c & 1 ? (c >> 1) ^ kPoly : c >> 1;
      byte[n] = c;
    }
    Matrix op{};  // one zero bit
    op[0] = kPoly;
    for (int i = 1; i < 32; ++i) op[i] = 1u << (i - 1);
    for (size_t bits = 1; bits < 8 * kLong; bits *= 2) op = square(op);  // 8 kLong zero bits
    for (uint32_t n = 0; n < 256; ++n)
      for (int k = 0; k < 4; ++k) zeros[k][n] = times(op, n << (8 * k));
  }
};

const Tables& tables() {
  static const Tables t;
  return t;
}

}  // namespace

uint32_t shift_long(uint32_t c) {
  const auto& z = tables().zeros;
  return z[0][c & 0xff] ^ z[1][(c >> 8) & 0xff] ^ z[2][(c >> 16) & 0xff] ^ z[3][c >> 24];
}

uint32_t bytes_sw(uint32_t c, const unsigned char* p, size_t n) {
  const auto& t = tables().byte;
  for (size_t i = 0; i < n; ++i) c = t[(c ^ p[i]) & 0xff] ^ (c >> 8);
  return c;
}

bool have_sse42() {
#if defined(__x86_64__) || defined(__i386__)
  static const bool ok = __builtin_cpu_supports("sse4.2");
  return ok;
#else
  return false;
#endif
}

// Both entries: the SSE 4.2 loop where the CPU has it, else a copy and the byte table.
uint32_t copy_or_sum(unsigned char* dst, const unsigned char* src, size_t n, uint32_t c) {
  if (have_sse42()) return copy_sse42(dst, src, n, c);
  if (dst) std::memcpy(dst, src, n);
  return ~bytes_sw(~c, src, n);
}

}  // namespace crc

uint32_t crc32c(const void* data, size_t n, uint32_t c) {
  return crc::copy_or_sum(nullptr, static_cast<const unsigned char*>(data), n, c);
}

uint32_t copy_crc32c(void* dst, const void* src, size_t n, uint32_t c) {
  return crc::copy_or_sum(static_cast<unsigned char*>(dst), static_cast<const unsigned char*>(src), n, c);
}

}  // namespace cube3
