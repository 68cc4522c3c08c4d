"""What cube3.io returns and the checks every reader applies to the array it read.

VolumeFile (a volume or a 4D series), MeshFile (an unstructured grid), VolumeFileError (every
load error, its message starting with the file); _single makes a one-step VolumeFile from an
array, converting it with _device_array and checking spacing / origin with _vec3; label_values
and LABEL_NAME decide whether the scalars look like a label (segmentation) volume.
"""
from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

LABEL_NAME = re.compile(r"label|tissue|segment|mask|parcel|atlas", re.IGNORECASE)


class VolumeFileError(ValueError):
    """A file that cannot be read as a volume; the message names the file and the problem."""


@dataclass
class VolumeFile:
    """A volume read from disk: one or more time steps on one grid.

    steps[t]() returns step t as a (nz, ny, nx) uint8/uint16/float32 array (read on demand,
    so a long 4D folder is not held in memory at once); time_step_s is the time between steps
    when the file records it. `labels` says the scalars look like a
    label (segmentation) volume: integer values named like labels, or from a label file.
    """

    path: str
    shape: tuple[int, int, int]
    dtype: np.dtype
    spacing: tuple[float, float, float]
    origin: tuple[float, float, float]
    steps: list[Callable[[], np.ndarray]]
    scalar_name: str | None = None
    labels: bool = False
    format: str = ""
    step_names: list[str] = field(default_factory=list)
    time_step_s: float | None = None  # seconds between steps when the file says (NIfTI: the TR), else None
    _first: np.ndarray | None = None

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def data(self) -> np.ndarray:
        """The first time step."""
        if self._first is None:
            self._first = self.step(0)
        return self._first

    def step(self, t: int) -> np.ndarray:
        if not 0 <= t < len(self.steps):
            raise VolumeFileError(f"{self.path}: time step {t} is out of range 0..{len(self.steps) - 1}")
        if t == 0 and self._first is not None:
            return self._first
        arr = self.steps[t]()
        where = self.step_names[t] if t < len(self.step_names) else f"{self.path} step {t}"
        if arr.shape != self.shape:
            raise VolumeFileError(f"{where}: shape {arr.shape} differs from step 0's {self.shape}")
        return arr

    @property
    def bounds(self) -> tuple[float, ...]:
        nz, ny, nx = self.shape
        o, s = self.origin, self.spacing
        return (o[0], o[0] + s[0] * (nx - 1), o[1], o[1] + s[1] * (ny - 1), o[2], o[2] + s[2] * (nz - 1))


@dataclass
class MeshFile:
    """An unstructured grid (tetrahedra, pyramids, wedges, bricks) for cube3.mesh."""

    path: str
    grid: object  # pyvista.UnstructuredGrid


def label_values(data: np.ndarray, limit: int = 256) -> np.ndarray | None:
    """The distinct values of an integer volume with at most `limit` of them, else None."""
    if not np.issubdtype(data.dtype, np.integer) and not np.all(data == np.round(data)):
        return None
    vals = np.unique(data)
    return vals if vals.size <= limit else None


def _single(path, vol, spacing, origin, name, fmt) -> VolumeFile:
    spacing = _vec3(path, "spacing", spacing, positive=True)
    origin = _vec3(path, "origin", origin)
    named = LABEL_NAME.search(name or "") or LABEL_NAME.search(os.path.basename(os.path.normpath(path)))
    labels = bool(named) and vol.dtype != np.float32 and label_values(vol) is not None
    return VolumeFile(path, vol.shape, vol.dtype, spacing, origin, [lambda: vol], name, labels, fmt, _first=vol)


def _device_array(path: str, vol: np.ndarray) -> np.ndarray:
    """To a dtype the device holds: uint8/uint16/float32 stay; other integers that fit in
    0..65535 become uint16; everything else float32. Non-finite values are an error."""
    vol = np.asarray(vol)
    if vol.dtype == np.bool_:
        vol = vol.astype(np.uint8)
    if vol.dtype not in (np.uint8, np.uint16, np.float32):
        if vol.dtype.kind in "ui" and vol.size and vol.min() >= 0 and vol.max() <= 65535:
            vol = vol.astype(np.uint8 if vol.max() <= 255 and vol.dtype.itemsize == 1 else np.uint16)
        elif vol.dtype.kind in "uif":
            vol = vol.astype(np.float32)
        else:
            raise VolumeFileError(f"{path}: voxel type {vol.dtype} is not a scalar number type")
    vol = vol.astype(np.dtype(vol.dtype.name), copy=False)  # native byte order, canonical dtype
    if vol.ndim != 3 or min(vol.shape) < 1:
        raise VolumeFileError(f"{path}: voxel array has shape {vol.shape}; expected (nz, ny, nx), none empty")
    if vol.dtype == np.float32:
        bad = ~np.isfinite(vol)
        if bad.any():
            k, j, i = np.argwhere(bad)[0]
            raise VolumeFileError(f"{path}: {int(bad.sum())} voxels are NaN or infinite (first at x={i}, y={j}, z={k})")
    return np.ascontiguousarray(vol)


def _vec3(path, name, value, positive=False) -> tuple[float, float, float]:
    try:
        v = tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise VolumeFileError(f"{path}: {name} {value!r} is not three numbers") from None
    if len(v) != 3 or not all(np.isfinite(v)):
        raise VolumeFileError(f"{path}: {name} {value!r} is not three finite numbers")
    if positive and min(v) <= 0:
        raise VolumeFileError(f"{path}: {name} {v} must be positive")
    return (v[0], v[1], v[2])


def _short(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:300]
