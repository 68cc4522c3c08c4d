"""cube3's CRC-32C (the copy + checksum of the ingest path) against google-crc32c on fresh
random data: lengths around the three-stream block size, offsets, continuation."""
import google_crc32c
import numpy as np
import pytest

from cube3._core import copy_crc32c, crc32c

BLOCK = 8192  # crc32c_tables.hpp kLong: the three-stream loop takes 3 x BLOCK at a time


def test_matches_google_crc32c_on_random_data():
    r = np.random.default_rng()
    data = r.integers(0, 256, 6 * BLOCK + 1000, dtype=np.uint8).tobytes()
    sizes = [0, 1, 7, 8, 9, 3 * BLOCK - 1, 3 * BLOCK, 3 * BLOCK + 1, 6 * BLOCK + 3] + \
        r.integers(0, len(data) - 16, 20).tolist()
    for n in sizes:
        off = int(r.integers(0, 9))
        part = memoryview(data)[off:off + n]
        want = google_crc32c.value(part)
        assert crc32c(part) == want, n
        start = int(r.integers(0, 1 << 32))
        assert crc32c(part, start) == google_crc32c.extend(start, part)
        dst = np.full(n + 16, 0xAB, np.uint8)
        assert copy_crc32c(dst[3:3 + n], part) == want
        assert dst[3:3 + n].tobytes() == bytes(part) and dst[:3].tolist() == [0xAB] * 3
        assert dst[3 + n:].tolist() == [0xAB] * 13


def test_copy_into_a_step_buffer_slab():
    r = np.random.default_rng()
    step = np.zeros((10, 33, 17), np.uint16)
    slab = r.integers(0, 65536, (4, 33, 17), dtype=np.uint16)
    wire = slab.tobytes()
    assert copy_crc32c(step[3:7], wire) == google_crc32c.value(wire)
    assert np.array_equal(step[3:7], slab) and not step[:3].any() and not step[7:].any()


def test_refuses_mismatched_or_strided_buffers():
    dst = np.zeros((4, 8), np.uint16)
    with pytest.raises(ValueError, match="bytes"):
        copy_crc32c(dst, b"x" * 63)
    with pytest.raises(ValueError, match="contiguous"):
        copy_crc32c(dst[:, ::2], b"x" * 32)
    with pytest.raises((TypeError, ValueError, BufferError)):
        copy_crc32c(b"y" * 64, b"x" * 64)  # not writable
