"""The device: volumes in, frames out. A thin layer over the C++ core (cube3._core)."""
from __future__ import annotations

import functools
import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from . import _core, _validate as V, orientation
from .camera import Camera
from .shading import Shading
from .transfer_function import TransferFunction
from .vocabulary import ENGINES, MODES

if TYPE_CHECKING:
    from .mesh import Mesh

GRADIENTS = {"6": _core.Gradient.n6, "10": _core.Gradient.n10, "26": _core.Gradient.n26}
DTYPES = (np.uint8, np.uint16, np.float32)

# Render cancellation: CancelToken().cancel() is thread-safe and the device reads the flag
# without the GIL; a cancelled render raises RenderCancelled (never a partial image).
CancelToken = _core.CancelToken
RenderCancelled = _core.RenderCancelled


def check_volume_array(data, name: str = "data") -> np.ndarray:
    if not isinstance(data, np.ndarray):
        raise TypeError(f"{name} must be a numpy array, got {type(data).__name__}")
    if data.ndim != 3:
        raise ValueError(f"{name} must be 3D (nz, ny, nx), got ndim = {data.ndim} with shape {data.shape}")
    if data.dtype not in DTYPES:
        raise TypeError(f"{name} dtype {data.dtype} is not supported (expected uint8, uint16 or float32)")
    if min(data.shape) <= 0:
        raise ValueError(f"{name} shape {data.shape} has a zero-sized axis")
    if data.dtype == np.float32 and not np.all(np.isfinite(data)):
        raise ValueError(f"{name} contains NaN or infinite values")
    # The binding matches the canonical dtype object: '<u2' from a file reader is uint16 too.
    return np.ascontiguousarray(data, dtype=np.dtype(data.dtype.name))


def volume_source(array_or_path, spacing=None, origin=None, direction=None):
    """(array, spacing, origin, direction) of load_volume's first argument: an array as given,
    or a file's first step with the file's own geometry where the caller gave none."""
    if not isinstance(array_or_path, (str, os.PathLike)):
        return array_or_path, spacing, origin, direction
    from .io import read_volume_file

    vf = read_volume_file(array_or_path)
    return (vf.data, vf.spacing if spacing is None else spacing, vf.origin if origin is None else origin,
            vf.direction if direction is None else direction)


# A volume's direction is fixed, and every new camera builds a request: its QR once per direction.
_unshear = functools.lru_cache(maxsize=256)(orientation.unshear)


class VolumeGeometry:
    """What every volume handle shares: shape, dtype, spacing, origin and direction give the
    world bounds and the checks of written data (cube3.Volume, and the MPI render group's
    cube3_server.render_group.GroupVolume). Voxel (i, j, k) is at world point
    origin + direction @ (spacing * (i, j, k)) (cube3.orientation)."""

    shape: tuple
    dtype: np.dtype
    spacing: tuple
    origin: tuple
    direction: tuple = orientation.as_tuple(orientation.IDENTITY)

    @property
    def bounds(self) -> tuple[float, ...]:
        """World bounds (xmin, xmax, ymin, ymax, zmin, zmax) of the voxel centres."""
        return orientation.world_bounds(self.shape, self.spacing, self.origin, self.direction)

    @property
    def oriented(self) -> bool:
        return not orientation.is_identity(self.direction)

    @property
    def unshear(self) -> tuple[float, ...] | None:
        """RenderParams.unshear of a sheared grid (axes not at right angles), else None."""
        return _unshear(tuple(self.direction))

    def _check(self, data, name):
        data = check_volume_array(data, name)
        if data.dtype != self.dtype:
            raise TypeError(f"{name} dtype {data.dtype} differs from the volume's {self.dtype}")
        return data


class Volume(VolumeGeometry):
    """A volume on the device: double-buffered, so writes show only at commit()."""

    def __init__(self, core: _core.Volume, scalar_range: tuple[float, float], direction=None, origin=None):
        """core holds the voxels axis-aligned in the volume's grid frame (its origin is
        orientation.grid_origin of the world origin); direction and the world origin are kept here."""
        self._core = core
        self.scalar_range = scalar_range
        self.direction = orientation.as_tuple(orientation.IDENTITY if direction is None else direction)
        self._origin = tuple(core.origin) if origin is None else tuple(origin)

    shape = property(lambda self: self._core.shape)
    dtype = property(lambda self: np.dtype(self._core.dtype))
    spacing = property(lambda self: tuple(self._core.spacing))
    origin = property(lambda self: self._origin)
    version = property(lambda self: self._core.version)

    def write(self, data: np.ndarray) -> None:
        """Replace the whole volume (visible at the next commit)."""
        self._core.write(self._check(data, "data"))

    def write_slab(self, z0: int, data: np.ndarray) -> None:
        """Write cross-sections z0 .. z0 + data.shape[0] (visible at the next commit)."""
        self._core.write_slab(int(z0), self._check(data, "slab"))

    def write_brick(self, offset: Sequence[int], data: np.ndarray) -> None:
        """Write a brick at voxel offset (x0, y0, z0) (visible at the next commit)."""
        x0, y0, z0 = (int(v) for v in offset)
        self._core.write_brick(x0, y0, z0, self._check(data, "brick"))

    def commit(self) -> None:
        self._core.commit()

    def take_buffer(self) -> np.ndarray:
        """Memory for a whole time step: a writable (nz, ny, nx) array of the volume's dtype,
        page-aligned, to fill and pass to commit_buffer(). It is the memory of an earlier state
        once nothing holds it any more (no render, no array of yours), else fresh memory."""
        return self._core.take_buffer()

    def commit_buffer(self, buffer: np.ndarray) -> None:
        """Show a filled take_buffer() array as the next state without copying it: the same
        as write(buffer) + commit() (writes not yet committed are dropped). The memory is the
        device's from then on: read it if you like, never change it."""
        self._core.commit_buffer(buffer)

    def to_numpy(self) -> np.ndarray:
        return self._core.to_numpy()


class Device:
    """The Cube-3 device. engine="fast" (optimised) or "sim" (faithful architectural simulation)."""

    def __init__(self, engine: str = "fast", threads: int | None = None):
        V.one_of("engine", engine, ENGINES)
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
            raise ValueError(f"threads = {threads!r} must be a positive integer or None")
        self._core = _core.Device(engine, threads or 0)
        self.engine = engine
        self._committed: tuple[tuple, tuple[_core.RenderRequest, bool]] | None = None  # (args, (request, mirror))

    @property
    def threads(self) -> int:
        return self._core.threads

    def load_volume(self, array_or_path, spacing=None, origin=None, scalar_range=None, direction=None) -> Volume:
        """Put a volume on the device: a (nz, ny, nx) uint8/uint16/float32 array, or a file path.

        direction: the 3x3 matrix (or 9 numbers, row-major) whose columns are the unit world
        directions of the x, y, z index axes, at right angles or not (cube3.orientation); a file
        gives its own.
        """
        data, spacing, origin, direction = volume_source(array_or_path, spacing, origin, direction)
        data = check_volume_array(data)
        spacing = V.positive_vec3("spacing", (1.0, 1.0, 1.0) if spacing is None else spacing)
        origin = V.vec3("origin", (0.0, 0.0, 0.0) if origin is None else origin)
        d = orientation.direction_matrix(direction)
        if scalar_range is None:
            scalar_range = (float(data.min()), float(data.max()))
        core = _core.Volume(data, spacing, orientation.grid_origin(origin, d))
        return Volume(core, (float(scalar_range[0]), float(scalar_range[1])), direction=d, origin=origin)

    def render(self, volume: Volume, camera: Camera, width: int, height: int, *, mode: str = "composite",
               transfer_function: TransferFunction | None = None, shading: bool | Shading = False,
               gradient: str = "6", clip_planes=(), sample_distance: float | None = None,
               depth_cue_weight: float = 0.99, opaque_threshold: float = 0.5, sample_box=None, region=None,
               output: str = "rgba", cancel: CancelToken | None = None) -> np.ndarray:
        """One frame: (height, width, 4) float32 premultiplied RGBA, row 0 at the top.

        cancel: a cube3.CancelToken; when its cancel() is called (from any thread) before the
        render returns, the render raises cube3.RenderCancelled instead of returning an image.
        The fast engine stops between 16 x 16 tiles (sort-last bricks too); the sim engine
        and 2D transfer functions (the exact caster) run to the end first.
        """
        if cancel is not None and not isinstance(cancel, CancelToken):
            raise TypeError(f"cancel must be a cube3.CancelToken, got {type(cancel).__name__}")
        # Committed parameters, as ANARI commits them: arguments that are the same objects (and
        # equal numbers) as the last frame's reuse its checked register block, so steering with
        # one camera and transfer function checks and converts nothing again.
        args = (volume, getattr(volume, "scalar_range", None), camera, width, height, mode, transfer_function,
                shading, gradient, clip_planes, sample_distance, depth_cue_weight, opaque_threshold, sample_box,
                region, output)
        last = self._committed
        if last is not None and _same(last[0], args):
            req, mirrored = last[1]
        else:
            mirrored = False
            if isinstance(volume, Volume) and volume.oriented and isinstance(camera, Camera):
                # Rays into the volume's own frame (cube3.orientation); sample_box and region are in it already.
                camera, clip_planes, mirrored = orientation.view_in_volume_frame(
                    volume.direction, camera, parse_clip_planes(clip_planes))
            req = build_request(volume, camera, width, height, mode=mode, transfer_function=transfer_function,
                                shading=shading, gradient=gradient, clip_planes=clip_planes,
                                sample_distance=sample_distance, depth_cue_weight=depth_cue_weight,
                                opaque_threshold=opaque_threshold, sample_box=sample_box, region=region,
                                output=output)
            self._committed = (args, (req, mirrored))
        img = self._core.render(volume._core, req, cancel)
        return orientation.mirror(img) if mirrored else img

    def stats(self) -> dict:
        """Counters of the last frame (samples, rays, bus transfers, ...)."""
        return dict(self._core.stats())

    # --- Unstructured meshes (cube3/mesh.py; the C++ is core_cpp/src/mesh) ---------------

    def load_mesh(self, grid_or_path, scalars: str | None = None) -> Mesh:
        """A mesh from a pyvista UnstructuredGrid or a .vtu/.vtk path; point scalars by name."""
        from .mesh import load_mesh

        return load_mesh(grid_or_path, scalars=scalars)

    def sort_cells(self, mesh: Mesh, camera: Camera) -> np.ndarray:
        """Cell ids back to front (int64, each id once): the exact NNS visibility sort.

        Its statistics (pairs decided by each test, cycles, timings) are then in mesh_stats().
        """
        _check_mesh_args(mesh, camera)
        return self._core.sort_cells(mesh._core, _core_camera(camera))

    def render_mesh(self, mesh: Mesh, camera: Camera, width: int, height: int, *,
                    transfer_function: TransferFunction | None = None, order=None) -> np.ndarray:
        """Projected tetrahedra in visibility order: (height, width, 4) float32 premultiplied RGBA.

        order: cell ids back to front to draw instead of the exact sort (e.g. to compare
        orders); every id at most once.
        """
        _check_mesh_args(mesh, camera)
        width = V.image_side("width", width)
        height = V.image_side("height", height)
        tf = transfer_function if transfer_function is not None else TransferFunction()
        if not isinstance(tf, TransferFunction):
            raise TypeError(f"transfer_function must be a cube3.TransferFunction, got {type(tf).__name__}")
        if tf.table2d is not None:
            raise ValueError("transfer_function.table2d is not supported for meshes (no gradients)")
        if order is not None:
            order = np.asarray(order)
            if order.ndim != 1 or not np.issubdtype(order.dtype, np.integer):
                raise ValueError(f"order must be a 1D array of cell ids, got {order.dtype} shape {order.shape}")
        return self._core.render_mesh(mesh._core, _core_camera(camera), width, height,
                                      _core_transfer_function(tf, mesh.scalar_range), order)

    def mesh_stats(self) -> dict:
        """Statistics of the last sort_cells / render_mesh: {"sort": {...}, "render": {...}}.

        A render given an order has no "sort"; the stage times are in ms_* (docs/mesh.md).
        """
        return {k: dict(v) for k, v in self._core.mesh_stats().items()}


_VALUES = (int, float, str, bool, type(None))


def _same(a: tuple, b: tuple) -> bool:
    """Render arguments that are the same: identical objects, or equal plain values (numbers,
    names, tuples of them). The cache holds the last arguments, so an identity is never reused."""
    return all(x is y or (type(x) is type(y) and _plain(x) and x == y) for x, y in zip(a, b, strict=True))


def _plain(v) -> bool:
    return isinstance(v, _VALUES) or (isinstance(v, tuple) and all(_plain(e) for e in v))


def _check_mesh_args(mesh, camera) -> None:
    from .mesh import Mesh

    if not isinstance(mesh, Mesh):
        raise TypeError(f"mesh must be a cube3 Mesh (from Device.load_mesh), got {type(mesh).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a cube3.Camera, got {type(camera).__name__}")


def _core_transfer_function(tf: TransferFunction, scalar_range) -> _core.TransferFunction:
    """The device's LUT registers of a transfer function over its resolved scalar range."""
    core = _core.TransferFunction()
    core.color = [tuple(r) for r in tf.color.tolist()]
    core.opacity = [tuple(r) for r in tf.opacity.tolist()]
    core.range_lo, core.range_hi = tf.resolved_range(scalar_range)
    if tf.table2d is not None:
        core.table2d = tf.table2d.reshape(-1).tolist()
        core.table2d_ng, core.table2d_nv = int(tf.table2d.shape[0]), int(tf.table2d.shape[1])
        core.gradient_max = float(tf.gradient_max)
    return core


def _core_camera(camera: Camera) -> _core.Camera:
    cam = _core.Camera()
    cam.position, cam.focal_point, cam.view_up = camera.position, camera.focal_point, camera.view_up
    cam.view_angle, cam.parallel_projection, cam.parallel_scale = (
        camera.view_angle, camera.parallel_projection, camera.parallel_scale)
    return cam


def parse_clip_planes(clip_planes) -> list[tuple[tuple, tuple]]:
    """Clip planes as (origin, normal) pairs or (a, b, c, d) with a x + b y + c z + d >= 0 kept."""
    out: list[tuple[tuple, tuple]] = []
    for i, p in enumerate(clip_planes or ()):
        name = f"clip_planes[{i}]"
        if len(p) == 4 and np.ndim(p[0]) == 0:
            a, b, c, d = (V.finite_number(name, float(x)) for x in p)
            normal = np.array([a, b, c])
            nn = float(np.dot(normal, normal))
            if nn == 0:
                raise ValueError(f"{name} = {tuple(p)} has a zero normal")
            out.append((tuple(-d * normal / nn), (a, b, c)))
        elif len(p) == 2:
            o = V.vec3(f"{name}.origin", p[0])
            n = V.vec3(f"{name}.normal", p[1])
            if not any(n):
                raise ValueError(f"{name} has a zero normal")
            out.append((o, n))
        else:
            raise ValueError(f"{name} must be (origin, normal) or (a, b, c, d), got {p!r}")
    return out


def build_request(volume: Volume, camera: Camera, width: int, height: int, *, mode="composite",
                  transfer_function=None, shading=False, gradient="6", clip_planes=(),
                  sample_distance=None, depth_cue_weight=0.99, opaque_threshold=0.5, sample_box=None,
                  region=None, output="rgba") -> _core.RenderRequest:
    """Validate render arguments and pack them into the device's register block."""
    if not isinstance(volume, Volume):
        raise TypeError(f"volume must be a cube3 Volume (from Device.load_volume), got {type(volume).__name__}")
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a cube3.Camera, got {type(camera).__name__}")
    width = V.image_side("width", width)
    height = V.image_side("height", height)
    V.one_of("mode", mode, MODES)
    V.one_of("gradient", str(gradient), tuple(GRADIENTS))
    tf = transfer_function if transfer_function is not None else TransferFunction()
    if not isinstance(tf, TransferFunction):
        raise TypeError(f"transfer_function must be a cube3.TransferFunction, got {type(tf).__name__}")
    if isinstance(shading, Shading):
        sh, enabled = shading, True
    elif isinstance(shading, bool):
        sh, enabled = Shading(), shading
    else:
        raise TypeError(f"shading must be a bool or cube3.Shading, got {shading!r}")
    params = _core.RenderParams()
    params.mode = getattr(_core.Mode, mode)
    params.tf = _core_transfer_function(tf, volume.scalar_range)
    cs = _core.Shading()
    cs.enabled = enabled
    cs.ambient, cs.diffuse, cs.specular, cs.specular_power = sh.ambient, sh.diffuse, sh.specular, sh.specular_power
    params.shading = cs
    params.gradient = GRADIENTS[str(gradient)]
    params.clip_planes = [_core.ClipPlane(o, n) for o, n in parse_clip_planes(clip_planes)]
    if sample_distance is not None:
        params.sample_distance = V.finite_number("sample_distance", sample_distance, lo=0, lo_open=True)
    params.depth_cue_weight = V.finite_number("depth_cue_weight", depth_cue_weight, lo=0, hi=1, lo_open=True)
    params.opaque_threshold = V.finite_number("opaque_threshold", opaque_threshold, lo=0, hi=1, lo_open=True)
    _brick_params(params, mode, sample_box, region, output)
    unshear = volume.unshear
    if unshear is not None:  # a sheared grid: rays into its grid frame (cube3.orientation)
        params.unshear = unshear
    req = _core.RenderRequest()
    req.camera, req.width, req.height, req.params = _core_camera(camera), width, height, params
    return req


def _brick_params(params, mode: str, sample_box, region, output: str) -> None:
    """Sort-last brick registers (cube3.parallel): the whole volume's sample box, the owned
    half-open region [lo, hi) (infinite ends allowed) and the mip/minip extremum output."""
    V.one_of("output", output, ("rgba", "extremum"))
    if output == "extremum" and mode not in ("mip", "minip"):
        raise ValueError(f"output = 'extremum' needs mode 'mip' or 'minip', not {mode!r}")
    params.output_extremum = output == "extremum"
    if sample_box is not None:
        lo = V.vec3("sample_box[0]", sample_box[0])
        hi = V.vec3("sample_box[1]", sample_box[1])
        if any(b < a for a, b in zip(lo, hi, strict=True)):
            raise ValueError(f"sample_box = ({lo}, {hi}) must have lo <= hi")
        params.lattice, params.lattice_lo, params.lattice_hi = True, lo, hi
    if region is not None:
        r_lo, r_hi = (tuple(float(v) for v in np.asarray(b, dtype=np.float64).reshape(3)) for b in region)
        if any(np.isnan(r_lo + r_hi)) or any(not a < b for a, b in zip(r_lo, r_hi, strict=True)):
            raise ValueError(f"region = ({r_lo}, {r_hi}) must have lo < hi on every axis")
        params.region_lo, params.region_hi = r_lo, r_hi
