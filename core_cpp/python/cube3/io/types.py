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

from ..orientation import IDENTITY, as_tuple, world_bounds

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
    # Voxel (i, j, k) is at origin + direction @ (spacing * (i, j, k)) (cube3.orientation): the
    # 9 numbers of the 3x3 direction matrix, row-major. patient_frame is "RAS" when the file
    # places the data in a patient's frame (world +x right, +y anterior, +z superior), else "".
    direction: tuple[float, ...] = as_tuple(IDENTITY)
    patient_frame: str = ""
    units: str = ""  # of spacing and origin, when the file says ("mm", "um", ...)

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
        """World bounds (xmin, xmax, ymin, ymax, zmin, zmax) of the voxel centres."""
        return world_bounds(self.shape, self.spacing, self.origin, self.direction)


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


def _single(path, vol, spacing, origin, name, fmt, direction=None, patient_frame: str = "") -> VolumeFile:
    spacing = _vec3(path, "spacing", spacing, positive=True)
    origin = _vec3(path, "origin", origin)
    named = LABEL_NAME.search(name or "") or LABEL_NAME.search(os.path.basename(os.path.normpath(path)))
    labels = bool(named) and vol.dtype != np.float32 and label_values(vol) is not None
    return VolumeFile(path, vol.shape, vol.dtype, spacing, origin, [lambda: vol], name, labels, fmt, _first=vol,
                      direction=as_tuple(IDENTITY if direction is None else direction), patient_frame=patient_frame)


# Patient frames as files name them, and the matrix that takes their coordinates to RAS world space.
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])
_FRAME_FLIPS = {"R": 1.0, "L": -1.0, "A": 1.0, "P": -1.0, "S": 1.0, "I": -1.0}


def to_ras(frame: str) -> np.ndarray | None:
    """The matrix taking coordinates of a patient frame ('LPS', 'RAS', 'LAS', NRRD's
    'left-posterior-superior' ...) to RAS, or None when `frame` names none."""
    words = frame.strip().lower().split("-")
    letters = "".join(w[0] for w in words) if len(words) == 3 else frame.strip().lower()
    letters = letters.upper()
    axes = ("RL", "AP", "SI")
    if len(letters) != 3 or any(letters[k] not in axes[k] for k in range(3)):
        return None
    return np.diag([_FRAME_FLIPS[c] for c in letters])


def oriented_geometry(path, matrix, origin, frame_to_ras) -> tuple[tuple, tuple, np.ndarray, str]:
    """(spacing, origin, direction, patient_frame) in RAS world space from an index-to-world 3x3
    matrix (columns = one index step along x, y, z) and origin in a file's own frame."""
    from ..orientation import PATIENT_FRAME, split_affine

    flip = np.eye(3) if frame_to_ras is None else frame_to_ras
    try:
        spacing, direction = split_affine(flip @ np.asarray(matrix, dtype=np.float64).reshape(3, 3))
    except ValueError as exc:
        raise VolumeFileError(f"{path}: {exc}") from None
    o = flip @ np.asarray(origin, dtype=np.float64).reshape(3)
    return spacing, _vec3(path, "origin", o), direction, PATIENT_FRAME if frame_to_ras is not None else ""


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
