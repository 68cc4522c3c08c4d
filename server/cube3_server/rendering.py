"""The render worker pool: device renders (which release the GIL) and encoding, off the event loop.

The pool's queue is ordered by priority with aging: INTERACTIVE frames (a viewer is
steering) go before unary renders and full-quality STILL frames queued up to 50 / 100 ms
earlier, so a camera update does not wait behind other viewers' refinement frames, and
steering cannot starve the rest. A stream's job reads the newest view
when a worker takes it (latest wins in the queue too, not only on the wire). A stream's
still frame carries a cube3.CancelToken: a newer camera update cancels it, the device stops
between tiles and the worker is free for the update within a tile's time.
"""
from __future__ import annotations

import asyncio
import collections
import itertools
import os
import threading
import time

import numpy as np

import cube3
from cube3 import vocabulary as voc
from cube3.frame_codec import encode
from cube3.mesh_proxy import MeshProxy
from cube3_wire.types import Rendered, View

from .errors import InvalidArgument
from .looks import PresetResolver
from .render_group import GroupVolume, RenderGroup

# Samples along one ray across the volume's diagonal: a bound on the cost of one frame, so
# that a tiny sample_distance (1e-9) cannot hold a render worker for hours. 65536 samples
# still oversample a 4096^3 volume's diagonal 9-fold.
MAX_SAMPLES_PER_RAY = 1 << 16


def check_cost(volume, view: View) -> None:
    sd = view.kwargs.get("sample_distance")
    if not sd:
        return
    x0, x1, y0, y1, z0, z1 = volume.bounds
    diagonal = max(float(np.sqrt((x1 - x0) ** 2 + (y1 - y0) ** 2 + (z1 - z0) ** 2)), min(volume.spacing))
    if diagonal / sd > MAX_SAMPLES_PER_RAY:
        raise InvalidArgument(f"params.sample_distance = {sd:g} needs {diagonal / sd:.3g} samples per ray across "
                              f"this volume's diagonal ({diagonal:g}); at most {MAX_SAMPLES_PER_RAY} "
                              f"(sample_distance >= {diagonal / MAX_SAMPLES_PER_RAY:.3g})")


INTERACTIVE, NORMAL, STILL = 0, 1, 2


# How long a job of each priority may be overtaken by later jobs of a higher priority: the
# queue serves the earliest (arrival + slack) first. Steering frames go first, yet viewers
# that steer without pause cannot starve unary renders or still frames (a strict priority
# did: 8 steering viewers cut a soak's Render calls from ~195 to 38 per second).
SLACK_S = {INTERACTIVE: 0.0, NORMAL: 0.05, STILL: 0.1}


class PriorityPool:
    """`workers` threads taking jobs by deadline (arrival + SLACK_S of the job's priority;
    arrival order within a priority), plus `lanes` threads that take only INTERACTIVE jobs and
    only while every worker is busy: a steering frame then starts while a still frame or a
    unary render (which cannot be interrupted) occupies the workers, instead of waiting for it.
    (A lane that also took jobs when a worker was free made steady steering slower: frames
    alternating between two devices rendered in 24-31 instead of 14-15 ms.) A worker whose
    render was cancelled (mark_cancellable, then the token's cancel()) counts as free: it
    stops within a tile, so the lane leaves the steering frame to it (and its warm device).
    Results go to asyncio futures. `clock` is for tests."""

    def __init__(self, workers: int, name: str, lanes: int = 0, clock=time.monotonic):
        self._queues: dict[int, collections.deque] = {p: collections.deque() for p in SLACK_S}
        self._clock = clock
        self._seq = itertools.count()
        self._cv = threading.Condition()
        self._closed = False
        self._idle = 0  # workers (not lanes) waiting for a job
        self._cancellable: dict[int, cube3.CancelToken] = {}  # thread id -> CancelToken of its render
        self._threads = [threading.Thread(target=self._work, args=(False,), name=f"{name}-{k}", daemon=True)
                         for k in range(workers)]
        self._threads += [threading.Thread(target=self._work, args=(True,), name=f"{name}-interactive-{k}",
                                           daemon=True) for k in range(lanes)]
        for t in self._threads:
            t.start()

    def submit(self, priority: int, fn, *args) -> asyncio.Future:
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        with self._cv:
            if self._closed:
                raise RuntimeError("the render pool is shut down")
            self._queues[priority].append((self._clock() + SLACK_S[priority], next(self._seq), fn, args, fut, loop))
            self._cv.notify_all()
        return fut

    def pending(self) -> list[int]:
        """Priorities of the queued jobs, in the order a worker would take them (for tests)."""
        with self._cv:
            return [p for _, _, p in sorted((job[0], job[1], p) for p, q in self._queues.items() for job in q)]

    def _next_locked(self, interactive_only: bool):
        if interactive_only:
            q = self._queues[INTERACTIVE]
            return q.popleft() if q else None
        heads = [q for q in self._queues.values() if q]
        if not heads:
            return None
        return min(heads, key=lambda q: q[0][:2]).popleft()

    def mark_cancellable(self, token) -> None:
        """Called by a job on its worker thread: its render stops promptly once `token` is
        cancelled (the fast engine checks between tiles), so the worker is then as good as free."""
        with self._cv:
            self._cancellable[threading.get_ident()] = token

    def _freeing_locked(self) -> bool:
        return any(t.cancelled for t in self._cancellable.values())

    def _take_locked(self, lane: bool):
        # A worker is free, or about to be (its render was cancelled): it renders (switching
        # devices costs; measured).
        if lane and (self._idle or self._freeing_locked()):
            return None
        return self._next_locked(lane)

    def _work(self, lane: bool) -> None:
        while True:
            with self._cv:
                if not lane:
                    self._idle += 1
                while not self._closed and (job := self._take_locked(lane)) is None:
                    self._cv.wait()
                if not lane:
                    self._idle -= 1
                    self._cv.notify_all()  # the lane may take steering frames now
                if self._closed:
                    return
            _, _, fn, args, fut, loop = job
            if fut.cancelled():
                continue
            try:
                result, exc = fn(*args), None
            except BaseException as e:  # handed to the awaiting coroutine
                result, exc = None, e
            finally:
                if self._cancellable:
                    with self._cv:
                        self._cancellable.pop(threading.get_ident(), None)
            try:
                loop.call_soon_threadsafe(_resolve, fut, result, exc)
            except RuntimeError:  # the loop is closed
                pass

    def shutdown(self) -> None:
        with self._cv:
            self._closed = True
            jobs = [job for q in self._queues.values() for job in q]
            for q in self._queues.values():
                q.clear()
            self._cv.notify_all()
        for job in jobs:
            fut, loop = job[4], job[5]
            try:
                loop.call_soon_threadsafe(fut.cancel)
            except RuntimeError:
                pass


def _resolve(fut: asyncio.Future, result, exc) -> None:
    if fut.cancelled():
        return
    if exc is not None:
        fut.set_exception(exc)
    else:
        fut.set_result(result)


class Renderer:
    """`workers` threads, each with its own cube3.Device using cores / workers threads.

    One device renders one frame at a time, so reading its volume_version counter right
    after the render in the same thread tells exactly which committed step the frame shows.
    """

    def __init__(self, workers: int = 1, engine: str = "fast", mpi: int = 0):
        self.workers = max(1, int(workers))
        self.engine = engine
        self._threads = max(1, (os.cpu_count() or 1) // self.workers)
        self._local = threading.local()
        self.presets = PresetResolver()
        # One interactive lane: a steering frame need not wait for a still frame being rendered.
        self._pool = PriorityPool(self.workers, "cube3-render", lanes=1)
        local = cube3.Device(engine=engine, threads=1)
        self.loader: cube3.Device | _GroupLoader = local  # makes volumes; never renders
        self.local_loader = local  # volumes that stay on this host (a mesh's level of detail), even with an MPI group
        self.group: RenderGroup | None = None
        if mpi:  # volumes live on an MPI render group (sort-last); meshes stay on this host
            self.group = RenderGroup(int(mpi))
            self.loader = _GroupLoader(self.group, local)

    @property
    def engine_name(self) -> str:
        """The engine volumes render on: "fast", "sim", or "mpi:N" for a render group."""
        return self.group.engine if self.group is not None else self.engine

    def _device(self) -> cube3.Device:
        dev = getattr(self._local, "device", None)
        if dev is None:
            dev = self._local.device = cube3.Device(engine=self.engine, threads=self._threads)
        return dev

    def render_sync(self, target, view: View, cancel=None, encoder=None) -> Rendered:
        """target: a cube3 Volume (ray casting) or a cube3 Mesh (projected tetrahedra).

        cancel: a cube3.CancelToken; once cancelled this raises cube3.RenderCancelled instead
        of returning a frame. The fast engine stops between tiles; the sim engine, meshes and
        the MPI group render to the end first (the frame is dropped all the same).
        encoder: encoder(image, view, cancel) -> bytes, a stream's own encoder for the stream
        encodings (voc.STREAM_ENCODINGS: stateful, so one per stream); others use frame_codec."""
        dev = self._device()
        t0 = time.perf_counter()
        # a preset resolves against the mesh a level of detail stands for (its looks are a mesh's)
        kwargs = self.presets.kwargs(target.mesh if isinstance(target, MeshProxy) else target, view.kwargs)
        k = max(1, int(view.supersample))
        w, h = view.width * k, view.height * k
        if isinstance(target, cube3.Volume):
            tf = kwargs.get("transfer_function")
            if cancel is not None and self.engine == "fast" and getattr(tf, "table2d", None) is None:
                self._pool.mark_cancellable(cancel)
            img = dev.render(target, view.camera, w, h, cancel=cancel, **kwargs)
            version = int(dev.stats().get("volume_version", target.version))
        elif isinstance(target, GroupVolume):
            assert self.group is not None, "a GroupVolume comes from this renderer's group"
            img, version = self.group.render_with_version(target, view.camera, w, h, **kwargs)
        elif isinstance(target, MeshProxy):
            img = target.render(dev, view.camera, w, h, transfer_function=kwargs["transfer_function"],
                                sample_distance=kwargs.get("sample_distance"))
            version = 0
        else:
            img = dev.render_mesh(target, view.camera, w, h, transfer_function=kwargs["transfer_function"])
            version = 0
        if k > 1:  # box filter of premultiplied RGBA: the mean of k x k rays per pixel
            img = np.asarray(img, np.float32).reshape(view.height, k, view.width, k, 4).mean(axis=(1, 3))
        t1 = time.perf_counter()
        if cancel is not None and cancel.cancelled:
            raise cube3.RenderCancelled("render cancelled")
        if view.format in voc.STREAM_ENCODINGS:
            if encoder is None:
                raise InvalidArgument(f"encoding {view.format} is for StreamFrames only")
            data = encoder(img, view, cancel)
        else:
            data = encode(img, view.format, view.quality)
        t2 = time.perf_counter()
        return Rendered(data, view.width, view.height, view.format, view.quality, version,
                        (t1 - t0) * 1e3, (t2 - t1) * 1e3)

    async def render(self, target, view, priority: int = NORMAL, cancel=None, encoder=None):
        """One frame. `view` is a View, or a callable returning (View, tag) that the worker calls
        when it takes the job (so a queued stream frame shows the newest camera); the result is
        then (Rendered, tag). cancel: a cube3.CancelToken (render_sync); cancel it together with
        the awaiting task or future, which then never sees the frame. encoder: render_sync's."""
        if callable(view):
            def job():
                if cancel is not None and cancel.cancelled:
                    raise cube3.RenderCancelled("render cancelled")
                v, tag = view()
                if isinstance(target, (cube3.Volume, GroupVolume)):
                    check_cost(target, v)
                return self.render_sync(target, v, cancel, encoder), tag
            return await self._pool.submit(priority, job)
        if isinstance(target, (cube3.Volume, GroupVolume)):
            check_cost(target, view)
        return await self._pool.submit(priority, self.render_sync, target, view, cancel, encoder)

    async def sort_cells(self, mesh, camera) -> tuple[np.ndarray, float]:
        def sort():
            t0 = time.perf_counter()
            ids = self._device().sort_cells(mesh, camera)
            return ids, (time.perf_counter() - t0) * 1e3
        return await self._pool.submit(NORMAL, sort)

    def close(self) -> None:
        self._pool.shutdown()
        if self.group is not None:
            self.group.close()


class _GroupLoader:
    """Volumes go to the MPI render group, everything else (meshes) to the local device."""

    def __init__(self, group, local: cube3.Device):
        self._group, self._local = group, local

    def load_volume(self, *args, **kwargs):
        return self._group.load_volume(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self._local, name)
