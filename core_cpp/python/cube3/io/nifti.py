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
                    "label" in intent, "nifti" + ("-4d" if n_steps > 1 else ""), _first=first,
                    direction=tuple(np.asarray(np.eye(3) if direction is None else direction).reshape(9)),
                    patient_frame=frame)
    vf.labels = vf.labels or (bool(LABEL_NAME.search(os.path.basename(path))) and label_values(first) is not None)
    return vf


def _affine(img) -> np.ndarray | None:
    """The voxel-to-RAS affine by ITK's rule: the sform when its code is set and it is a rigid
    motion with scaling, else the qform (always rigid) when its code is set, else None (no
    patient frame). nibabel's img.affine would take a sheared sform, which cannot be rendered
    without resampling, and invents a mirrored x for a file with neither."""
    from ..orientation import split_affine

    hdr = img.header
    sform, scode = hdr.get_sform(coded=True)
    if sform is not None and int(scode) > 0:
        try:
            split_affine(sform[:3, :3])
            return np.asarray(sform, dtype=np.float64)
        except ValueError:
            pass
    qform, qcode = hdr.get_qform(coded=True)
    if qform is not None and int(qcode) > 0:
        return np.asarray(qform, dtype=np.float64)
    if sform is not None and int(scode) > 0:
        return np.asarray(sform, dtype=np.float64)  # sheared, and no qform: oriented_geometry says so
    return None
