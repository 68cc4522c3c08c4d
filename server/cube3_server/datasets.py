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
from cube3.mesh_proxy import MeshProxy
from cube3_wire.types import DatasetSummary, MeshCells, MeshSpec, UploadSpec

from .errors import AlreadyExists, FailedPrecondition, InvalidArgument, NotFound, PermissionDenied, ResourceExhausted


class Dataset:
    """One dataset: its device volume, the step it shows, and who watches it."""

    def __init__(self, name: str, volume: cube3.Volume, *, time_series: bool = False, owner: str | None = None,
                 step: int = -1, recorder=None, published: bool = False, shared: bool = False,
                 owner_principal: str | None = None, patient_frame: str = ""):
        self.name = name
        self.patient_frame = patient_frame  # "RAS" when world space is the patient's (cube3.orientation)
        self.owner_principal = owner_principal  # the principal that made it (None: the server)
        # Who sees it (visible_to): its owner session, or every session when it is the server's
        # (owner None), a time series, published, or loaded from the data root (shared).
        self.published = published
        self.shared = shared
        # A cube3.Volume, an MPI render group's GroupVolume (its methods less take_buffer and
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

    @property
    def private(self) -> bool:
        """Seen only by the session that uploaded it, and freed with that session."""
        return self.owner is not None and not (self.time_series or self.published or self.shared)

    def visible_to(self, session_id: str | None) -> bool:
        return session_id is None or not self.private or self.owner == session_id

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

    def info(self) -> DatasetSummary:
        nz, ny, nx = self.volume.shape
        steps = self.recorder.steps() if self.recorder is not None else []
        return DatasetSummary(self.name, tuple(self.volume.scalar_range), dims=(nx, ny, nz), dtype=self.volume.dtype,
                              spacing=tuple(self.volume.spacing), origin=tuple(self.volume.origin),
                              time_series=self.time_series, recorded_steps=list(steps), live_step=self.live_step,
                              private=self.private, producing=self.producer, direction=tuple(self.volume.direction),
                              patient_frame=self.patient_frame)


class MeshDataset(Dataset):
    """An unstructured grid (cube3 Mesh): rendered with projected tetrahedra, sorted with NNS."""

    def __init__(self, name: str, mesh, *, owner: str | None = None, nbytes: int = 0, published: bool = False,
                 owner_principal: str | None = None):
        self.name = name
        self.owner_principal = owner_principal
        self.published, self.shared = published, False
        self.mesh = mesh
        self.proxy: MeshProxy | None = None  # built by Host.upload_mesh: what interactive frames ray-cast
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

    def info(self) -> DatasetSummary:
        return DatasetSummary(self.name, tuple(self.mesh.scalar_range), mesh=True, n_cells=self.mesh.n_cells,
                              n_points=self.mesh.n_points, bounds=tuple(self.mesh.bounds), private=self.private)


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

    def get(self, name: str, session_id: str | None = None) -> Dataset:
        """The dataset, if `session_id` may see it (None: the server itself); NOT_FOUND names
        only the datasets that session can see."""
        ds = self._datasets.get(name)
        if ds is None or not ds.visible_to(session_id):
            known = ", ".join(sorted(d.name for d in self.visible(session_id))) or "none"
            raise NotFound(f"dataset {name!r} does not exist (datasets you can see: {known})")
        return ds

    def find(self, name: str) -> Dataset | None:
        return self._datasets.get(name)

    def visible(self, session_id: str | None) -> list[Dataset]:
        return [d for d in self._datasets.values() if d.visible_to(session_id)]

    async def wait_for(self, name: str, timeout: float, session_id: str | None = None) -> Dataset:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + max(0.0, timeout)
        while name not in self._datasets or not self._datasets[name].visible_to(session_id):
            left = deadline - loop.time()
            if left <= 0:
                break
            try:
                await asyncio.wait_for(self._appeared.wait(), left)
            except asyncio.TimeoutError:
                break
        return self.get(name, session_id)


@dataclass
class Upload:
    """The voxel bytes of an UploadVolume stream, checked as they arrive."""

    spec: UploadSpec
    max_chunk: int
    buf: bytearray = field(init=False, repr=False)
    received: int = 0
    crc: int = 0

    def __post_init__(self):
        self.buf = bytearray(self.spec.total_bytes)

    @property
    def total(self) -> int:
        return self.spec.total_bytes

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
        if self.spec.crc32c is not None and self.crc != self.spec.crc32c:
            raise InvalidArgument(f"header.crc32c = {self.spec.crc32c:#010x} but the bytes have CRC-32C "
                                  f"{self.crc:#010x}; nothing was kept")
        return np.frombuffer(self.buf, dtype=self.spec.dtype).reshape(self.spec.shape)


@dataclass
class MeshUpload:
    """The file bytes of an UploadMesh stream (VTU / legacy VTK), checked as they arrive."""

    spec: MeshSpec
    max_chunk: int
    max_bytes: int
    buf: bytearray = field(default_factory=bytearray, repr=False)
    crc: int = 0

    def __post_init__(self):
        if self.spec.total_bytes > self.max_bytes:
            raise ResourceExhausted(f"header.total_bytes = {self.spec.total_bytes} exceeds the session's "
                                    f"remaining {self.max_bytes} bytes")

    def add(self, chunk: bytes) -> None:
        if len(chunk) > self.max_chunk:
            raise InvalidArgument(f"chunk of {len(chunk)} bytes exceeds max_chunk_bytes = {self.max_chunk}")
        if len(self.buf) + len(chunk) > self.spec.total_bytes:
            raise InvalidArgument(f"upload sends more than header.total_bytes = {self.spec.total_bytes} bytes")
        self.buf += chunk
        self.crc = google_crc32c.extend(self.crc, chunk)

    def finish(self) -> bytes:
        if len(self.buf) != self.spec.total_bytes:
            raise InvalidArgument(f"upload ended after {len(self.buf)} of header.total_bytes = "
                                  f"{self.spec.total_bytes} bytes")
        if self.spec.crc32c is not None and self.crc != self.spec.crc32c:
            raise InvalidArgument(f"header.crc32c = {self.spec.crc32c:#010x} but the bytes have CRC-32C "
                                  f"{self.crc:#010x}; nothing was kept")
        return bytes(self.buf)


def grid_from_arrays(a: MeshCells):
    """A pyvista UnstructuredGrid from MeshArrays, with the sizes checked."""
    import pyvista as pv

    pts, types, offsets, conn = a.points, a.cell_types, a.offsets, a.connectivity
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
    grid.point_data["scalars"] = a.scalars
    return grid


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
