"""The host: sessions, datasets, time series and rendering as plain async methods.

The gRPC servicers (servicers.py) only translate messages to these calls and errors
to status codes; tests and benchmarks can drive a Host directly.
"""
from __future__ import annotations

import asyncio
import collections
import logging
import tempfile
import time
from pathlib import Path

import numpy as np

import cube3
from cube3 import orientation, phantoms
from cube3.io import read_volume_file
from cube3.mesh_proxy import MeshProxy, grid_for
from cube3_wire import decode as P
from cube3_wire.types import MeshSpec, Rendered, UploadSpec, View

from .auth import ANONYMOUS, CALLER, Principal, Principals
from .config import ServerConfig
from .datasets import (
    Dataset,
    DatasetRegistry,
    MeshDataset,
    MeshUpload,
    Upload,
    builtin_shell,
    confine,
    grid_from_arrays,
)
from .errors import FailedPrecondition, InvalidArgument, NotFound, PermissionDenied
from .recorder import COMPRESSIONS
from .rendering import Renderer
from .sessions import Session, SessionManager

log = logging.getLogger("cube3.host")
BUILTIN = "shell"  # built-in datasets, never deleted: a test fixture, and the default to look at
BUILTIN_HEAD = "head"  # a 3D Shepp-Logan head in RAS (cube3.phantoms): turning it shows
BUILTINS = (BUILTIN_HEAD, BUILTIN)


class Host:
    def __init__(self, config: ServerConfig):
        self.config = config
        self.limits = config.limits
        self.sessions = SessionManager(config.limits)
        if config.token and config.token_file:
            raise ValueError("give --token or --token-file, not both")
        self.principals = Principals.read(config.token_file) if config.token_file else Principals.single(config.token)
        self.datasets = DatasetRegistry()
        self.renderer = Renderer(config.render_workers, config.engine, config.mpi)
        self.record_temporary = config.record_dir is None  # deleted at shutdown
        if config.record_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="cube3-recordings-")
            config.record_dir = Path(self._tmp.name)
        self.record_dir = Path(config.record_dir)
        self.record_dir.mkdir(parents=True, exist_ok=True)
        if config.record_compression not in COMPRESSIONS:
            raise ValueError(f"record_compression {config.record_compression!r} is not one of "
                             f"{', '.join(COMPRESSIONS)}")
        self.record_compression = config.record_compression
        self._step_cache: collections.OrderedDict[tuple[str, int], tuple[cube3.Volume, Dataset]] = \
            collections.OrderedDict()
        self._reaper: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()  # background work (levels of detail), cancelled at stop

    # ------------------------------------------------------------ lifecycle
    async def start(self) -> None:
        vol = self.renderer.loader.load_volume(builtin_shell(), scalar_range=(0.0, 1.0))
        self.datasets.add(Dataset(BUILTIN, vol))
        spacing, origin = phantoms.head_geometry()
        head = self.renderer.loader.load_volume(phantoms.shepp_logan(), spacing, origin, (0.0, 1.0))
        self.datasets.add(Dataset(BUILTIN_HEAD, head, patient_frame=orientation.PATIENT_FRAME))
        from .acquisition import reopen_recordings

        for ds in await asyncio.to_thread(reopen_recordings, self.record_dir, self.renderer.loader):
            self.datasets.add(ds)
            log.info("reopened recording %s: %d steps", ds.name, len(ds.recorder.steps()))
        self._reaper = asyncio.get_running_loop().create_task(self._reap())

    async def stop(self) -> None:
        if self._reaper:
            self._reaper.cancel()
        for task in list(self._tasks):
            task.cancel()
        self.renderer.close()

    def _background(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _reap(self) -> None:
        """Close idle sessions and free what they uploaded."""
        while True:
            await asyncio.sleep(min(5.0, max(0.05, self.limits.idle_timeout_s / 4)))
            try:
                for s in self.sessions.expire_idle():
                    self._free(s)
            except Exception:  # the reaper must never die
                log.exception("session reaper")

    def _free(self, s: Session) -> None:
        for name in list(s.datasets):
            ds = self.datasets.find(name)
            if ds is not None and ds.owner == s.id and not (ds.time_series or ds.published):
                self.datasets.remove(name)
        s.datasets.clear()
        log.info("session %s closed (%s)", s.id[:8], s.client_name)

    # ------------------------------------------------------------ sessions
    def open_session(self, client_name: str, principal: Principal = ANONYMOUS) -> Session:
        return self.sessions.open(client_name, principal)

    def close_session(self, session_id: str) -> None:
        s = self.sessions.close(session_id)
        self._free(s)

    def session(self, session_id: str) -> Session:
        """The open session, if the calling principal opened it (an admin: any)."""
        s = self.sessions.get(session_id)
        caller = CALLER.get()
        if caller is not None and caller.name != s.principal.name and caller.role != "admin":
            raise NotFound(f"session_id {session_id!r} is not an open session of {caller.name}")
        return s

    # ------------------------------------------------------------ datasets
    async def upload(self, session_id: str, spec: UploadSpec, chunks) -> Dataset:
        """Device.load_volume(array) over the wire; nothing is kept unless every check passes."""
        session = self.session(session_id)
        up = Upload(spec, self.limits.max_chunk_bytes)
        self.datasets.check_free(spec.name)
        self.sessions.reserve(session, up.total, f"upload {spec.name!r}")
        try:
            async for chunk in chunks:
                up.add(chunk)
            data = up.finish()
            lo_hi = spec.scalar_range or (float(data.min()), float(data.max()))
            vol = await asyncio.to_thread(self.renderer.loader.load_volume, data, spec.spacing, spec.origin, lo_hi,
                                          direction=spec.direction)
            ds = self.datasets.add(Dataset(spec.name, vol, owner=session.id, published=spec.publish,
                                           owner_principal=session.principal.name, patient_frame=spec.patient_frame))
        except BaseException:
            self.sessions.release(session, up.total)
            raise
        session.datasets.add(ds.name)
        return ds

    async def upload_mesh(self, session_id: str, spec: MeshSpec, chunks) -> Dataset:
        """Device.load_mesh over the wire: .vtu/.vtk bytes (checked like volumes) or arrays."""
        import os

        session = self.session(session_id)
        self.datasets.check_free(spec.name)
        scalars, fmt = spec.scalars, spec.suffix
        if spec.cells is not None:
            async for _ in chunks:
                raise InvalidArgument("MESH_FORMAT_ARRAYS takes no chunks")
            grid = grid_from_arrays(spec.cells)
            nbytes = spec.cells.nbytes
            mesh = await asyncio.to_thread(self.renderer.loader.load_mesh, grid, scalars)
        else:
            assert fmt is not None, "a mesh spec without cells holds file bytes"
            up = MeshUpload(spec, self.limits.max_chunk_bytes,
                            self.limits.max_session_bytes - session.bytes_held)
            async for chunk in chunks:
                up.add(chunk)
            data = up.finish()
            nbytes = len(data)
            fd, path = tempfile.mkstemp(suffix=fmt, prefix="cube3-mesh-")
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(data)
                mesh = await asyncio.to_thread(self.renderer.loader.load_mesh, path, scalars)
            finally:
                os.unlink(path)
        lod = 0 <= self.config.mesh_lod_min_tets <= mesh.n_tets
        if lod:  # the level of detail's grid counts as the session's bytes too
            dims = grid_for(mesh.bounds, mesh.n_tets)[0]
            nbytes += 4 * dims[0] * dims[1] * dims[2]
        self.sessions.reserve(session, nbytes, f"mesh {spec.name!r}")
        mds = MeshDataset(spec.name, mesh, owner=session.id, nbytes=nbytes, published=spec.publish,
                          owner_principal=session.principal.name)
        ds = self.datasets.add(mds)
        session.datasets.add(ds.name)
        if lod:
            self._background(self._build_proxy(mds))
        return ds

    async def _build_proxy(self, ds: MeshDataset) -> None:
        """The mesh's level of detail (cube3.mesh_proxy), built off the event loop; its streams
        steer on it from the next interactive frame. A failure is logged: they keep projecting
        tetrahedra."""
        try:
            t0 = time.perf_counter()
            proxy = await asyncio.to_thread(MeshProxy, self.renderer.local_loader, ds.mesh)
            ds.proxy = proxy
            log.info("mesh %r: level of detail %s grid in %.0f ms", ds.name, "x".join(map(str, proxy.dims)),
                     (time.perf_counter() - t0) * 1e3)
        except Exception:  # logged; the mesh renders without it
            log.exception("mesh %r: no level of detail", ds.name)

    async def sort_cells(self, session_id: str, name: str, camera) -> tuple[np.ndarray, float]:
        self.session(session_id)
        ds = self.datasets.get(name, session_id)
        if not isinstance(ds, MeshDataset):
            raise InvalidArgument(f"dataset {name!r} is a volume; SortCells takes a mesh")
        return await self.renderer.sort_cells(ds.mesh, camera)

    async def load_path(self, session_id: str, name: str, path: str, publish: bool = False) -> Dataset:
        session = self.session(session_id)
        P.dataset_name("name", name)
        full = confine(self.config.data_root, path)
        self.datasets.check_free(name)
        try:
            vf = await asyncio.to_thread(read_volume_file, str(full))
            vol = await asyncio.to_thread(self.renderer.loader.load_volume, vf.data, vf.spacing, vf.origin,
                                          direction=vf.direction)
        except (ValueError, TypeError, OSError) as exc:
            raise InvalidArgument(f"path {path!r}: {exc}") from None
        nbytes = int(np.prod(vol.shape)) * vol.dtype.itemsize
        self.sessions.reserve(session, nbytes, f"volume {path!r}")
        ds = self.datasets.add(Dataset(name, vol, owner=session.id, shared=True, published=publish,
                                       owner_principal=session.principal.name, patient_frame=vf.patient_frame))
        session.datasets.add(name)
        return ds

    async def get_dataset(self, session_id: str, name: str, wait_s: float = 0.0) -> Dataset:
        self.session(session_id)
        if not wait_s > 0:
            return self.datasets.get(name, session_id)
        return await self.datasets.wait_for(name, min(float(wait_s), self.limits.unary_deadline_s - 1), session_id)

    def list_datasets(self, session_id: str) -> list[Dataset]:
        self.session(session_id)
        return sorted(self.datasets.visible(session_id), key=lambda d: d.name)

    def _owned(self, session_id: str, name: str, what: str) -> Dataset:
        """A dataset the session's principal made (an admin: any but the built-in one)."""
        session = self.session(session_id)
        ds = self.datasets.get(name, session_id)
        who = session.principal
        if name in BUILTINS:
            raise PermissionDenied(f"dataset {name!r} is built into the server; no one may {what} it")
        if ds.owner_principal != who.name and who.role != "admin":
            owner = f"{ds.owner_principal}'s" if ds.owner_principal else "the server's (a reopened recording)"
            raise PermissionDenied(f"dataset {name!r} is {owner}; {who.name} (role {who.role}) may {what} only "
                                   "its own datasets")
        return ds

    async def delete_dataset(self, session_id: str, name: str) -> None:
        """Free a dataset this session made; a time series' recording is deleted with it."""
        ds = self._owned(session_id, name, "delete")
        if ds.producer:
            raise FailedPrecondition(f"dataset {name!r} has a producer streaming steps to it; end that first")
        self.datasets.remove(name)
        owner = self.sessions.find(ds.owner) if ds.owner else None
        if owner is not None:  # the bytes go back to the session that holds them
            owner.datasets.discard(name)
            if not ds.time_series:
                self.sessions.release(owner, ds.nbytes)
        for key in [k for k in self._step_cache if k[0] == name]:
            del self._step_cache[key]
        if ds.recorder is not None:
            await asyncio.to_thread(ds.recorder.delete)
        log.info("dataset %s deleted by session %s", name, session_id[:8])

    def publish_dataset(self, session_id: str, name: str) -> Dataset:
        ds = self._owned(session_id, name, "publish")
        ds.published = True
        return ds

    # ------------------------------------------------------------ frames
    async def volume_for(self, ds: Dataset, step: int | None) -> tuple[object, Dataset]:
        """What to render (the live volume, a recorded step loaded from disk and kept in a small
        LRU cache, or a mesh) and the dataset that tells the step of a version."""
        if isinstance(ds, MeshDataset):
            if step is not None:
                raise InvalidArgument(f"time_step = {step}: dataset {ds.name!r} is a mesh, not a time series")
            return ds.mesh, ds
        if step is None:
            return ds.volume, ds
        if ds.recorder is None:
            raise InvalidArgument(f"time_step = {step}: dataset {ds.name!r} is not a time series")
        key = (ds.name, int(step))
        hit = self._step_cache.get(key)
        if hit is not None:
            self._step_cache.move_to_end(key)
            return hit
        if not ds.recorder.has(step):
            raise NotFound(f"time_step = {step} is not recorded for dataset {ds.name!r} "
                           f"(recorded: {ds.recorder.describe_steps()})")
        data = await asyncio.to_thread(ds.recorder.read, step)
        vol = await asyncio.to_thread(self.renderer.loader.load_volume, data, ds.volume.spacing,
                                      ds.volume.origin, ds.volume.scalar_range, direction=ds.volume.direction)
        holder = Dataset(f"{ds.name}@{step}", vol, time_series=True, step=int(step))
        self._step_cache[key] = (vol, holder)
        while len(self._step_cache) > 4:
            self._step_cache.popitem(last=False)
        return vol, holder

    async def render(self, session_id: str, name: str, view: View, step: int | None = None
                     ) -> tuple[Rendered, int]:
        self.session(session_id)
        ds = self.datasets.get(name, session_id)
        vol, holder = await self.volume_for(ds, step)
        out = await self.renderer.render(vol, view)
        return out, holder.step_of(out.version)
