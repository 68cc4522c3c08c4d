// CRC-32C (Castagnoli), as the wire protocol's checksums use it (google-crc32c on the host).
#pragma once

#include <cstddef>
#include <cstdint>

namespace cube3 {

// The CRC-32C of n bytes, continuing from `crc` (0 for a fresh checksum).
uint32_t crc32c(const void* data, size_t n, uint32_t crc = 0);
// Copies n bytes from src to dst (not overlapping) and returns their CRC-32C, reading src
// once: the ingest path checks a slab's checksum while it copies it into the step buffer.
uint32_t copy_crc32c(void* dst, const void* src, size_t n, uint32_t crc = 0);

}  // namespace cube3
