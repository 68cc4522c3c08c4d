"""Wire messages -> plain cube3 types: every check names the proto field and the bad value.

The server's servicers call these at the edge, once per message; what they return (a
cube3.Camera, a cube3.TransferFunction or a preset to resolve against the dataset, a View)
is what the host and the device take.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np

import cube3
from cube3 import orientation, presets, vocabulary as voc
from cube3._validate import renamed

from .errors import InvalidField as InvalidArgument
from .names import DTYPES, FORMATS, GRADIENTS, MODES
from .types import MeshCells, MeshSpec, UploadSpec, View
from .v1 import render_pb2 as pb

T = TypeVar("T")


def enum_value(field: str, value: int, table: Mapping[Any, T], enum_type) -> T:
    """proto3 enums are open: an unknown number arrives as an int and is refused here."""
    if value not in table:
        names = ", ".join(f"{enum_type.Name(k)}={k}" for k in sorted(table))
        raise InvalidArgument(f"{field} = {value} is not a known value ({names})")
    return table[value]


def finite(field: str, values) -> list[float]:
    out = [float(v) for v in values]
    for i, v in enumerate(out):
        if not math.isfinite(v):
            raise InvalidArgument(f"{field}[{i}] = {v} is not finite")
    return out


def vec3(field: str, values, default=None) -> tuple[float, float, float]:
    vals = finite(field, values)
    if not vals and default is not None:
        return default
    if len(vals) != 3:
        raise InvalidArgument(f"{field} must have 3 values, got {len(vals)}")
    return (vals[0], vals[1], vals[2])


def camera(msg: pb.Camera, field: str = "params.camera") -> cube3.Camera:
    """Checked once, by cube3.Camera; its message names the field as the client wrote it."""
    try:
        return cube3.Camera(position=tuple(msg.position), focal_point=tuple(msg.focal_point),
                            view_up=tuple(msg.view_up), view_angle=msg.view_angle or voc.DEFAULT_VIEW_ANGLE,
                            parallel_projection=msg.parallel_projection,
                            parallel_scale=msg.parallel_scale or voc.DEFAULT_PARALLEL_SCALE)
    except (ValueError, TypeError) as exc:
        raise InvalidArgument(renamed(exc, "camera", field)) from None


# Points given for one of colour and opacity only: the other is this linear ramp.
GREY_RAMP = ((0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 1.0))
OPACITY_RAMP = ((0.0, 0.0), (1.0, 1.0))


def transfer_function(msg: pb.TransferFunction, field: str = "params.transfer_function",
                      mode: str = voc.DEFAULT_MODE) -> cube3.TransferFunction | presets.PresetRef:
    """Points -> a TransferFunction; a preset name -> a PresetRef that the server resolves
    against the dataset it draws (its range, percentiles, labels), as the embedded renderer
    resolves it against the file; neither -> the mode's default preset (vocabulary.default_preset),
    as every front end draws when none is named: never an opaque box."""
    rng = None
    if msg.HasField("range_lo") or msg.HasField("range_hi"):
        if not (msg.HasField("range_lo") and msg.HasField("range_hi")):
            raise InvalidArgument(f"{field}: set both range_lo and range_hi, or neither")
        rng = (msg.range_lo, msg.range_hi)
    if msg.preset:
        if msg.color or msg.opacity:
            raise InvalidArgument(f"{field}: give a preset or points, not both")
        if msg.preset not in presets.PRESETS:
            raise InvalidArgument(f"{field}.preset = {msg.preset!r} is not one of {', '.join(presets.PRESETS)}")
        if rng is not None and not rng[1] > rng[0]:
            raise InvalidArgument(f"{field}: range ({rng[0]}, {rng[1]}) must be increasing")
        return presets.PresetRef(msg.preset, rng)
    if not msg.color and not msg.opacity:
        if rng is not None and not rng[1] > rng[0]:
            raise InvalidArgument(f"{field}: range ({rng[0]}, {rng[1]}) must be increasing")
        return presets.PresetRef(voc.default_preset(mode), rng, default=True)
    color = [(p.x, p.r, p.g, p.b) for p in msg.color] or GREY_RAMP
    opacity = [(p.x, p.a) for p in msg.opacity] or OPACITY_RAMP
    try:
        return cube3.TransferFunction(color=color, opacity=opacity, range=rng)
    except (ValueError, TypeError) as exc:
        raise InvalidArgument(f"{field}: {exc}") from None


def view(msg: pb.RenderParams, max_side: int = voc.MAX_WIRE_IMAGE_SIDE, field: str = "params",
         stream: bool = False) -> View:
    """Checked render parameters; stream: for StreamFrames (which alone takes the stream
    encodings, voc.STREAM_ENCODINGS)."""
    if not msg.HasField("camera"):
        raise InvalidArgument(f"{field}.camera is required")
    cam = camera(msg.camera, f"{field}.camera")
    for name in ("width", "height"):
        v = getattr(msg, name)
        if not 1 <= v <= max_side:
            raise InvalidArgument(f"{field}.{name} = {v} must be in 1..{max_side}")
    mode = enum_value(f"{field}.mode", msg.mode, MODES, pb.Mode)
    gradient = enum_value(f"{field}.gradient", msg.gradient, GRADIENTS, pb.Gradient)
    fmt = enum_value(f"{field}.encoding.format", msg.encoding.format, FORMATS, pb.Format)
    if fmt in voc.STREAM_ENCODINGS and not stream:
        raise InvalidArgument(f"{field}.encoding.format = {pb.Format.Name(msg.encoding.format)} ({fmt}) is an "
                              "encoding of StreamFrames only (each frame refers to the frames before it); "
                              f"Render takes {', '.join(voc.FRAME_ENCODINGS)}")
    quality = msg.encoding.quality or voc.DEFAULT_JPEG_QUALITY
    if not 1 <= quality <= 100:
        raise InvalidArgument(f"{field}.encoding.quality = {quality} must be in 1..100")
    tf = transfer_function(msg.transfer_function, f"{field}.transfer_function", mode)
    sh = msg.shading
    shading: bool | cube3.Shading = False
    if sh.enabled:
        d = cube3.Shading()
        vals = finite(f"{field}.shading", [sh.ambient, sh.diffuse, sh.specular, sh.specular_power])
        try:
            shading = cube3.Shading(*(v or dv for v, dv in zip(vals, (d.ambient, d.diffuse, d.specular,
                                                                     d.specular_power), strict=True)))
        except ValueError as exc:
            raise InvalidArgument(f"{field}.{exc}") from None
    if len(msg.clip_planes) > voc.MAX_CLIP_PLANES:
        raise InvalidArgument(f"{field}.clip_planes has {len(msg.clip_planes)} planes; at most {voc.MAX_CLIP_PLANES}")
    planes = []
    for i, p in enumerate(msg.clip_planes):
        o = vec3(f"{field}.clip_planes[{i}].origin", p.origin)
        n = vec3(f"{field}.clip_planes[{i}].normal", p.normal)
        if not any(n):
            raise InvalidArgument(f"{field}.clip_planes[{i}].normal is the zero vector")
        planes.append((o, n))
    sd, w, thr = finite(field, [msg.sample_distance, msg.depth_cue_weight, msg.opaque_threshold])
    if sd < 0:
        raise InvalidArgument(f"{field}.sample_distance = {sd} must be >= 0 (0 means the smallest spacing)")
    if not 0 <= w <= 1:
        raise InvalidArgument(f"{field}.depth_cue_weight = {w} must be in (0, 1] "
                              f"(0 means {voc.DEFAULT_DEPTH_CUE_WEIGHT})")
    if not 0 <= thr <= 1:
        raise InvalidArgument(f"{field}.opaque_threshold = {thr} must be in (0, 1] "
                              f"(0 means {voc.DEFAULT_OPAQUE_THRESHOLD})")
    kwargs = dict(mode=mode, transfer_function=tf, shading=shading, gradient=gradient, clip_planes=planes,
                  sample_distance=sd or None, depth_cue_weight=w or voc.DEFAULT_DEPTH_CUE_WEIGHT,
                  opaque_threshold=thr or voc.DEFAULT_OPAQUE_THRESHOLD)
    return View(cam, msg.width, msg.height, kwargs, fmt, quality if fmt in voc.QUALITY_ENCODINGS else 0)


def dataset_name(field: str, name: str) -> str:
    ok = 1 <= len(name) <= 128 and all(c.isalnum() or c in "._-" for c in name) and name[0] not in ".-"
    if not ok:
        raise InvalidArgument(f"{field} = {name!r} must be 1..128 of [A-Za-z0-9._-], not starting with '.' or '-'")
    return name


def shape_of(field: str, dims, dtype_enum: int, dtype_field: str):
    """(nz, ny, nx), numpy dtype and byte count from (nx, ny, nz) + DType."""
    dims = list(dims)
    if len(dims) != 3 or min(dims) < 1:
        raise InvalidArgument(f"{field} = {dims} must be three positive sizes (nx, ny, nz)")
    if dtype_enum == pb.DTYPE_UNSPECIFIED:
        raise InvalidArgument(f"{dtype_field} is required (DTYPE_UINT8, DTYPE_UINT16 or DTYPE_FLOAT32)")
    dt = enum_value(dtype_field, dtype_enum, DTYPES, pb.DType)
    nx, ny, nz = dims
    return (nz, ny, nx), dt, nx * ny * nz * dt.itemsize


def dataset_bounds(info: pb.DatasetInfo) -> tuple[float, ...]:
    """(xmin, xmax, ymin, ymax, zmin, zmax) of a dataset from its DatasetInfo, as cube3.Volume.bounds
    (the world box around an oriented volume's corners)."""
    if info.mesh:
        return tuple(info.bounds)
    nx, ny, nz = info.dims
    o = list(info.origin) or [0.0, 0.0, 0.0]
    s = list(info.spacing) or [1.0, 1.0, 1.0]
    return orientation.world_bounds((nz, ny, nx), s, o, list(info.direction) or None)


def direction(values, field: str) -> tuple[float, ...] | None:
    """A direction matrix field (9 numbers, row-major, unit columns; empty: None = identity)."""
    if not len(values):
        return None
    try:
        return orientation.as_tuple(orientation.direction_matrix(list(values), field))
    except ValueError as exc:
        raise InvalidArgument(str(exc)) from None


def patient_frame(value: str, field: str) -> str:
    if value not in ("", orientation.PATIENT_FRAME):
        raise InvalidArgument(f"{field} = {value!r} must be {orientation.PATIENT_FRAME!r} (world space is RAS) "
                              "or empty (no patient frame)")
    return value


def scalar_range(msg, field: str) -> tuple[float, float] | None:
    """A message's optional scalar_min/max: both or neither, finite and increasing."""
    if msg.HasField("scalar_min") != msg.HasField("scalar_max"):
        raise InvalidArgument(f"{field}: set both scalar_min and scalar_max, or neither")
    if not msg.HasField("scalar_min"):
        return None
    lo, hi = finite(f"{field}.scalar_min/max", [msg.scalar_min, msg.scalar_max])
    if not hi > lo:
        raise InvalidArgument(f"{field}: scalar_max = {hi} must be > scalar_min = {lo}")
    return lo, hi


def upload_header(msg: pb.UploadHeader, field: str = "header") -> UploadSpec:
    name = dataset_name(f"{field}.name", msg.name)
    shape, dtype, total = shape_of(f"{field}.dims", msg.dims, msg.dtype, f"{field}.dtype")
    if msg.total_bytes != total:
        nx, ny, nz = msg.dims
        raise InvalidArgument(f"{field}.total_bytes = {msg.total_bytes} does not match dims ({nx}, {ny}, {nz}) "
                              f"x {dtype.itemsize} bytes = {total}")
    crc = msg.crc32c if msg.HasField("crc32c") else None
    return UploadSpec(name, shape, dtype, total, crc, vec3(f"{field}.spacing", msg.spacing, (1.0, 1.0, 1.0)),
                      vec3(f"{field}.origin", msg.origin, (0.0, 0.0, 0.0)), scalar_range(msg, field), msg.publish,
                      direction(msg.direction, f"{field}.direction"),
                      patient_frame(msg.patient_frame, f"{field}.patient_frame"))


MESH_SUFFIXES = {pb.MESH_FORMAT_VTU: ".vtu", pb.MESH_FORMAT_VTK: ".vtk", pb.MESH_FORMAT_ARRAYS: None}


def mesh_header(msg: pb.MeshHeader, field: str = "header") -> MeshSpec:
    name = dataset_name(f"{field}.name", msg.name)
    suffix = enum_value(f"{field}.format", msg.format, MESH_SUFFIXES, pb.MeshFormat)
    cells = None
    if suffix is None:
        a = msg.arrays
        pts = np.asarray(a.points, np.float64)
        if pts.size == 0 or pts.size % 3:
            raise InvalidArgument(f"{field}.arrays.points has {pts.size} values; expected 3 per point")
        cells = MeshCells(pts.reshape(-1, 3), np.asarray(a.cell_types, np.uint8), np.asarray(a.offsets, np.int64),
                          np.asarray(a.connectivity, np.int64), np.asarray(a.scalars, np.float64), a.ByteSize())
    crc = msg.crc32c if msg.HasField("crc32c") else None
    return MeshSpec(name, suffix, msg.total_bytes, crc, msg.scalars or None, cells, msg.publish)
