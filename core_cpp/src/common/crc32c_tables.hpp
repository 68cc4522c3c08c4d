// Shared by crc32c.cpp (portable) and crc32c_sse42.cpp (hardware CRC32 instruction).
#pragma once

#include <cstddef>
#include <cstdint>

namespace cube3::crc {

constexpr uint32_t kPoly = 0x82f63b78u;  // CRC-32C, reflected
constexpr size_t kLong = 8192;           // bytes per stream in the three-stream loop (a power of 2)

// Multiplies a CRC by x^(8 kLong) (appends kLong zero bytes): 4 lookups in Tables::zeros.
uint32_t shift_long(uint32_t crc);
// One byte at a time, the portable way.
uint32_t bytes_sw(uint32_t crc, const unsigned char* p, size_t n);

bool have_sse42();
uint32_t copy_sse42(unsigned char* dst, const unsigned char* src, size_t n, uint32_t crc);  // dst may be null

}  // namespace cube3::crc
