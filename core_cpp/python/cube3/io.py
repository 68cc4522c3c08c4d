"""Reading volumes from files: the formats scientists have on their disks.

`load(path, ...)` returns a `VolumeFile` (one volume or a 4D series of steps) or a
`MeshFile` (an unstructured grid, rendered by cube3.mesh). Every load error is a
`VolumeFileError` whose message starts with the file and says what is wrong with it.

| what                                     | read by                                 |
|------------------------------------------|-----------------------------------------|
| .vti .vtk .vtr .nrrd .nhdr .mha .mhd      | pyvista / VTK readers                    |
| .nii .nii.gz (3D, or 4D = a time series) | nibabel                                  |
| a DICOM series folder (or one .dcm file) | pydicom (sorted along the slice normal) |
| multi-page TIFF; numbered PNG/TIFF/EXR   | OpenImageIO (one image = one z slice)   |
| raw bytes with dims/dtype/spacing        | numpy                                    |
| a folder (or glob) of volume files       | each of the above, one file per time step |
| .vtu, or .vtk holding an unstructured grid | a MeshFile (pyvista grid)             |

Conventions (docs/conventions.md): arrays are (nz, ny, nx), x fastest; voxel (i, j, k) at
origin + spacing * (i, j, k). Image slices are flipped so that image row 0 is the largest y,
as VTK's image readers do, so a front view (looking down -z, y up) shows the slice upright.
NIfTI and DICOM grids are taken in voxel order with their spacing and origin; a rotation in
the affine / orientation is not applied (as vtkNIFTIImageReader leaves it to the caller).
"""
from __future__ import annotations

import glob
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

VTK_EXTS = (".vti", ".vtk", ".vtr", ".nrrd", ".nhdr", ".mha", ".mhd")
NIFTI_EXTS = (".nii", ".nii.gz")
IMAGE_EXTS = (".png", ".tif", ".tiff", ".exr", ".jpg", ".jpeg")
MESH_EXTS = (".vtu",)
RAW_EXTS = (".raw", ".bin", ".dat", ".img8", ".img16")
VOLUME_EXTS = VTK_EXTS + NIFTI_EXTS + RAW_EXTS
RAW_DTYPES = ("uint8", "int8", "uint16", "int16", "uint32", "int32", "float32", "float64")
LABEL_NAME = re.compile(r"label|tissue|segment|mask|parcel|atlas", re.IGNORECASE)


class VolumeFileError(ValueError):
    """A file that cannot be read as a volume; the message names the file and the problem."""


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


@dataclass
class VolumeFile:
    """A volume read from disk: one or more time steps on one grid.

    steps[t]() returns step t as a (nz, ny, nx) uint8/uint16/float32 array (read on demand,
    so a long 4D folder is not held in memory at once). `labels` says the scalars look like a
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


# ---------------------------------------------------------------------------------------------
# Public entry points


def load(path, *, raw: RawLayout | None = None, spacing=None, origin=None,
         scalars: str | None = None) -> VolumeFile | MeshFile:
    """Read any supported volume, series or mesh (see the module table).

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
    """Return (array (nz, ny, nx), spacing, origin) of a file's first (or only) time step."""
    vf = load(path, raw=raw)
    if isinstance(vf, MeshFile):
        raise VolumeFileError(f"{vf.path}: holds an unstructured mesh, not a regular volume; "
                              "load it with Device.load_mesh")
    return vf.data, vf.spacing, vf.origin


def is_mesh_file(path) -> bool:
    """True for files holding an unstructured grid (.vtu, or legacy .vtk with UNSTRUCTURED_GRID)."""
    path = os.fspath(path)
    low = path.lower()
    if low.endswith(MESH_EXTS):
        return True
    if low.endswith(".vtk") and os.path.isfile(path):
        with open(path, "rb") as f:
            head = f.read(512)
        return b"UNSTRUCTURED_GRID" in head.upper()
    return False


def label_values(data: np.ndarray, limit: int = 256) -> np.ndarray | None:
    """The distinct values of an integer volume with at most `limit` of them, else None."""
    if not np.issubdtype(data.dtype, np.integer) and not np.all(data == np.round(data)):
        return None
    vals = np.unique(data)
    return vals if vals.size <= limit else None


# ---------------------------------------------------------------------------------------------
# Dispatch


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
        _check_nrrd_header(path)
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
                      first.scalar_name, first.labels, f"series of {first.format}", list(files))


# ---------------------------------------------------------------------------------------------
# Readers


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
    return _single(path, vol, ds.spacing, ds.origin, name, os.path.splitext(path)[1].lstrip(".").lower())


NRRD_TYPES = {"int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "float", "double",
              "signed char", "uchar", "unsigned char", "short", "short int", "signed short", "signed short int",
              "ushort", "unsigned short", "unsigned short int", "int", "signed int", "uint", "unsigned int",
              "longlong", "long long", "long long int", "signed long long", "signed long long int", "ulonglong",
              "unsigned long long", "unsigned long long int", "int8_t", "uint8_t", "int16_t", "uint16_t",
              "int32_t", "uint32_t", "int64_t", "uint64_t", "block"}
NRRD_ENCODINGS = {"raw", "txt", "text", "ascii", "hex", "gz", "gzip", "bz2", "bzip2"}


def _check_nrrd_header(path: str) -> None:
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
        affine = img.affine
    except Exception as exc:
        raise VolumeFileError(f"{path}: cannot be read as NIfTI ({_short(exc)})") from exc
    while len(shape) > 3 and shape[-1] == 1:
        shape = shape[:-1]
    if len(shape) == 2:
        shape = shape + (1,)
    if len(shape) not in (3, 4):
        raise VolumeFileError(f"{path}: has {len(shape)} dimensions {shape}; expected 3 (a volume) or 4 (a series)")
    spacing = _vec3(path, "spacing", [abs(float(z)) or 1.0 for z in zooms[:3]], positive=True)
    origin = _vec3(path, "origin", affine[:3, 3])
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
                    "label" in intent, "nifti" + ("-4d" if n_steps > 1 else ""), _first=first)
    vf.labels = vf.labels or (bool(LABEL_NAME.search(os.path.basename(path))) and label_values(first) is not None)
    return vf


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
    try:
        iop = np.asarray(ds0.ImageOrientationPatient, dtype=float)
        normal = np.cross(iop[:3], iop[3:])
        keys = [float(np.dot(normal, np.asarray(ds.ImagePositionPatient, float))) for _, ds in slices]
    except AttributeError:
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
    return _single(folder, vol, (psp[1], psp[0], abs(sz)), origin, str(getattr(ds0, "Modality", "")) or None, "dicom")


def _n_subimages(path: str) -> int:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        return 0
    try:
        n = 1
        while inp.seek_subimage(n, 0):
            n += 1
        return n
    finally:
        inp.close()


def _read_oiio(path: str, subimage: int = 0) -> np.ndarray:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise VolumeFileError(f"{path}: cannot be read as an image ({oiio.geterror()})")
    try:
        if subimage and not inp.seek_subimage(subimage, 0):
            raise VolumeFileError(f"{path}: has no page {subimage}")
        px = inp.read_image(format=inp.spec().format)  # the file's own pixel type
        if px is None:
            raise VolumeFileError(f"{path}: cannot read page {subimage} ({inp.geterror()})")
    finally:
        inp.close()
    px = np.asarray(px)
    if px.ndim == 2:
        return px
    if px.shape[2] == 1:
        return px[..., 0]
    rgb = px[..., :3] if px.shape[2] >= 3 else px[..., :1]
    if np.all(rgb == rgb[..., :1]):
        return rgb[..., 0]
    lum = rgb.astype(np.float32) @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    return lum.astype(px.dtype) if px.dtype.kind in "ui" else lum


def _image_stack(path: str, files: list[str], multipage: bool = False) -> VolumeFile:
    """Slices -> volume: page/file k is z = k; image row 0 is the top (largest y)."""
    if multipage:
        planes = [_read_oiio(files[0], k) for k in range(_n_subimages(files[0]))]
        names = [f"{files[0]} page {k}" for k in range(len(planes))]
    else:
        planes = [_read_oiio(f) for f in files]
        names = files
    for name, p in zip(names, planes, strict=True):
        if p.shape != planes[0].shape:
            raise VolumeFileError(f"{name}: slice is {p.shape[1]}x{p.shape[0]} pixels; "
                                  f"the first slice ({names[0]}) is {planes[0].shape[1]}x{planes[0].shape[0]}")
        if p.dtype != planes[0].dtype:
            raise VolumeFileError(f"{name}: pixel type {p.dtype} differs from the first slice's {planes[0].dtype}")
    vol = np.stack(planes)[:, ::-1, :]
    fmt = os.path.splitext(files[0])[1].lstrip(".").lower()
    return _single(path, _device_array(path, vol), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), None,
                   ("multipage-" if multipage else "stack-") + fmt)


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


def _mesh(path: str) -> MeshFile:
    import pyvista as pv

    try:
        ds = pv.read(path)
    except Exception as exc:
        raise VolumeFileError(f"{path}: cannot be read as a mesh ({_short(exc)})") from exc
    if not isinstance(ds, pv.UnstructuredGrid):
        raise VolumeFileError(f"{path}: holds a {type(ds).__name__}, not an unstructured grid")
    return MeshFile(path, ds)


# ---------------------------------------------------------------------------------------------
# Helpers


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


def _short(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return (text[0] if text else type(exc).__name__)[:300]


def parse_dims(text: str) -> tuple[int, int, int]:
    """'64x64x32' or '64,64,32' -> (nx, ny, nz)."""
    parts = re.split(r"[x,\s]+", text.strip().lower())
    try:
        dims = tuple(int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--dims {text!r} must be NXxNYxNZ, e.g. 256x256x128") from None
    if len(dims) != 3 or min(dims) < 1:
        raise ValueError(f"--dims {text!r} must be three positive integers NXxNYxNZ")
    return dims


def parse_vec3(name: str, text: str) -> tuple[float, float, float]:
    """'1,1,2.5' or '1x1x2.5' -> three floats."""
    parts = [p for p in re.split(r"[x,\s]+", text.strip().lower()) if p]
    try:
        v = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{name} {text!r} must be three numbers, e.g. 1,1,2.5") from None
    if len(v) != 3:
        raise ValueError(f"{name} {text!r} must be three numbers, e.g. 1,1,2.5")
    return v


__all__: Sequence[str] = ("MeshFile", "RawLayout", "VolumeFile", "VolumeFileError", "is_mesh_file", "label_values",
                          "load", "parse_dims", "parse_vec3", "read_volume")
