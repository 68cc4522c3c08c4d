"""Which reader reads a path: by extension or content for one file; a pattern (slice_%04d.png,
slice_####.png, a glob), a folder or a list of files as an image stack, a DICOM series or a
4D series of volumes (one file or sub-folder per time step)."""
from __future__ import annotations

import glob
import os
import re

import numpy as np

from .dicom import _dicom, _is_dicom_file
from .image_stack import IMAGE_EXTS, _image_stack, _n_subimages
from .mesh_file import _mesh, is_mesh_file
from .nifti import NIFTI_EXTS, _nifti
from .raw import RAW_DTYPES, RAW_EXTS, RawLayout, _raw
from .types import MeshFile, VolumeFile, VolumeFileError, _vec3
from .vtk_formats import VTK_EXTS, _check_nrrd_header, _check_vti_extent, _nrrd_oriented, _pyvista

VOLUME_EXTS = VTK_EXTS + NIFTI_EXTS + RAW_EXTS


def load(path, *, raw: RawLayout | None = None, spacing=None, origin=None,
         scalars: str | None = None) -> VolumeFile | MeshFile:
    """Read any supported volume, series or mesh (see the table in cube3.io's docstring).

    raw: layout of a raw file (required for raw bytes). spacing / origin override what the
    file says (image stacks and raw files have none: default 1 and 0). scalars picks a named
    point array (VTK files). path may also be a pattern: `slice_%04d.png`, `slice_####.png`
    or a glob `steps/*.vti`.
    """
    path = os.fspath(path)
    vf = _dispatch(path, raw, scalars)
    if isinstance(vf, VolumeFile):
        if spacing is not None:
            vf.spacing = _vec3(path, "spacing", spacing, positive=True)
        if origin is not None:
            vf.origin = _vec3(path, "origin", origin)
    return vf


def read_volume(path, raw: RawLayout | None = None) -> tuple[np.ndarray, tuple, tuple]:
    """Return (array (nz, ny, nx), spacing, origin) of a file's first (or only) time step
    (read_volume_file gives its direction and patient frame too)."""
    vf = read_volume_file(path, raw)
    return vf.data, vf.spacing, vf.origin


def read_volume_file(path, raw: RawLayout | None = None) -> VolumeFile:
    """load(), refusing a mesh: a VolumeFile."""
    vf = load(path, raw=raw)
    if isinstance(vf, MeshFile):
        raise VolumeFileError(f"{vf.path}: holds an unstructured mesh, not a regular volume; "
                              "load it with Device.load_mesh")
    return vf


def _dispatch(path: str, raw: RawLayout | None, scalars: str | None):
    if _is_pattern(path):
        return _pattern(path, raw, scalars)
    if not os.path.exists(path):
        raise VolumeFileError(f"{path}: no such file or folder")
    if os.path.isdir(path):
        return _folder(path, raw, scalars)
    low = path.lower()
    if raw is not None:
        return _raw(path, raw)
    if low.endswith(NIFTI_EXTS):
        return _nifti(path)
    if low.endswith(".dcm") or _is_dicom_file(path):
        return _dicom(os.path.dirname(path) or ".")
    if low.endswith((".tif", ".tiff")) and _n_subimages(path) > 1:
        return _image_stack(path, [path], multipage=True)
    if low.endswith(IMAGE_EXTS):
        siblings = _numbered_siblings(path)
        if len(siblings) > 1:
            return _image_stack(path, siblings)
        raise VolumeFileError(f"{path}: a single 2D image is not a volume; give a multi-page TIFF, "
                              "a numbered series (slice_%04d.png) or a folder of slices")
    if low.endswith(RAW_EXTS):
        raise VolumeFileError(f"{path}: raw bytes need their layout: --dims NXxNYxNZ --dtype "
                              f"({'|'.join(RAW_DTYPES)}) [--spacing SX,SY,SZ]")
    if is_mesh_file(path):
        return _mesh(path)
    if low.endswith((".nrrd", ".nhdr")):
        fields = _check_nrrd_header(path)
        if "space" in fields or "space directions" in fields:
            return _nrrd_oriented(path, fields, scalars)
    if low.endswith(".vti"):
        _check_vti_extent(path)
    return _pyvista(path, scalars)


def _is_pattern(path: str) -> bool:
    return not os.path.exists(path) and (bool(re.search(r"%0?\d*d", path)) or "#" in path
                                         or any(c in path for c in "*?["))


def _pattern(path: str, raw, scalars):
    """slice_%04d.png / slice_####.png / glob: the files that match, in numeric order."""
    if re.search(r"%0?\d*d", path) or "#" in path:
        rx = re.escape(path)
        rx = re.sub(r"%0?(\d*)d", lambda m: r"(\d+)", rx)
        rx = re.sub(r"(\\#)+|#+", r"(\\d+)", rx)
        pattern = re.compile(rx + "$")
        folder = os.path.dirname(path) or "."
        if not os.path.isdir(folder):
            raise VolumeFileError(f"{path}: the folder {folder} does not exist")
        files = [os.path.join(folder, f) for f in os.listdir(folder)
                 if pattern.match(os.path.join(os.path.dirname(path), f) if os.path.dirname(path) else f)]
    else:
        files = glob.glob(path)
    files = _natural_sorted(files)
    if not files:
        raise VolumeFileError(f"{path}: no files match")
    return _from_file_list(path, files, raw, scalars)


def _folder(path: str, raw, scalars):
    entries = _natural_sorted(os.path.join(path, f) for f in os.listdir(path) if not f.startswith("."))
    files = [f for f in entries if os.path.isfile(f)]
    if not files:
        subdirs = [f for f in entries if os.path.isdir(f)]
        if subdirs:
            return _series(path, subdirs, raw, scalars)
        raise VolumeFileError(f"{path}: the folder is empty")
    if any(f.lower().endswith(".dcm") for f in files) or _is_dicom_file(files[0]):
        return _dicom(path)
    return _from_file_list(path, files, raw, scalars)


def _from_file_list(path: str, files: list[str], raw, scalars):
    images = [f for f in files if f.lower().endswith(IMAGE_EXTS)]
    volumes = [f for f in files if f.lower().endswith(VOLUME_EXTS) or (raw is not None and f not in images)]
    if images and len(images) >= len(volumes):
        multipage = [f for f in images if f.lower().endswith((".tif", ".tiff")) and _n_subimages(f) > 1]
        if multipage:  # a folder of multi-page TIFFs = a time series of stacks
            return _series(path, multipage, raw, scalars)
        return _image_stack(path, images)
    if volumes:
        return _series(path, volumes, raw, scalars) if len(volumes) > 1 else _dispatch(volumes[0], raw, scalars)
    raise VolumeFileError(f"{path}: found no volume files or image slices among {len(files)} files "
                          f"(volumes: {' '.join(VOLUME_EXTS)}; slices: {' '.join(IMAGE_EXTS)})")


def _series(path: str, files: list[str], raw, scalars) -> VolumeFile:
    """A 4D dataset: one volume per file (or sub-folder), all on step 0's grid."""
    first = _dispatch(files[0], raw, scalars)
    if isinstance(first, MeshFile):
        raise VolumeFileError(f"{path}: time series of meshes are not supported ({files[0]})")
    if first.n_steps != 1:
        raise VolumeFileError(f"{files[0]}: a step of the series {path} is itself 4D")

    def reader(f):
        def read():
            vf = _dispatch(f, raw, scalars)
            if isinstance(vf, MeshFile):
                raise VolumeFileError(f"{f}: holds a mesh, not a volume like step 0 ({files[0]})")
            return vf.data
        return read

    steps = [lambda: first.data] + [reader(f) for f in files[1:]]
    return VolumeFile(path, first.shape, first.dtype, first.spacing, first.origin, steps,
                      first.scalar_name, first.labels, f"series of {first.format}", list(files),
                      direction=first.direction, patient_frame=first.patient_frame)


def _numbered_siblings(path: str) -> list[str]:
    """slice_0007.png -> every slice_NNNN.png beside it (same prefix, suffix and digit count)."""
    folder, base = os.path.split(path)
    m = re.match(r"^(.*?)(\d+)(\D*)$", base)
    if not m:
        return [path]
    prefix, digits, suffix = m.groups()
    rx = re.compile(re.escape(prefix) + rf"\d{{{len(digits)}}}" + re.escape(suffix) + "$")
    return _natural_sorted(os.path.join(folder, f) for f in os.listdir(folder or ".") if rx.match(f))


def _natural_sorted(names) -> list[str]:
    def key(s):
        return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]
    return sorted(names, key=key)
