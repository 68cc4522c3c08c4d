"""DICOM through pydicom: recognising a DICOM file, and reading a folder's series as a volume."""
from __future__ import annotations

import os

import numpy as np

from .types import LPS_TO_RAS, VolumeFile, VolumeFileError, _device_array, _short, _single, oriented_geometry


def _is_dicom_file(path: str) -> bool:
    try:
        with open(path, "rb") as f:
            f.seek(128)
            return f.read(4) == b"DICM"
    except OSError:
        return False


def _dicom(folder: str) -> VolumeFile:
    """A DICOM series: the slices of the largest series in the folder, sorted along the slice
    normal (ImagePositionPatient . (row x col direction)), with RescaleSlope/Intercept applied."""
    try:
        import pydicom
    except ImportError as exc:
        raise VolumeFileError(f"{folder}: reading DICOM needs pydicom (pip install pydicom)") from exc
    files = [os.path.join(folder, f) for f in sorted(os.listdir(folder))]
    files = [f for f in files if os.path.isfile(f) and (f.lower().endswith(".dcm") or _is_dicom_file(f))]
    if not files:
        raise VolumeFileError(f"{folder}: holds no DICOM files")
    series: dict[str, list] = {}
    for f in files:
        try:
            ds = pydicom.dcmread(f, stop_before_pixels=True)
        except Exception as exc:
            raise VolumeFileError(f"{f}: is not a readable DICOM file ({_short(exc)})") from exc
        series.setdefault(str(getattr(ds, "SeriesInstanceUID", "")), []).append((f, ds))
    slices = max(series.values(), key=len)
    if len(slices) < 2:
        raise VolumeFileError(f"{folder}: the DICOM series has {len(slices)} slice; a volume needs 2 or more")
    ds0 = slices[0][1]
    iop: np.ndarray | None = None
    try:
        iop = np.asarray(ds0.ImageOrientationPatient, dtype=float)
        normal = np.cross(iop[:3], iop[3:])
        keys = [float(np.dot(normal, np.asarray(ds.ImagePositionPatient, float))) for _, ds in slices]
    except AttributeError:
        iop = None
        keys = [float(getattr(ds, "InstanceNumber", i)) for i, (_, ds) in enumerate(slices)]
    order = np.argsort(keys)
    slices = [slices[i] for i in order]
    positions = np.asarray(keys)[order]
    rows, cols = int(ds0.Rows), int(ds0.Columns)
    for f, ds in slices:
        if (int(ds.Rows), int(ds.Columns)) != (rows, cols):
            raise VolumeFileError(f"{f}: slice is {ds.Rows}x{ds.Columns}; the series' first slice is {rows}x{cols}")
    dz = np.diff(positions)
    if np.any(np.abs(dz) < 1e-9):
        raise VolumeFileError(f"{folder}: two slices share one position ({positions[int(np.argmin(np.abs(dz)))]:.3f})")
    sz = float(np.median(dz)) if dz.size and np.any(dz) else float(getattr(ds0, "SliceThickness", 1.0) or 1.0)
    psp = [float(v) for v in getattr(ds0, "PixelSpacing", (1.0, 1.0))]
    planes = []
    for f, _ in slices:
        try:
            ds = pydicom.dcmread(f)
            px = ds.pixel_array.astype(np.float64 if "RescaleSlope" in ds else ds.pixel_array.dtype)
        except Exception as exc:
            raise VolumeFileError(f"{f}: cannot decode the pixel data ({_short(exc)})") from exc
        slope, inter = float(getattr(ds, "RescaleSlope", 1) or 1), float(getattr(ds, "RescaleIntercept", 0) or 0)
        planes.append(px * slope + inter if (slope, inter) != (1.0, 0.0) else px)
    # DICOM rows run down the patient's column direction: row r is at y = r * spacing (no flip).
    vol = _device_array(folder, np.stack(planes))
    origin = tuple(float(v) for v in getattr(slices[0][1], "ImagePositionPatient", (0, 0, 0)))
    name = str(getattr(ds0, "Modality", "")) or None
    if iop is None:
        return _single(folder, vol, (psp[1], psp[0], abs(sz)), origin, name, "dicom")
    # ImageOrientationPatient: the patient (LPS) directions of a row (x) and a column (y); the
    # slices go along their cross product (z), sorted above. World space is RAS (cube3.orientation).
    unit = normal / np.linalg.norm(normal)
    steps = np.column_stack([iop[:3] * psp[1], iop[3:] * psp[0], _slice_step(slices, unit, sz)])
    spacing, origin, direction, frame = oriented_geometry(folder, steps, origin, LPS_TO_RAS)
    vf = _single(folder, vol, spacing, origin, name, "dicom", direction, frame)
    vf.units = "mm"  # DICOM's patient coordinates are in mm
    return vf


def _slice_step(slices, unit: np.ndarray, sz: float, tolerance_deg: float = 0.5) -> np.ndarray:
    """The index step along z in patient space: one slice spacing along the normal, or, where
    the slices also step sideways by more than tolerance_deg (a tilted CT gantry), the mean
    step from the first slice's ImagePositionPatient to the last's: a sheared grid, rendered
    as it is (cube3.orientation)."""
    first = np.asarray(slices[0][1].ImagePositionPatient, float)
    last = np.asarray(slices[-1][1].ImagePositionPatient, float)
    step = (last - first) / (len(slices) - 1)
    length = float(np.linalg.norm(step))
    if not length > 0:
        return unit * abs(sz)
    tilt = float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(step, unit))) / length))))
    return step if tilt > tolerance_deg else unit * abs(sz)
