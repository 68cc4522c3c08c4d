"""The blocking client: Client runs an AsyncClient on a private event loop thread, for
scripts and command lines; SyncStream and SyncAcquisition wrap its stream and acquisition."""
from __future__ import annotations

import asyncio
import concurrent.futures
import threading

import numpy as np

from cube3_wire.v1 import render_pb2 as pb

from .aio import AsyncClient
from .frames import Frame


class _LoopThread:
    """An event loop on a daemon thread, for the blocking facade."""

    def __init__(self):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="cube3-client", daemon=True)
        self.thread.start()

    def run(self, coro, timeout=None):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self):
        """Cancel what is still pending (a call's request pump after a refused Acquire, a reader),
        then stop: closing a loop with live tasks printed asyncio's "Event loop is closed" and
        "Task was destroyed but it is pending!" tracebacks at exit."""
        async def cancel_the_rest():
            rest = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in rest:
                t.cancel()
            await asyncio.gather(*rest, return_exceptions=True)
            await self.loop.shutdown_asyncgens()

        try:
            self.run(cancel_the_rest(), timeout=5)
        except (TimeoutError, RuntimeError):
            pass  # a task that ignores cancellation: stop anyway
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        # Stopped, not closed: gRPC's completion-queue poller may still hand this loop an event of
        # a call the server broke off (a server restart under a Producer), and a closed loop
        # printed "Exception in callback PollerCompletionQueue._handle_events ... Event loop is
        # closed". The stopped loop takes the callback and never runs it; it goes with the Client.


class Client:
    """The blocking client: AsyncClient's calls, run on a private event loop thread."""

    def __init__(self, address: str, **kwargs):
        lt = _LoopThread()
        self._lt: _LoopThread | None = lt
        self._async = lt.run(_make(address, kwargs))

    def _loop(self) -> _LoopThread:
        if self._lt is None:
            raise RuntimeError("the cube3 Client is closed")
        return self._lt

    def _run(self, coro):
        if self._lt is None:
            coro.close()  # never awaited: say why instead of warning about it
            raise RuntimeError("the cube3 Client is closed")
        return self._lt.run(coro)

    @property
    def aio(self) -> AsyncClient:
        return self._async

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._lt is not None:
            self._lt.run(self._async.close())
            self._lt.stop()
            self._lt = None

    def wait_ready(self, timeout: float = 20.0) -> None:
        self._run(self._async.wait_ready(timeout))

    @property
    def session_id(self) -> str:
        return self._run(self._async.session())

    def upload_volume(self, name, array, **kwargs) -> pb.DatasetInfo:
        return self._run(self._async.upload_volume(name, array, **kwargs))

    def upload_mesh(self, name, grid_or_path, **kwargs) -> pb.DatasetInfo:
        return self._run(self._async.upload_mesh(name, grid_or_path, **kwargs))

    def sort_cells(self, dataset, camera) -> np.ndarray:
        return self._run(self._async.sort_cells(dataset, camera))

    def load_volume(self, name, path, publish: bool = False) -> pb.DatasetInfo:
        return self._run(self._async.load_volume(name, path, publish))

    def get_dataset(self, name, wait: float = 0.0) -> pb.DatasetInfo:
        return self._run(self._async.get_dataset(name, wait))

    def delete_dataset(self, name: str) -> None:
        return self._run(self._async.delete_dataset(name))

    def publish_dataset(self, name: str) -> pb.DatasetInfo:
        return self._run(self._async.publish_dataset(name))

    def describe(self) -> pb.DescribeResponse:
        return self._run(self._async.describe())

    def list_datasets(self) -> list[pb.DatasetInfo]:
        return self._run(self._async.list_datasets())

    def render(self, dataset, camera, width, height, **kwargs) -> Frame:
        return self._run(self._async.render(dataset, camera, width, height, **kwargs))

    def stream(self, dataset, camera, width, height, **kwargs) -> SyncStream:
        return SyncStream(self._loop(), self._async.stream(dataset, camera, width, height, **kwargs))

    def acquire(self, dataset, shape, dtype, **kwargs) -> SyncAcquisition:
        return SyncAcquisition(self._loop(), self._async.acquire(dataset, shape, dtype, **kwargs))


async def _make(address, kwargs) -> AsyncClient:
    return AsyncClient(address, **kwargs)


class _SyncWrap:
    """Blocking versions of an async object's coroutine methods."""

    _methods: tuple = ()

    def __init__(self, lt: _LoopThread, inner):
        self._lt, self._inner = lt, inner

    def __getattr__(self, name):
        attr = getattr(self._inner, name)
        if name in self._methods:
            return lambda *a, **k: self._lt.run(attr(*a, **k))
        return attr


class SyncStream(_SyncWrap):
    _methods = ("start", "set_camera", "set_params", "follow_live", "seek", "play", "pause", "close")
    _pending: concurrent.futures.Future | None = None  # next()'s frame still on its way

    def __enter__(self):
        self._lt.run(self._inner.start())
        return self

    def __exit__(self, *exc):
        self._lt.run(self._inner.close())

    def __iter__(self):
        return self

    def __next__(self) -> Frame:
        try:
            return self._lt.run(self._inner.__anext__())
        except StopAsyncIteration:
            raise StopIteration from None

    def next(self, timeout: float | None = None) -> Frame:
        """The next frame; TimeoutError after `timeout` seconds, and the frame still on its way
        is the one a later next() returns (none is lost to a short timeout)."""
        if self._pending is None:
            self._pending = asyncio.run_coroutine_threadsafe(self._inner.__anext__(), self._lt.loop)
        pending = self._pending
        try:
            return pending.result(timeout)
        finally:
            if pending.done():
                self._pending = None


class SyncAcquisition(_SyncWrap):
    _methods = ("start", "send_slab", "send_step", "next_ack", "finish")

    def __enter__(self):
        self._lt.run(self._inner.start())
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self._lt.run(self._inner.finish())
        else:
            self._lt.loop.call_soon_threadsafe(self._inner.abort)

    def abort(self):
        self._lt.loop.call_soon_threadsafe(self._inner.abort)
