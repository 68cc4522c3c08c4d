"""Reading volumes from files through the real readers (pyvista/VTK)."""
from __future__ import annotations

import os

import numpy as np


class VolumeFileError(ValueError):
    """A file that cannot be read as a volume; the message names the file and the problem."""


def read_volume(path) -> tuple[np.ndarray, tuple, tuple]:
    """Return (array (nz, ny, nx), spacing, origin) from any image file pyvista/VTK reads."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise VolumeFileError(f"{path}: no such file or folder")
    import pyvista as pv

    try:
        ds = pv.read(path)
    except Exception as exc:  # the readers raise many types
        raise VolumeFileError(f"{path}: cannot be read as a volume ({exc})") from exc
    if not isinstance(ds, pv.ImageData):
        raise VolumeFileError(f"{path}: holds a {type(ds).__name__}, not a regular volume (ImageData)")
    names = list(ds.point_data.keys())
    if not names:
        raise VolumeFileError(f"{path}: has no point scalars")
    arr = np.asarray(ds.point_data[ds.active_scalars_name or names[0]])
    if arr.ndim != 1:
        raise VolumeFileError(f"{path}: scalars have {arr.shape[1]} components; expected 1")
    nx, ny, nz = ds.dimensions
    vol = arr.reshape(nz, ny, nx)
    if vol.dtype not in (np.uint8, np.uint16, np.float32):
        if np.issubdtype(vol.dtype, np.integer) and vol.min() >= 0 and vol.max() <= 65535:
            vol = vol.astype(np.uint16)
        else:
            vol = vol.astype(np.float32)
    return np.ascontiguousarray(vol), tuple(ds.spacing), tuple(ds.origin)
