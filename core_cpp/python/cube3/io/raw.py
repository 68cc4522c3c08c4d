"""Raw bytes: a file of voxels with no header, read with the layout the caller gives (RawLayout)."""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .types import VolumeFile, VolumeFileError, _device_array, _single

RAW_EXTS = (".raw", ".bin", ".dat", ".img8", ".img16")
RAW_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")


@dataclass
class RawLayout:
    """How to read a raw file: dims (nx, ny, nz), a numpy dtype name, byte order, header bytes."""

    dims: tuple[int, int, int]
    dtype: str = "uint8"
    byte_order: str = "little"
    offset: int = 0

    def __post_init__(self):
        dims = tuple(int(d) for d in self.dims)
        if len(dims) != 3 or min(dims) < 1:
            raise ValueError(f"raw dims {self.dims!r} must be three positive integers (nx, ny, nz)")
        if self.dtype not in RAW_DTYPES:
            raise ValueError(f"raw dtype {self.dtype!r} is not one of {', '.join(RAW_DTYPES)}")
        if self.byte_order not in ("little", "big"):
            raise ValueError(f"raw byte order {self.byte_order!r} must be 'little' or 'big'")
        if self.offset < 0:
            raise ValueError(f"raw offset {self.offset} must be >= 0")
        self.dims = dims


def _raw(path: str, layout: RawLayout) -> VolumeFile:
    nx, ny, nz = layout.dims
    dt = np.dtype(layout.dtype).newbyteorder("<" if layout.byte_order == "little" else ">")
    need = nx * ny * nz * dt.itemsize
    size = os.path.getsize(path)
    if size - layout.offset != need:
        hint = ""
        voxels = nx * ny * nz
        if (size - layout.offset) % voxels == 0:
            per = (size - layout.offset) // voxels
            fits = [d for d in RAW_DTYPES if np.dtype(d).itemsize == per]
            if fits:
                hint = f"; that is {per} bytes per voxel: --dtype {' or '.join(fits)}?"
        raise VolumeFileError(f"{path}: holds {size} bytes, but dims {nx}x{ny}x{nz} of {layout.dtype} "
                              f"need {need} (+ offset {layout.offset}){hint}")
    arr = np.fromfile(path, dtype=dt, offset=layout.offset).reshape(nz, ny, nx)
    return _single(path, _device_array(path, arr.astype(dt.newbyteorder("="))), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0),
                   None, "raw")
