"""Datasets: static volumes (uploaded or loaded from the data root) and live time series.

A dataset's device volume is double-buffered: a new step is written to the back buffer
and becomes visible at commit(), and the commit's version number maps to the step it
holds, so every frame knows which step it shows.
"""
from __future__ import annotations

import asyncio
import collections
import itertools
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import google_crc32c
import numpy as np

import cube3
from cube3_wire import decode as P
from cube3_wire.names import DTYPE_ENUM
from cube3_wire.v1 import render_pb2 as pb

from .errors import AlreadyExists, FailedPrecondition, InvalidArgument, NotFound, PermissionDenied, ResourceExhausted


class Dataset:
    """One dataset: its device volume, the step it shows, and who watches it."""

    def __init__(self, name: str, volume: cube3.Volume, *, time_series: bool = False, owner: str | None = None,
                 step: int = -1, recorder=None):
        self.name = name
        # A cube3.Volume, an MPI render group's MPIVolume (its methods less take_buffer and
        # commit_buffer), or None for a MeshDataset.
        self.volume: Any = volume
        self.time_series = time_series
        self.producer = False         # an Acquire call is streaming steps to it
        self.owner = owner            # session id that uploaded it (None: server-owned)
        self.recorder = recorder      # the OME-Zarr recording of a time series
        self.nbytes = int(np.prod(volume.shape)) * volume.dtype.itemsize
        self._lock = threading.Lock()
        self._steps: collections.OrderedDict[int, int] = collections.OrderedDict({volume.version: step})
        self.live_step = step
        self._listeners: set = set()  # FrameStreams showing it (woken on the event loop)
        self._rendered = asyncio.Event()
        self._seen: dict[int, int] = {}  # live version -> viewers that rendered it
        self.version = volume.version

    def step_of(self, version: int) -> int:
        with self._lock:
            return self._steps.get(version, self.live_step)

    def commit_step(self, step: int, data: np.ndarray, device_buffer: bool = False) -> int:
        """Write a whole step and make it visible (runs on a worker thread). Returns the version.
        device_buffer: data came from self.volume.take_buffer() and is shown without a copy."""
        with self._lock:
            if device_buffer:
                self.volume.commit_buffer(data)
            else:
                self.volume.write(data)
                self.volume.commit()
            v = self.volume.version
            self._steps[v] = step
            while len(self._steps) > 256:
                self._steps.popitem(last=False)
            self.live_step = step
            self.version = v
        return v

    def listen(self, stream) -> None:
        self._listeners.add(stream)

    def unlisten(self, stream) -> None:
        self._listeners.discard(stream)
        self.rendered()

    def notify(self) -> None:
        """A new step is visible: wake every viewer (call on the event loop)."""
        for s in list(self._listeners):
            s.wake.set()

    def rendered(self, version: int | None = None) -> None:
        """A viewer handed out a frame of `version` (wakes wait_rendered)."""
        if version is not None:
            self._seen[version] = self._seen.get(version, 0) + 1
            while len(self._seen) > 64:
                del self._seen[next(iter(self._seen))]
        self._rendered.set()

    async def wait_rendered(self, version: int, timeout: float) -> int:
        """Wait until every viewer that follows the live step and is reading has rendered
        `version` (BLOCK back-pressure). A viewer whose last frame still waits for the
        transport for over a second has stopped reading and is not waited for.
        Returns how many viewers rendered it by then."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            pending = [s for s in self._listeners if s.following_live and not s.stalled()
                       and s.rendered_version < version]
            left = deadline - loop.time()
            if not pending or left <= 0:
                return self._seen.get(version, 0)
            self._rendered.clear()
            try:
                await asyncio.wait_for(self._rendered.wait(), min(left, 0.05))
            except asyncio.TimeoutError:
                pass

    @property
    def viewers(self) -> int:
        return len(self._listeners)

    def info(self) -> pb.DatasetInfo:
        nz, ny, nx = self.volume.shape
        lo, hi = self.volume.scalar_range
        steps = self.recorder.steps() if self.recorder is not None else []
        return pb.DatasetInfo(name=self.name, dims=[nx, ny, nz], dtype=DTYPE_ENUM[self.volume.dtype],
                              spacing=list(self.volume.spacing), origin=list(self.volume.origin),
                              scalar_min=lo, scalar_max=hi, time_series=self.time_series,
                              recorded_steps=steps, live_step=self.live_step)


class MeshDataset(Dataset):
    """An unstructured grid (cube3 Mesh): rendered with projected tetrahedra, sorted with NNS."""

    def __init__(self, name: str, mesh, *, owner: str | None = None, nbytes: int = 0):
        self.name = name
        self.mesh = mesh
        self.volume = None
        self.time_series = False
        self.owner = owner
        self.recorder = None
        self.producer = False
        self.nbytes = nbytes
        self.live_step = -1
        self.version = 0
        self._lock = threading.Lock()
        self._steps = collections.OrderedDict({0: -1})
        self._listeners = set()
        self._rendered = asyncio.Event()
        self._seen = {}

    def commit_step(self, step, data, device_buffer=False):
        raise InvalidArgument(f"dataset {self.name!r} is a mesh; it takes no time steps")

    def info(self) -> pb.DatasetInfo:
        return pb.DatasetInfo(name=self.name, mesh=True, n_cells=self.mesh.n_cells, n_points=self.mesh.n_points,
                              bounds=list(self.mesh.bounds), scalar_min=self.mesh.scalar_range[0],
                              scalar_max=self.mesh.scalar_range[1], live_step=-1)


class DatasetRegistry:
    """Server-wide dataset names; waiters can wait for a name to appear."""

    def __init__(self):
        self._datasets: dict[str, Dataset] = {}
        self._claimed: set[str] = set()
        self._appeared = asyncio.Event()

    def check_free(self, name: str) -> None:
        if name in self._datasets or name in self._claimed:
            raise AlreadyExists(f"dataset {name!r} already exists")

    def claim(self, name: str) -> None:
        """Reserve a name while its dataset is being created (across awaits)."""
        self.check_free(name)
        self._claimed.add(name)

    def unclaim(self, name: str) -> None:
        self._claimed.discard(name)

    def add(self, ds: Dataset) -> Dataset:
        self.check_free(ds.name)
        self._datasets[ds.name] = ds
        self._appeared.set()
        self._appeared = asyncio.Event()
        return ds

    def remove(self, name: str) -> Dataset | None:
        return self._datasets.pop(name, None)

    def get(self, name: str) -> Dataset:
        ds = self._datasets.get(name)
        if ds is None:
            raise NotFound(f"dataset {name!r} does not exist (known: {', '.join(sorted(self._datasets)) or 'none'})")
        return ds

    def find(self, name: str) -> Dataset | None:
        return self._datasets.get(name)

    async def wait_for(self, name: str, timeout: float) -> Dataset:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + max(0.0, timeout)
        while name not in self._datasets:
            left = deadline - loop.time()
            if left <= 0:
                break
            try:
                await asyncio.wait_for(self._appeared.wait(), left)
            except asyncio.TimeoutError:
                break
        return self.get(name)

    def __iter__(self):
        return iter(list(self._datasets.values()))


@dataclass
class Upload:
    """The voxel bytes of an UploadVolume stream, checked as they arrive."""

    header: pb.UploadHeader
    max_chunk: int
    # Set by __post_init__ from the header:
    shape: tuple = field(init=False)
    dtype: np.dtype = field(init=False)
    total: int = field(init=False)
    buf: bytearray = field(init=False, repr=False)
    received: int = 0
    crc: int = 0

    def __post_init__(self):
        h = self.header
        P.dataset_name("header.name", h.name)
        self.shape, self.dtype, self.total = P.shape_of("header.dims", h.dims, h.dtype, "header.dtype")
        if h.total_bytes != self.total:
            nx, ny, nz = h.dims
            raise InvalidArgument(f"header.total_bytes = {h.total_bytes} does not match dims ({nx}, {ny}, {nz}) "
                                  f"x {self.dtype.itemsize} bytes = {self.total}")
        P.vec3("header.spacing", h.spacing, (1.0, 1.0, 1.0))
        P.vec3("header.origin", h.origin, (0.0, 0.0, 0.0))
        self.buf = bytearray(self.total)

    def add(self, chunk: bytes) -> None:
        if len(chunk) > self.max_chunk:
            raise InvalidArgument(f"chunk of {len(chunk)} bytes exceeds max_chunk_bytes = {self.max_chunk}")
        end = self.received + len(chunk)
        if end > self.total:
            raise InvalidArgument(f"upload sends more than header.total_bytes = {self.total} bytes")
        self.buf[self.received:end] = chunk
        self.crc = google_crc32c.extend(self.crc, chunk)
        self.received = end

    def finish(self) -> np.ndarray:
        if self.received != self.total:
            raise InvalidArgument(f"upload ended after {self.received} of header.total_bytes = {self.total} bytes")
        if self.crc != self.header.crc32c:
            raise InvalidArgument(f"header.crc32c = {self.header.crc32c:#010x} but the bytes have CRC-32C "
                                  f"{self.crc:#010x}; nothing was kept")
        return np.frombuffer(self.buf, dtype=self.dtype).reshape(self.shape)


@dataclass
class MeshUpload:
    """The file bytes of an UploadMesh stream (VTU / legacy VTK), checked as they arrive."""

    header: pb.MeshHeader
    max_chunk: int
    max_bytes: int
    buf: bytearray = field(default_factory=bytearray, repr=False)
    crc: int = 0

    def __post_init__(self):
        P.dataset_name("header.name", self.header.name)
        if self.header.total_bytes > self.max_bytes:
            raise ResourceExhausted(f"header.total_bytes = {self.header.total_bytes} exceeds the session's "
                                    f"remaining {self.max_bytes} bytes")

    def add(self, chunk: bytes) -> None:
        if len(chunk) > self.max_chunk:
            raise InvalidArgument(f"chunk of {len(chunk)} bytes exceeds max_chunk_bytes = {self.max_chunk}")
        if len(self.buf) + len(chunk) > self.header.total_bytes:
            raise InvalidArgument(f"upload sends more than header.total_bytes = {self.header.total_bytes} bytes")
        self.buf += chunk
        self.crc = google_crc32c.extend(self.crc, chunk)

    def finish(self) -> bytes:
        if len(self.buf) != self.header.total_bytes:
            raise InvalidArgument(f"upload ended after {len(self.buf)} of header.total_bytes = "
                                  f"{self.header.total_bytes} bytes")
        if self.crc != self.header.crc32c:
            raise InvalidArgument(f"header.crc32c = {self.header.crc32c:#010x} but the bytes have CRC-32C "
                                  f"{self.crc:#010x}; nothing was kept")
        return bytes(self.buf)


def grid_from_arrays(a: pb.MeshArrays):
    """A pyvista UnstructuredGrid from MeshArrays, with the sizes checked."""
    import pyvista as pv

    pts = np.asarray(a.points, np.float64)
    if pts.size == 0 or pts.size % 3:
        raise InvalidArgument(f"arrays.points has {pts.size} values; expected 3 per point")
    pts = pts.reshape(-1, 3)
    types = np.asarray(a.cell_types, np.uint8)
    offsets = np.asarray(a.offsets, np.int64)
    conn = np.asarray(a.connectivity, np.int64)
    if offsets.size != types.size + 1 or types.size == 0:
        raise InvalidArgument(f"arrays.offsets has {offsets.size} values; expected len(cell_types) + 1 = "
                              f"{types.size + 1} (and at least one cell)")
    if offsets[0] != 0 or offsets[-1] != conn.size or np.any(np.diff(offsets) <= 0):
        raise InvalidArgument("arrays.offsets must start at 0, increase, and end at len(connectivity)")
    if conn.size and (conn.min() < 0 or conn.max() >= len(pts)):
        raise InvalidArgument(f"arrays.connectivity has point ids outside 0..{len(pts) - 1}")
    if len(a.scalars) != len(pts):
        raise InvalidArgument(f"arrays.scalars has {len(a.scalars)} values; expected one per point ({len(pts)})")
    cells = np.concatenate([np.concatenate([[e - b], conn[b:e]]) for b, e in itertools.pairwise(offsets)])
    grid = pv.UnstructuredGrid(cells.astype(np.int64), types, pts)
    grid.point_data["scalars"] = np.asarray(a.scalars, np.float64)
    return grid


def scalar_range_of(msg, data: np.ndarray | None, prefix: str) -> tuple[float, float]:
    """The message's scalar_min/max if set (both or neither), else the range of `data`."""
    if msg.HasField("scalar_min") != msg.HasField("scalar_max"):
        raise InvalidArgument(f"{prefix}: set both scalar_min and scalar_max, or neither")
    if msg.HasField("scalar_min"):
        lo, hi = P.finite(f"{prefix}.scalar_min/max", [msg.scalar_min, msg.scalar_max])
        if not hi > lo:
            raise InvalidArgument(f"{prefix}: scalar_max = {hi} must be > scalar_min = {lo}")
        return lo, hi
    if data is None:
        raise InvalidArgument(f"{prefix}: set scalar_min and scalar_max")
    return float(data.min()), float(data.max())


def confine(root: Path | None, rel: str) -> Path:
    """A path under the data root, or PERMISSION_DENIED / FAILED_PRECONDITION."""
    if root is None:
        raise FailedPrecondition("this server has no data root (start it with --data-root DIR)")
    if not rel:
        raise InvalidArgument("path is empty")
    p = Path(rel)
    if p.is_absolute():
        raise PermissionDenied(f"path {rel!r} is absolute; give a path relative to the data root")
    root = root.resolve()
    try:  # a path the file system refuses (name too long, a loop) is the client's error
        full = (root / p).resolve()
        if full != root and root not in full.parents:
            raise PermissionDenied(f"path {rel[:200]!r} leads outside the data root")
        if not full.is_file():
            raise NotFound(f"path {rel[:200]!r} is not a file under the data root")
    except OSError as exc:
        raise InvalidArgument(f"path {rel[:200]!r} ({len(rel)} characters): {exc.strerror}") from None
    return full


def builtin_shell(n: int = 64) -> np.ndarray:
    """The built-in dataset 'shell': a spherical shell with a brighter inner ball (float32, 0..1)."""
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32) / (n - 1) - 0.5
    r = np.sqrt(x * x + y * y + z * z)
    return (np.exp(-((r - 0.35) ** 2) / 0.002) + 0.6 * np.exp(-(r ** 2) / 0.01)).astype(np.float32)
