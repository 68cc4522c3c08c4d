"""Wire parameters -> device parameters: every check names the proto field and the bad value."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import cube3
from cube3.v1 import render_pb2 as pb

from .errors import InvalidArgument

MODES = {pb.MODE_UNSPECIFIED: "composite", pb.MODE_COMPOSITE: "composite", pb.MODE_MIP: "mip",
         pb.MODE_MINIP: "minip", pb.MODE_XRAY: "xray", pb.MODE_DEPTH_CUE: "depth_cue",
         pb.MODE_FIRST_OPAQUE: "first_opaque"}
GRADIENTS = {pb.GRADIENT_UNSPECIFIED: "6", pb.GRADIENT_6: "6", pb.GRADIENT_10: "10", pb.GRADIENT_26: "26"}
FORMATS = {pb.FORMAT_UNSPECIFIED: "png", pb.FORMAT_RGBA8: "rgba8", pb.FORMAT_PNG: "png", pb.FORMAT_JPEG: "jpeg",
           pb.FORMAT_EXR_FLOAT: "exr_float", pb.FORMAT_EXR_HALF: "exr_half"}
FORMAT_ENUM = {"rgba8": pb.FORMAT_RGBA8, "png": pb.FORMAT_PNG, "jpeg": pb.FORMAT_JPEG,
               "exr_float": pb.FORMAT_EXR_FLOAT, "exr_half": pb.FORMAT_EXR_HALF}
DTYPES = {pb.DTYPE_UINT8: np.dtype("<u1"), pb.DTYPE_UINT16: np.dtype("<u2"), pb.DTYPE_FLOAT32: np.dtype("<f4")}
DTYPE_ENUM = {np.dtype(np.uint8): pb.DTYPE_UINT8, np.dtype(np.uint16): pb.DTYPE_UINT16,
              np.dtype(np.float32): pb.DTYPE_FLOAT32}
PRESETS = {
    "grey": cube3.TransferFunction.grey_ramp(),
    "ramp": cube3.TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (1, 0.5)]),
    "hot": cube3.TransferFunction(color=[(0, 0, 0, 0), (0.4, 0.9, 0.1, 0), (0.8, 1, 0.9, 0), (1, 1, 1, 1)],
                                  opacity=[(0, 0), (1, 0.6)]),
}
MAX_CLIP_PLANES = 6


def enum_value(field: str, value: int, table: dict, enum_type) -> object:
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
    return tuple(vals)


def camera(msg: pb.Camera, field: str = "params.camera") -> cube3.Camera:
    pos = vec3(f"{field}.position", msg.position)
    foc = vec3(f"{field}.focal_point", msg.focal_point)
    up = vec3(f"{field}.view_up", msg.view_up)
    for name in ("view_angle", "parallel_scale"):
        v = getattr(msg, name)
        if not math.isfinite(v):
            raise InvalidArgument(f"{field}.{name} = {v} is not finite")
    try:
        return cube3.Camera(position=pos, focal_point=foc, view_up=up, view_angle=msg.view_angle or 30.0,
                            parallel_projection=msg.parallel_projection,
                            parallel_scale=msg.parallel_scale or 1.0)
    except (ValueError, TypeError) as exc:
        raise InvalidArgument(f"{field}: {exc}") from None


def transfer_function(msg: pb.TransferFunction, field: str = "params.transfer_function") -> cube3.TransferFunction:
    rng = None
    if msg.HasField("range_lo") or msg.HasField("range_hi"):
        if not (msg.HasField("range_lo") and msg.HasField("range_hi")):
            raise InvalidArgument(f"{field}: set both range_lo and range_hi, or neither")
        rng = (msg.range_lo, msg.range_hi)
    if msg.preset:
        if msg.color or msg.opacity:
            raise InvalidArgument(f"{field}: give a preset or points, not both")
        if msg.preset not in PRESETS:
            raise InvalidArgument(f"{field}.preset = {msg.preset!r} is not one of {', '.join(PRESETS)}")
        base = PRESETS[msg.preset]
        color, opacity = base.color, base.opacity
    elif msg.color or msg.opacity:
        color = [(p.x, p.r, p.g, p.b) for p in msg.color] or PRESETS["grey"].color
        opacity = [(p.x, p.a) for p in msg.opacity] or PRESETS["grey"].opacity
    else:
        color, opacity = PRESETS["grey"].color, PRESETS["grey"].opacity
    try:
        return cube3.TransferFunction(color=color, opacity=opacity, range=rng)
    except (ValueError, TypeError) as exc:
        raise InvalidArgument(f"{field}: {exc}") from None


@dataclass(frozen=True)
class View:
    """Validated render parameters: keyword arguments for cube3.Device.render plus the encoding."""

    camera: cube3.Camera
    width: int
    height: int
    kwargs: dict
    format: str
    quality: int

    def scaled(self, scale: float, quality: int) -> "View":
        """The reduced frame rendered while the view changes."""
        w, h = max(1, round(self.width * scale)), max(1, round(self.height * scale))
        q = min(self.quality, quality) if self.format == "jpeg" else self.quality
        return View(self.camera, w, h, self.kwargs, self.format, q)


def view(msg: pb.RenderParams, max_side: int = 4096, field: str = "params") -> View:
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
    quality = msg.encoding.quality or 90
    if not 1 <= quality <= 100:
        raise InvalidArgument(f"{field}.encoding.quality = {quality} must be in 1..100")
    tf = transfer_function(msg.transfer_function, f"{field}.transfer_function")
    sh = msg.shading
    shading: bool | cube3.Shading = False
    if sh.enabled:
        d = cube3.Shading()
        vals = finite(f"{field}.shading", [sh.ambient, sh.diffuse, sh.specular, sh.specular_power])
        try:
            shading = cube3.Shading(*(v or dv for v, dv in zip(vals, (d.ambient, d.diffuse, d.specular,
                                                                     d.specular_power))))
        except ValueError as exc:
            raise InvalidArgument(f"{field}.{exc}") from None
    if len(msg.clip_planes) > MAX_CLIP_PLANES:
        raise InvalidArgument(f"{field}.clip_planes has {len(msg.clip_planes)} planes; at most {MAX_CLIP_PLANES}")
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
        raise InvalidArgument(f"{field}.depth_cue_weight = {w} must be in (0, 1] (0 means 0.99)")
    if not 0 <= thr <= 1:
        raise InvalidArgument(f"{field}.opaque_threshold = {thr} must be in (0, 1] (0 means 0.5)")
    kwargs = dict(mode=mode, transfer_function=tf, shading=shading, gradient=gradient, clip_planes=planes,
                  sample_distance=sd or None, depth_cue_weight=w or 0.99, opaque_threshold=thr or 0.5)
    return View(cam, msg.width, msg.height, kwargs, fmt, quality if fmt == "jpeg" else 0)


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


async def first_message(requests, oneof: str, kind: str, rpc: str):
    """(iterator, first message's `kind` part) of a client stream whose first message must be `kind`."""
    it = requests.__aiter__()
    try:
        first = await it.__anext__()
    except StopAsyncIteration:
        raise InvalidArgument(f"{rpc}: the stream is empty; the first message must be a {kind}") from None
    got = first.WhichOneof(oneof)
    if got != kind:
        raise InvalidArgument(f"{rpc}: the first message must be a {kind}, got {got}")
    return it, getattr(first, kind)
