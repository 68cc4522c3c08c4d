"""One Acquire call of the client: a producer's time steps, sent as slabs, acknowledged by step."""
from __future__ import annotations

import asyncio
import itertools
from typing import TYPE_CHECKING

import google_crc32c
import grpc
import numpy as np

from cube3_wire.names import DTYPE_ENUM, POLICY_ENUM
from cube3_wire.slab import encode_slab_request
from cube3_wire.v1 import acquisition_pb2 as apb

from .channel import DEFAULT_CHUNK, drain

if TYPE_CHECKING:
    from .aio import AsyncClient


def _serialize_request(msg) -> bytes:
    return msg if isinstance(msg, bytes) else msg.SerializeToString()


class Acquisition:
    """One Acquire call: `ready` tells where the series stands; send_step() each step."""

    def __init__(self, client: AsyncClient, dataset, shape, dtype, spacing, origin, scalar_range, back_pressure,
                 block_timeout, append: bool = False, direction=None, patient_frame: str = ""):
        if back_pressure not in POLICY_ENUM:
            raise ValueError(f"back_pressure = {back_pressure!r} is not one of {', '.join(POLICY_ENUM)}")
        if len(shape) != 3:
            raise ValueError(f"shape {shape} must be (nz, ny, nx)")
        self._client = client
        self.shape = tuple(int(s) for s in shape)
        self.dtype = dtype.newbyteorder("<")
        nz, ny, nx = self.shape
        self._start = apb.AcquireStart(dataset=dataset, dims=[nx, ny, nz], dtype=DTYPE_ENUM[self.dtype],
                                       spacing=list(spacing or ()), origin=list(origin or ()),
                                       back_pressure=POLICY_ENUM[back_pressure], block_timeout_s=block_timeout,
                                       append=bool(append), patient_frame=patient_frame,
                                       direction=[] if direction is None else
                                       np.asarray(direction, float).reshape(-1).tolist())
        if scalar_range is not None:
            self._start.scalar_min, self._start.scalar_max = scalar_range
        self._queue: asyncio.Queue = asyncio.Queue(maxsize=8)  # bounded: the producer waits for the wire
        self._call: grpc.aio.StreamStreamCall | None = None
        self.ready: apb.AcquireReady | None = None
        self.acks: asyncio.Queue = asyncio.Queue()
        self._reader: asyncio.Task | None = None
        self.error: grpc.RpcError | None = None

    async def __aenter__(self) -> Acquisition:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.finish()

    async def start(self) -> apb.AcquireReady:
        self._start.session_id = await self._client.session()
        await self._queue.put(apb.AcquireRequest(start=self._start))

        # The stub's method with a serializer that passes slabs encoded by encode_slab_request through.
        acquire = self._client.channel.stream_stream("/cube3.v1.AcquisitionService/Acquire",
                                                     request_serializer=_serialize_request,
                                                     response_deserializer=apb.AcquireResponse.FromString)
        self._call = call = acquire(drain(self._queue), metadata=self._client._metadata)
        first = await call.read()
        if first is grpc.aio.EOF:
            await call  # raises the status
            raise RuntimeError("Acquire ended without an answer")
        self.ready = first.ready
        self._reader = asyncio.get_running_loop().create_task(self._read_acks(call))
        return first.ready

    async def _read_acks(self, call: grpc.aio.StreamStreamCall) -> None:
        try:
            while True:
                msg = await call.read()
                if msg is grpc.aio.EOF:
                    break
                await self.acks.put(msg.ack)
        except grpc.RpcError as exc:
            self.error = exc
        finally:
            await self.acks.put(None)

    async def send_slab(self, step: int, z0: int, data: np.ndarray, checksum: bool = True) -> None:
        """Cross-sections z0 .. z0 + len(data) of a step, split into messages of at most max_chunk_bytes."""
        if self.error is not None:
            raise self.error
        data = np.ascontiguousarray(data, dtype=self.dtype)
        _, ny, nx = self.shape
        if data.ndim != 3 or data.shape[1:] != (ny, nx):
            raise ValueError(f"slab shape {data.shape} must be (k, {ny}, {nx})")
        limit = self._client.limits.max_chunk_bytes if self._client.limits else DEFAULT_CHUNK
        per = max(1, limit // (ny * nx * self.dtype.itemsize))
        for k in range(0, data.shape[0], per):
            part = data[k:k + per].data.cast("B")
            z1 = z0 + k + part.nbytes // (ny * nx * self.dtype.itemsize)
            crc = google_crc32c.value(part) if checksum else None
            await self._put(encode_slab_request(step, z0 + k, z1, part, crc))

    async def _put(self, msg) -> None:
        """Queue a message for the wire; raises the call's error instead of waiting forever for
        a call that has died (its queue is no longer read)."""
        while True:
            if self.error is not None:
                raise self.error
            try:
                await asyncio.wait_for(self._queue.put(msg), 0.5)
                return
            except asyncio.TimeoutError:
                continue

    async def send_step(self, step: int, volume: np.ndarray, slabs: int = 1) -> None:
        """A whole step, as `slabs` slabs of cross-sections (returns once queued for the wire)."""
        nz = self.shape[0]
        if volume.shape != self.shape:
            raise ValueError(f"step {step}: volume shape {volume.shape} differs from the series' {self.shape}")
        bounds = np.linspace(0, nz, max(1, min(slabs, nz)) + 1).astype(int)
        for z0, z1 in itertools.pairwise(bounds):
            await self.send_slab(step, int(z0), volume[z0:z1])

    def ack_ready(self) -> bool:
        """An acknowledgement (or the end of the stream) has arrived: next_ack() would not wait."""
        return not self.acks.empty()

    async def next_ack(self, timeout: float | None = None) -> apb.StepAck | None:
        """The next acknowledgement, or None once the stream has ended (see .error)."""
        ack = await asyncio.wait_for(self.acks.get(), timeout)
        if ack is None:
            await self.acks.put(None)  # stay ended for later callers
        return ack

    async def finish(self) -> list[apb.StepAck]:
        """End the stream and collect the remaining acknowledgements; raises the stream's error."""
        await self._queue.put(None)
        rest = []
        if self._reader is not None:
            while (ack := await self.next_ack()) is not None:
                rest.append(ack)
        if self.error is not None:
            raise self.error
        return rest

    def abort(self) -> None:
        """Cancel the call at once (a scanner that dies): the partial step is discarded."""
        if self._call is not None:
            self._call.cancel()
