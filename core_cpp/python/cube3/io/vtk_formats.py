"""VTK's formats through pyvista: .vti .vtk .vtr .nrrd .nhdr .mha .mhd.

_pyvista reads a file (an ImageData volume, a RectilinearGrid resampled onto a uniform grid by
_rectilinear, or an UnstructuredGrid as a MeshFile) and takes its point scalars (_point_scalars).
_check_nrrd_header and _check_vti_extent refuse headers that would crash or hang VTK's readers.
"""
from __future__ import annotations

import os
import re

import numpy as np

from .types import (
    LPS_TO_RAS,
    MeshFile,
    VolumeFile,
    VolumeFileError,
    _device_array,
    _short,
    _single,
    oriented_geometry,
    to_ras,
)

VTK_EXTS = (".vti", ".vtk", ".vtr", ".nrrd", ".nhdr", ".mha", ".mhd")


def _pyvista(path: str, scalars: str | None):
    import pyvista as pv

    try:
        ds = pv.read(path)
    except Exception as exc:  # the VTK readers raise many types
        raise VolumeFileError(f"{path}: cannot be read as a volume ({_short(exc)})") from exc
    if ds is None:
        raise VolumeFileError(f"{path}: the reader returned nothing (unknown or corrupt file)")
    if isinstance(ds, pv.UnstructuredGrid):
        return MeshFile(path, ds)
    if isinstance(ds, pv.RectilinearGrid):
        return _rectilinear(path, ds, scalars)
    if not isinstance(ds, pv.ImageData):
        raise VolumeFileError(f"{path}: holds a {type(ds).__name__}, not a regular volume (ImageData, "
                              "RectilinearGrid) or an unstructured mesh")
    name, arr = _point_scalars(path, ds, scalars)
    nx, ny, nz = ds.dimensions
    vol = _device_array(path, arr.reshape(nz, ny, nx))
    fmt = os.path.splitext(path)[1].lstrip(".").lower()
    if fmt in ("mha", "mhd"):
        geometry = _metaimage_geometry(path)
        if geometry is not None:
            spacing, origin, direction, frame = geometry
            return _single(path, vol, spacing, origin, name, fmt, direction, frame)
    # vtkImageData's direction matrix (VTK keeps no patient frame): columns are the axes' directions.
    direction = np.asarray(getattr(ds, "direction_matrix", np.eye(3)), dtype=np.float64)
    spacing, origin = ds.spacing, ds.origin
    if not np.array_equal(direction, np.eye(3)):
        spacing, origin, direction, _ = oriented_geometry(path, direction * np.asarray(spacing), origin, None)
    return _single(path, vol, spacing, origin, name, fmt, direction)


def _metaimage_geometry(path: str):
    """(spacing, origin, direction, patient_frame) of a MetaImage (.mha/.mhd) header that has a
    TransformMatrix, else None. MetaIO lists the direction of each axis in turn (ITK's direction
    matrix column by column; VTK's reader takes them as rows). A file with an AnatomicalOrientation
    code (ITK writes one, e.g. RAI) is in ITK's LPS patient frame, which becomes RAS world space;
    VTK's writer says '???': no patient frame, and the coordinates are taken as they are."""
    with open(path, "rb") as f:
        head = f.read(65536)
    fields = {}
    for line in head.split(b"\n"):
        key, sep, value = line.decode("latin-1").partition("=")
        if not sep:
            continue
        key = key.strip().lower()
        fields[key] = value.strip()
        if key == "elementdatafile":
            break
    matrix = next((fields[k] for k in ("transformmatrix", "rotation", "orientation") if k in fields), None)
    code = fields.get("anatomicalorientation", "").upper()
    anatomical = len(code) == 3 and sorted(code) != sorted("???") and all(
        sum(c in pair for c in code) == 1 for pair in ("RL", "AP", "SI"))
    if matrix is None and not anatomical:
        return None
    try:
        axes = np.asarray([float(v) for v in (matrix or "1 0 0 0 1 0 0 0 1").split()]).reshape(3, 3)
        spacing = [float(v) for v in fields.get("elementspacing", fields.get("elementsize", "1 1 1")).split()]
        origin = [float(v) for v in next((fields[k] for k in ("offset", "origin", "position") if k in fields),
                                         "0 0 0").split()]
    except ValueError:
        raise VolumeFileError(f"{path}: MetaImage TransformMatrix / ElementSpacing / Offset are not 9, 3 and 3 "
                              "numbers") from None
    if len(spacing) != 3 or len(origin) != 3:
        raise VolumeFileError(f"{path}: MetaImage ElementSpacing {spacing} / Offset {origin} are not 3 numbers each")
    return oriented_geometry(path, axes.T * np.asarray(spacing), origin, LPS_TO_RAS if anatomical else None)


def _nrrd_oriented(path: str, fields: dict, scalars: str | None) -> VolumeFile:
    """A NRRD file in a patient or world space (its `space` and `space directions` fields),
    read by pynrrd, the format's own library: vtkNrrdReader misreads such files (it takes the
    first axis for components). `space directions` gives each axis' step as a vector."""
    try:
        import nrrd
    except ImportError as exc:
        raise VolumeFileError(f"{path}: reading an oriented NRRD needs pynrrd (pip install pynrrd)") from exc
    try:
        data, header = nrrd.read(path, index_order="C")
    except Exception as exc:  # pynrrd raises NRRDError, ValueError, OSError, ...
        raise VolumeFileError(f"{path}: cannot be read as NRRD ({_short(exc)})") from exc
    if data.ndim != 3:
        raise VolumeFileError(f"{path}: NRRD data has {data.ndim} axes {data.shape[::-1]}; a volume has 3")
    dirs = header.get("space directions")
    frame = to_ras(str(header.get("space", "")))
    if dirs is None:
        dirs = np.diag([float(v) for v in header.get("spacings", (1.0, 1.0, 1.0))])
    dirs = np.asarray(dirs, dtype=np.float64)
    if dirs.shape != (3, 3) or not np.all(np.isfinite(dirs)):
        raise VolumeFileError(f"{path}: NRRD space directions {dirs.tolist()} are not three 3D vectors")
    origin = np.asarray(header.get("space origin", (0.0, 0.0, 0.0)), dtype=np.float64)
    spacing, origin_ras, direction, patient = oriented_geometry(path, dirs.T, origin, frame)
    vol = _device_array(path, data)
    vf = _single(path, vol, spacing, origin_ras, scalars, "nrrd", direction, patient)
    units = header.get("space units")
    vf.units = str(units[0]) if units is not None and len(units) else ""
    return vf


NRRD_TYPES = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float", "double",
              "signed char", "uchar", "unsigned char", "short", "short int", "signed short", "signed short int",
              "ushort", "unsigned short", "unsigned short int", "int", "signed int", "uint", "unsigned int",
              "longlong", "long long", "long long int", "signed long long", "signed long long int", "ulonglong",
              "unsigned long long", "unsigned long long int", "int8_t", "uint8_t", "int16_t", "uint16_t",
              "int32_t", "uint32_t", "int64_t", "uint64_t", "block"}
NRRD_ENCODINGS = {"raw", "txt", "text", "ascii", "hex", "gz", "gzip", "bz2", "bzip2"}


def _check_nrrd_header(path: str) -> dict:
    """The fields vtkNrrdReader trusts, checked first: it aborts the process on a non-numeric
    `dimension` and loops forever when `dimension`/`sizes` are missing (found by
    tests/test_fuzz_readers.py), so a damaged header must not reach it."""
    with open(path, "rb") as f:
        head = f.read(65536)
    lines = head.split(b"\n")
    if not lines[0].startswith(b"NRRD000") or len(lines[0].rstrip(b"\r")) != 8 or not lines[0][7:8].isdigit():
        raise VolumeFileError(f"{path}: not a NRRD file (the first line must be NRRD000N)")
    fields = {}
    for line in lines[1:]:
        line = line.rstrip(b"\r")
        if not line:
            break
        if line.startswith(b"#"):
            continue
        if any(c < 0x20 or c > 0x7E for c in line if c != 0x09):
            raise VolumeFileError(f"{path}: NRRD header line {line[:60]!r} has non-ASCII bytes")
        key, sep, value = line.decode("ascii").partition(":")
        if not sep:
            raise VolumeFileError(f"{path}: NRRD header line {line[:60]!r} is not 'field: value'")
        if value.startswith("="):
            continue  # a key:=value pair (free-form metadata)
        if not value.startswith(" "):
            # The NRRD format separates a field from its value with ': ' exactly; vtkNrrdReader
            # crashes on 'dimension:<TAB>3' (a fuzzed header, seed 2570993405), so refuse it here.
            raise VolumeFileError(f"{path}: NRRD header line {line[:60]!r} is not 'field: value' "
                                  "(NRRD separates a field from its value with ': ')")
        fields[key.strip().lower()] = value.strip()
    else:
        raise VolumeFileError(f"{path}: NRRD header does not end (no blank line in its first 64 KiB)")
    for key in ("type", "dimension", "sizes", "encoding"):
        if key not in fields:
            raise VolumeFileError(f"{path}: NRRD header has no '{key}' field")
    if fields["type"].lower() not in NRRD_TYPES:
        raise VolumeFileError(f"{path}: NRRD type {fields['type']!r} is not a known type")
    if fields["encoding"].lower() not in NRRD_ENCODINGS:
        raise VolumeFileError(f"{path}: NRRD encoding {fields['encoding']!r} is not a known encoding")
    try:
        dim = int(fields["dimension"])
        sizes = [int(v) for v in fields["sizes"].split()]
    except ValueError:
        raise VolumeFileError(f"{path}: NRRD dimension {fields['dimension']!r} / sizes {fields['sizes']!r} "
                              "must be integers") from None
    if not 1 <= dim <= 16 or len(sizes) != dim or min(sizes) < 1:
        raise VolumeFileError(f"{path}: NRRD dimension {dim} with sizes {sizes}: expected that many sizes, "
                              "each >= 1")
    return fields


def _check_vti_extent(path: str) -> None:
    """vtkXMLImageDataReader allocates WholeExtent's voxels before reading them and aborts the
    process when that fails (std::bad_alloc; an extent of 10^9 found by
    tests/test_fuzz_readers.py): refuse an extent larger than this machine's memory first."""
    with open(path, "rb") as f:
        head = f.read(65536)
    m = re.search(rb'WholeExtent\s*=\s*"([^"]*)"', head)
    if m is None:
        return  # not an ImageData header VTK will allocate from; its reader reports the problem
    try:
        ext = [int(v) for v in m.group(1).split()]
    except ValueError:
        raise VolumeFileError(f"{path}: WholeExtent {m.group(1)[:80]!r} is not six integers") from None
    if len(ext) != 6:
        raise VolumeFileError(f"{path}: WholeExtent {m.group(1)[:80]!r} is not six integers")
    dims = [ext[1] - ext[0] + 1, ext[3] - ext[2] + 1, ext[5] - ext[4] + 1]
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if min(dims) < 1 or dims[0] * dims[1] * dims[2] > memory:
        raise VolumeFileError(f"{path}: WholeExtent {ext} gives {dims[0]} x {dims[1]} x {dims[2]} voxels: "
                              f"empty, or more than this machine's {memory >> 30} GiB of memory")


def _rectilinear(path, ds, scalars) -> VolumeFile:
    """A rectilinear grid with uniform coordinates is a volume; non-uniform ones are resampled
    (linearly, separably per axis) onto the finest spacing of each axis."""
    name, arr = _point_scalars(path, ds, scalars)
    coords = [np.asarray(ds.x, float), np.asarray(ds.y, float), np.asarray(ds.z, float)]
    nx, ny, nz = (c.size for c in coords)
    vol = arr.reshape(nz, ny, nx).astype(np.float64 if arr.dtype.kind == "f" else arr.dtype)
    spacing, origin = [], []
    for axis, c in enumerate(coords):  # axis 0 = x = array axis 2
        if c.size > 1 and np.any(np.diff(c) <= 0):
            raise VolumeFileError(f"{path}: {'xyz'[axis]} coordinates are not increasing")
        d = np.diff(c) if c.size > 1 else np.array([1.0])
        step = float(d.min())
        if c.size > 1 and not np.allclose(d, step, rtol=1e-6, atol=0):
            n = round((c[-1] - c[0]) / step) + 1
            grid = np.linspace(c[0], c[-1], n)
            vol = np.apply_along_axis(_resample_line, 2 - axis, vol.astype(np.float64), grid, c)
        spacing.append(step)
        origin.append(float(c[0]))
    return _single(path, _device_array(path, vol), spacing, origin, name, "vtr")


def _resample_line(line, grid, coords):
    """The samples `line`, taken at `coords`, interpolated linearly at `grid`."""
    return np.interp(grid, coords, line)


def _point_scalars(path, ds, scalars):
    # A damaged file can name an array with bytes that are not UTF-8 (pyvista then hands back a
    # bytes key that it refuses as an index), so arrays are taken by position and named as text.
    keys = list(ds.point_data.keys())
    names = [k if isinstance(k, str) else k.decode("utf-8", "replace") for k in keys]
    if not names:
        raise VolumeFileError(f"{path}: has no point scalars (cell data: {list(ds.cell_data.keys()) or 'none'})")
    if scalars is not None:
        if scalars not in names:
            raise VolumeFileError(f"{path}: has no point array {scalars!r} (it has: {', '.join(names)})")
        index = names.index(scalars)
    else:
        index = keys.index(ds.active_scalars_name) if ds.active_scalars_name in keys else 0
    name = names[index]
    arr = np.asarray(ds.point_data.get_array(index))
    if arr.ndim != 1:
        raise VolumeFileError(f"{path}: point array {name!r} has {arr.shape[1]} components; expected 1 "
                              f"(pick another with scalars=...; it has: {', '.join(names)})")
    return name, arr
