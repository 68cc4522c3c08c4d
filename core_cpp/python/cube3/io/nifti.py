"""NIfTI (.nii, .nii.gz) through nibabel: a 3D volume, or a 4D time series read step by step."""
from __future__ import annotations

import os
from typing import Any

import numpy as np

from .types import (
    LABEL_NAME,
    VolumeFile,
    VolumeFileError,
    _device_array,
    _short,
    _vec3,
    label_values,
    oriented_geometry,
)

NIFTI_EXTS = (".nii", ".nii.gz")
TIME_UNITS = {"sec": 1.0, "msec": 1e-3, "usec": 1e-6, "unknown": 1.0}  # xyzt_units -> seconds


def _xyzt_units(header) -> tuple[str, str]:
    """(space, time) unit names of the header; a code nibabel does not know (a corrupt or
    foreign xyzt_units byte: nibabel raises KeyError) reads as unknown, as no code does."""
    if not hasattr(header, "get_xyzt_units"):
        return "unknown", "unknown"
    try:
        space, time = header.get_xyzt_units()
    except KeyError:
        return "unknown", "unknown"
    return str(space), str(time)


def _space_units(header) -> str:
    unit = _xyzt_units(header)[0]
    return {"mm": "mm", "micron": "um", "meter": "m"}.get(unit, "")


def _time_step(header) -> float | None:
    """A 4D file's step in seconds: pixdim[4] in its xyzt_units (unknown: seconds, as nibabel
    writes it); None when the header gives none (0) or the unit is not a time (Hz, ppm)."""
    zooms = header.get_zooms()
    scale = TIME_UNITS.get(_xyzt_units(header)[1])
    if len(zooms) < 4 or scale is None or not float(zooms[3]) > 0:
        return None
    return float(zooms[3]) * scale


def _check_complete(path: str, img, shape) -> None:
    """A series whose last bytes are missing is refused when it is opened: its first steps read
    well, so without this a render of step 0 of a cut-off download said nothing."""
    import gzip

    need = int(img.header.get_data_offset()) + int(np.prod(img.shape)) * img.get_data_dtype().itemsize
    try:
        with (gzip.open if path.lower().endswith(".gz") else open)(path, "rb") as f:
            f.seek(need - 1)
            complete = len(f.read(1)) == 1
    except (OSError, EOFError):
        complete = False
    if not complete:
        dims = "x".join(str(s) for s in shape)
        raise VolumeFileError(f"{path}: truncated: its header's {dims} {img.get_data_dtype()} voxels need {need} "
                              "bytes (uncompressed), and the file ends before that: its last steps are missing")


def _nifti(path: str) -> VolumeFile:
    try:
        import nibabel as nib
    except ImportError as exc:  # a declared dependency; say so if it is missing
        raise VolumeFileError(f"{path}: reading NIfTI needs nibabel (pip install nibabel)") from exc
    try:
        # load() is typed as returning any file-based image; a .nii gives a Nifti1/Nifti2Image.
        img: Any = nib.load(path)
        dataobj = img.dataobj
        shape = tuple(int(s) for s in img.shape)
        zooms = img.header.get_zooms()
        affine = _affine(img)
    except Exception as exc:
        raise VolumeFileError(f"{path}: cannot be read as NIfTI ({_short(exc)})") from exc
    while len(shape) > 3 and shape[-1] == 1:
        shape = shape[:-1]
    if len(shape) == 2:
        shape = shape + (1,)
    if len(shape) not in (3, 4):
        raise VolumeFileError(f"{path}: has {len(shape)} dimensions {shape}; expected 3 (a volume) or 4 (a series)")
    if affine is None:  # no patient frame (NIfTI's method 1): the voxel sizes alone, no rotation
        spacing = _vec3(path, "spacing", [abs(float(z)) or 1.0 for z in zooms[:3]], positive=True)
        origin, direction, frame = (0.0, 0.0, 0.0), None, ""
    else:  # NIfTI's world space is RAS already
        spacing, origin, direction, frame = oriented_geometry(path, affine[:3, :3], affine[:3, 3], np.eye(3))
    intent = str(img.header.get_intent()[0]).lower() if hasattr(img.header, "get_intent") else ""
    n_steps = shape[3] if len(shape) == 4 else 1
    if n_steps > 1:
        _check_complete(path, img, shape)

    def step(t):
        def read():
            try:
                a = np.asanyarray(dataobj[..., t] if len(img.shape) >= 4 else dataobj)
            except Exception as exc:
                raise VolumeFileError(f"{path}: cannot read the voxels of step {t} ({_short(exc)})") from exc
            a = a.reshape(shape[:3])
            return _device_array(path, np.transpose(a, (2, 1, 0)))  # (i, j, k) -> (nz, ny, nx)
        return read

    steps = [step(t) for t in range(n_steps)]
    first = steps[0]()
    vf = VolumeFile(path, first.shape, first.dtype, spacing, origin, steps, None,
                    "label" in intent, "nifti" + ("-4d" if n_steps > 1 else ""),
                    time_step_s=_time_step(img.header) if n_steps > 1 else None, _first=first,
                    direction=tuple(np.asarray(np.eye(3) if direction is None else direction).reshape(9)),
                    patient_frame=frame, units=_space_units(img.header))
    vf.labels = vf.labels or (bool(LABEL_NAME.search(os.path.basename(path))) and label_values(first) is not None)
    return vf


def _affine(img) -> np.ndarray | None:
    """The voxel-to-RAS affine by nibabel's rule: the sform when its code is set (sheared or
    not: cube3 renders sheared grids), else the qform when its code is set, else None (no
    patient frame; nibabel's img.affine would invent a mirrored x for such a file)."""
    hdr = img.header
    sform, scode = hdr.get_sform(coded=True)
    if sform is not None and int(scode) > 0:
        return np.asarray(sform, dtype=np.float64)
    qform, qcode = hdr.get_qform(coded=True)
    if qform is not None and int(qcode) > 0:
        return np.asarray(qform, dtype=np.float64)
    return None
