"""CRC-32C on the device's SIMD path: copy a slab into a step buffer and checksum it in one
pass with the GIL released (the C++ is core_cpp/src/common/crc32c*.cpp)."""
from __future__ import annotations

import numpy as np

from . import _core


def copy_crc32c(dst: np.ndarray, src) -> int:
    """Copy the bytes of `src` (a bytes-like object) into `dst` (a C-contiguous array of the
    same byte size) and return their CRC-32C."""
    return int(_core.copy_crc32c(dst.data, src))
