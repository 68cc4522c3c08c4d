"""The Cube-3 client library: AsyncClient (asyncio) and Client (the same calls, blocking).

    async with AsyncClient("127.0.0.1:50051") as c:
        info = await c.upload_volume("head", array)
        frame = await c.render("head", camera, 512, 512, mode="mip", encoding="jpeg")
        async with c.stream("head", camera, 512, 512) as s:
            async for frame in s:            # latest wins: never a backlog
                await s.set_camera(camera.orbit(5))

    with Client("127.0.0.1:50051") as c:     # blocking, for scripts and CLIs
        frame = c.render("shell", camera, 256, 256)
        image = frame.image()                # decoded numpy array

Every unary call has a deadline (timeout=, default 30 s); keepalive settings match the
server's (see cube3_server.config); token= sends 'authorization: Bearer TOKEN'.
"""
from __future__ import annotations

import asyncio
import threading
import time
from dataclasses import dataclass, field

import google_crc32c
import grpc
import numpy as np

from cube3.v1 import acquisition_pb2 as apb
from cube3.v1 import acquisition_pb2_grpc, render_pb2 as pb, render_pb2_grpc

from .convert import DTYPE_ENUM, FORMAT_NAMES, camera_message, render_params

MiB = 1 << 20
DEFAULT_CHUNK = 4 * MiB
# Ping every 30 s only while calls are active: above the server's 10 s minimum ping interval.
KEEPALIVE_OPTIONS = [
    ("grpc.keepalive_time_ms", 30_000),
    ("grpc.keepalive_timeout_ms", 20_000),
    ("grpc.keepalive_permit_without_calls", 0),
    ("grpc.http2.max_pings_without_data", 0),
]
CHANNEL_OPTIONS = KEEPALIVE_OPTIONS + [
    ("grpc.max_receive_message_length", 4096 * 4096 * 16 + MiB),  # the largest frame the server sends
    ("grpc.max_send_message_length", DEFAULT_CHUNK + 64 * 1024),
]


@dataclass
class Frame:
    """A frame as received: the encoded bytes and what the server says about them."""

    sequence: int
    time_step: int
    width: int
    height: int
    format: str
    data: bytes
    render_ms: float
    encode_ms: float
    interactive: bool
    quality: int
    params_generation: int
    received: float = field(default_factory=time.perf_counter)  # local perf_counter at arrival

    @classmethod
    def from_message(cls, m: pb.Frame) -> "Frame":
        return cls(m.sequence, m.time_step, m.width, m.height, FORMAT_NAMES.get(m.format, str(m.format)), m.data,
                   m.render_ms, m.encode_ms, m.interactive, m.quality, m.params_generation)

    def image(self) -> np.ndarray:
        """Decoded pixels: uint8 (h, w, 4) for rgba8/png, (h, w, 3) for jpeg, float32 (h, w, 4) for exr."""
        from cube3_server.encoders import decode

        return decode(self.data, self.format, self.width, self.height)

    def save(self, path) -> None:
        """Write the frame as an image file (the format follows the extension), through OIIO."""
        from cube3.image_io import write_image

        img = self.image()
        if img.dtype == np.uint8:
            img = img.astype(np.float32) / 255.0
        if img.shape[2] == 3:
            img = np.concatenate([img, np.ones_like(img[..., :1])], axis=2)
        write_image(path, img)


async def _drain(queue: asyncio.Queue):
    """A request iterator fed by a queue; None ends it."""
    while True:
        msg = await queue.get()
        if msg is None:
            return
        yield msg


class AsyncClient:
    """asyncio client; one session per client, opened on first use."""

    def __init__(self, address: str, *, token: str | None = None, root_certificates: bytes | None = None,
                 timeout: float = 30.0, client_name: str = "cube3_client"):
        self.address = address
        self.timeout = timeout
        self.client_name = client_name
        self._metadata = (("authorization", f"Bearer {token}"),) if token else ()
        if root_certificates is not None:
            creds = grpc.ssl_channel_credentials(root_certificates=root_certificates)
            self.channel = grpc.aio.secure_channel(address, creds, options=CHANNEL_OPTIONS)
        else:
            self.channel = grpc.aio.insecure_channel(address, options=CHANNEL_OPTIONS)
        self.render_stub = render_pb2_grpc.RenderServiceStub(self.channel)
        self.acq_stub = acquisition_pb2_grpc.AcquisitionServiceStub(self.channel)
        self.session_id: str | None = None
        self.limits: pb.SessionLimits | None = None

    async def __aenter__(self) -> "AsyncClient":
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def wait_ready(self, timeout: float = 20.0) -> None:
        await asyncio.wait_for(self.channel.channel_ready(), timeout)

    async def session(self) -> str:
        if self.session_id is None:
            r = await self.render_stub.OpenSession(pb.OpenSessionRequest(client_name=self.client_name),
                                                   timeout=self.timeout, metadata=self._metadata)
            self.session_id, self.limits = r.session_id, r.limits
        return self.session_id

    async def close(self) -> None:
        if self.session_id is not None:
            try:
                await self.render_stub.CloseSession(pb.CloseSessionRequest(session_id=self.session_id),
                                                    timeout=5, metadata=self._metadata)
            except grpc.RpcError:
                pass
            self.session_id = None
        await self.channel.close()

    # ------------------------------------------------------------ datasets
    async def upload_volume(self, name: str, array: np.ndarray, spacing=None, origin=None, scalar_range=None,
                            chunk_bytes: int | None = None, crc32c: int | None = None,
                            total_bytes: int | None = None) -> pb.DatasetInfo:
        """Device.load_volume(array) on the server. crc32c/total_bytes override the computed
        values (for tests of the server's checks)."""
        sid = await self.session()
        arr = np.ascontiguousarray(array)
        if arr.ndim != 3 or arr.dtype.newbyteorder("<") not in DTYPE_ENUM:
            raise ValueError(f"array must be 3D uint8/uint16/float32, got {arr.dtype} {arr.shape}")
        raw = memoryview(arr.astype(arr.dtype.newbyteorder("<"), copy=False)).cast("B")
        nz, ny, nx = arr.shape
        hdr = pb.UploadHeader(session_id=sid, name=name, dims=[nx, ny, nz],
                              dtype=DTYPE_ENUM[arr.dtype.newbyteorder("<")],
                              spacing=list(spacing or ()), origin=list(origin or ()),
                              total_bytes=raw.nbytes if total_bytes is None else total_bytes,
                              crc32c=google_crc32c.value(raw) if crc32c is None else crc32c)
        if scalar_range is not None:
            hdr.scalar_min, hdr.scalar_max = scalar_range
        step = chunk_bytes or (self.limits.max_chunk_bytes if self.limits else DEFAULT_CHUNK)

        def messages():
            yield pb.UploadVolumeRequest(header=hdr)
            for i in range(0, raw.nbytes, step):
                yield pb.UploadVolumeRequest(chunk=bytes(raw[i:i + step]))

        return await self.render_stub.UploadVolume(messages(), timeout=max(self.timeout, raw.nbytes / 50e6),
                                                   metadata=self._metadata)

    async def upload_mesh(self, name: str, grid_or_path, scalars: str | None = None,
                          chunk_bytes: int | None = None) -> pb.DatasetInfo:
        """Device.load_mesh on the server: a .vtu/.vtk file or a pyvista UnstructuredGrid (sent as .vtu)."""
        import os
        import tempfile

        sid = await self.session()
        if isinstance(grid_or_path, (str, os.PathLike)):
            path = os.fspath(grid_or_path)
            with open(path, "rb") as f:
                data = f.read()
            fmt = pb.MESH_FORMAT_VTK if path.lower().endswith(".vtk") else pb.MESH_FORMAT_VTU
        else:
            with tempfile.TemporaryDirectory() as d:
                p = os.path.join(d, "mesh.vtu")
                grid_or_path.save(p)
                with open(p, "rb") as f:
                    data = f.read()
            fmt = pb.MESH_FORMAT_VTU
        hdr = pb.MeshHeader(session_id=sid, name=name, format=fmt, total_bytes=len(data),
                            crc32c=google_crc32c.value(data), scalars=scalars or "")
        step = chunk_bytes or (self.limits.max_chunk_bytes if self.limits else DEFAULT_CHUNK)

        def messages():
            yield pb.UploadMeshRequest(header=hdr)
            for i in range(0, len(data), step):
                yield pb.UploadMeshRequest(chunk=data[i:i + step])

        return await self.render_stub.UploadMesh(messages(), timeout=self.timeout, metadata=self._metadata)

    async def sort_cells(self, dataset: str, camera) -> np.ndarray:
        """Device.sort_cells on the server: cell ids back to front."""
        sid = await self.session()
        r = await self.render_stub.SortCells(pb.SortCellsRequest(session_id=sid, dataset=dataset,
                                                                 camera=camera_message(camera)),
                                             timeout=self.timeout, metadata=self._metadata)
        return np.asarray(r.cell_ids, np.int64)

    async def load_volume(self, name: str, path: str) -> pb.DatasetInfo:
        """Device.load_volume(path) for a file under the server's data root."""
        sid = await self.session()
        return await self.render_stub.LoadVolume(pb.LoadVolumeRequest(session_id=sid, name=name, path=path),
                                                 timeout=self.timeout, metadata=self._metadata)

    async def get_dataset(self, name: str, wait: float = 0.0) -> pb.DatasetInfo:
        sid = await self.session()
        return await self.render_stub.GetDataset(pb.GetDatasetRequest(session_id=sid, name=name, wait_s=wait),
                                                 timeout=self.timeout + wait, metadata=self._metadata)

    async def list_datasets(self) -> list[pb.DatasetInfo]:
        sid = await self.session()
        r = await self.render_stub.ListDatasets(pb.ListDatasetsRequest(session_id=sid), timeout=self.timeout,
                                                metadata=self._metadata)
        return list(r.datasets)

    # ------------------------------------------------------------ frames
    async def render(self, dataset: str, camera, width: int, height: int, *, time_step: int | None = None,
                     **params) -> Frame:
        """Device.render on the server: one encoded frame (params as in cube3.Device.render,
        plus encoding='png'|'jpeg'|'rgba8'|'exr_float'|'exr_half' and quality=)."""
        sid = await self.session()
        req = pb.RenderRequest(session_id=sid, dataset=dataset, params=render_params(camera, width, height, **params))
        if time_step is not None:
            req.time_step = time_step
        return Frame.from_message(await self.render_stub.Render(req, timeout=self.timeout, metadata=self._metadata))

    def stream(self, dataset: str, camera, width: int, height: int, *, wait: float = 0.0,
               interaction: dict | None = None, **params) -> "FrameStream":
        """A StreamFrames call: iterate frames; steer with set_camera/set_params/seek/play/pause."""
        return FrameStream(self, dataset, render_params(camera, width, height, **params), wait, interaction)

    def acquire(self, dataset: str, shape, dtype, *, spacing=None, origin=None, scalar_range=None,
                back_pressure: str = "drop_oldest", block_timeout: float = 0.0) -> "Acquisition":
        """An Acquire call: send steps (whole or as slabs), receive acknowledgements."""
        return Acquisition(self, dataset, shape, np.dtype(dtype), spacing, origin, scalar_range, back_pressure,
                           block_timeout)


class FrameStream:
    """One StreamFrames call. Async iterator of Frame; at most one frame is in flight."""

    def __init__(self, client: AsyncClient, dataset: str, params: pb.RenderParams, wait: float,
                 interaction: dict | None):
        self._client = client
        self._dataset = dataset
        self._params = params
        self._wait = wait
        self._interaction = pb.Interaction(**(interaction or {}))
        self._queue: asyncio.Queue = asyncio.Queue()
        self._call = None
        self.generation = 0  # updates sent so far; frames echo the one they answer

    async def __aenter__(self) -> "FrameStream":
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def start(self) -> None:
        sid = await self._client.session()
        await self._queue.put(pb.StreamRequest(start=pb.StreamStart(
            session_id=sid, dataset=self._dataset, params=self._params, interaction=self._interaction,
            wait_s=self._wait)))

        self._call = self._client.render_stub.StreamFrames(_drain(self._queue), metadata=self._client._metadata)

    async def _send(self, msg: pb.StreamRequest) -> int:
        self.generation += 1
        await self._queue.put(msg)
        return self.generation

    async def set_camera(self, camera) -> int:
        return await self._send(pb.StreamRequest(camera=camera_message(camera)))

    async def set_params(self, camera, width: int, height: int, **params) -> int:
        return await self._send(pb.StreamRequest(params=render_params(camera, width, height, **params)))

    async def follow_live(self) -> int:
        return await self._send(pb.StreamRequest(time=pb.TimeControl(action=pb.TimeControl.FOLLOW_LIVE)))

    async def seek(self, step: int) -> int:
        return await self._send(pb.StreamRequest(time=pb.TimeControl(action=pb.TimeControl.SEEK, step=step)))

    async def play(self, start: int = 0, steps_per_second: float = 10.0, loop: bool = False) -> int:
        return await self._send(pb.StreamRequest(time=pb.TimeControl(
            action=pb.TimeControl.PLAY, step=start, steps_per_second=steps_per_second, loop=loop)))

    async def pause(self) -> int:
        return await self._send(pb.StreamRequest(time=pb.TimeControl(action=pb.TimeControl.PAUSE)))

    def __aiter__(self):
        return self

    async def __anext__(self) -> Frame:
        if self._call is None:
            await self.start()
        msg = await self._call.read()
        if msg is grpc.aio.EOF:
            raise StopAsyncIteration
        return Frame.from_message(msg)

    async def close(self) -> None:
        await self._queue.put(None)
        if self._call is not None:
            self._call.cancel()


_POLICY = {"drop_oldest": apb.DROP_OLDEST, "block": apb.BLOCK}


def _varint(v: int) -> bytes:
    v &= (1 << 64) - 1  # int64: two's complement, as protobuf encodes negative values
    out = bytearray()
    while True:
        b = v & 0x7F
        v >>= 7
        if v:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def encode_slab_request(step: int, z0: int, z1: int, data, crc32c: int | None) -> bytes:
    """AcquireRequest{slab: StepSlab{step, z0, z1, data, crc32c}} in protobuf wire format, built
    with one copy of `data` (a bytes-like object): the message classes would copy it three times
    (bytes(), the message's own buffer, SerializeToString). Fields are written in field order
    with proto3's zero-default fields left out, as SerializeToString does."""
    head = bytearray()
    for field, v in ((1, step), (2, z0), (3, z1)):
        if v:
            head += bytes([field << 3]) + _varint(v)
    n = memoryview(data).nbytes
    if n:
        head += b"\x22" + _varint(n)
    tail = b"" if crc32c is None else b"\x28" + _varint(crc32c)
    inner = len(head) + n + len(tail)
    return b"".join((b"\x12", _varint(inner), head, data, tail))


def _serialize_request(msg) -> bytes:
    return msg if isinstance(msg, bytes) else msg.SerializeToString()


class Acquisition:
    """One Acquire call: `ready` tells where the series stands; send_step() each step."""

    def __init__(self, client: AsyncClient, dataset, shape, dtype, spacing, origin, scalar_range, back_pressure,
                 block_timeout):
        if back_pressure not in _POLICY:
            raise ValueError(f"back_pressure = {back_pressure!r} is not one of {', '.join(_POLICY)}")
        if len(shape) != 3:
            raise ValueError(f"shape {shape} must be (nz, ny, nx)")
        self._client = client
        self.shape = tuple(int(s) for s in shape)
        self.dtype = dtype.newbyteorder("<")
        nz, ny, nx = self.shape
        self._start = apb.AcquireStart(dataset=dataset, dims=[nx, ny, nz], dtype=DTYPE_ENUM[self.dtype],
                                       spacing=list(spacing or ()), origin=list(origin or ()),
                                       back_pressure=_POLICY[back_pressure], block_timeout_s=block_timeout)
        if scalar_range is not None:
            self._start.scalar_min, self._start.scalar_max = scalar_range
        self._queue: asyncio.Queue = asyncio.Queue(maxsize=8)  # bounded: the producer waits for the wire
        self._call = None
        self.ready: apb.AcquireReady | None = None
        self.acks: asyncio.Queue = asyncio.Queue()
        self._reader: asyncio.Task | None = None
        self.error: grpc.RpcError | None = None

    async def __aenter__(self) -> "Acquisition":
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
        self._call = acquire(_drain(self._queue), metadata=self._client._metadata)
        first = await self._call.read()
        if first is grpc.aio.EOF:
            await self._call  # raises the status
            raise RuntimeError("Acquire ended without an answer")
        self.ready = first.ready
        self._reader = asyncio.get_running_loop().create_task(self._read_acks())
        return self.ready

    async def _read_acks(self) -> None:
        try:
            while True:
                msg = await self._call.read()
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
        nz, ny, nx = self.shape
        if data.ndim != 3 or data.shape[1:] != (ny, nx):
            raise ValueError(f"slab shape {data.shape} must be (k, {ny}, {nx})")
        limit = self._client.limits.max_chunk_bytes if self._client.limits else DEFAULT_CHUNK
        per = max(1, limit // (ny * nx * self.dtype.itemsize))
        for k in range(0, data.shape[0], per):
            part = memoryview(data[k:k + per]).cast("B")
            z1 = z0 + k + part.nbytes // (ny * nx * self.dtype.itemsize)
            crc = google_crc32c.value(part) if checksum else None
            await self._queue.put(encode_slab_request(step, z0 + k, z1, part, crc))

    async def send_step(self, step: int, volume: np.ndarray, slabs: int = 1) -> None:
        """A whole step, as `slabs` slabs of cross-sections (returns once queued for the wire)."""
        nz = self.shape[0]
        if volume.shape != self.shape:
            raise ValueError(f"step {step}: volume shape {volume.shape} differs from the series' {self.shape}")
        bounds = np.linspace(0, nz, max(1, min(slabs, nz)) + 1).astype(int)
        for z0, z1 in zip(bounds[:-1], bounds[1:]):
            await self.send_slab(step, int(z0), volume[z0:z1])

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


class _LoopThread:
    """An event loop on a daemon thread, for the blocking facade."""

    def __init__(self):
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="cube3-client", daemon=True)
        self.thread.start()

    def run(self, coro, timeout=None):
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def stop(self):
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        self.loop.close()


class Client:
    """The blocking client: AsyncClient's calls, run on a private event loop thread."""

    def __init__(self, address: str, **kwargs):
        self._lt = _LoopThread()
        self._async = self._lt.run(_make(address, kwargs))

    @property
    def aio(self) -> AsyncClient:
        return self._async

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._lt is not None:
            self._lt.run(self._async.close())
            self._lt.stop()
            self._lt = None

    def wait_ready(self, timeout: float = 20.0) -> None:
        self._lt.run(self._async.wait_ready(timeout))

    @property
    def session_id(self) -> str:
        return self._lt.run(self._async.session())

    def upload_volume(self, name, array, **kwargs) -> pb.DatasetInfo:
        return self._lt.run(self._async.upload_volume(name, array, **kwargs))

    def upload_mesh(self, name, grid_or_path, **kwargs) -> pb.DatasetInfo:
        return self._lt.run(self._async.upload_mesh(name, grid_or_path, **kwargs))

    def sort_cells(self, dataset, camera) -> np.ndarray:
        return self._lt.run(self._async.sort_cells(dataset, camera))

    def load_volume(self, name, path) -> pb.DatasetInfo:
        return self._lt.run(self._async.load_volume(name, path))

    def get_dataset(self, name, wait: float = 0.0) -> pb.DatasetInfo:
        return self._lt.run(self._async.get_dataset(name, wait))

    def list_datasets(self) -> list[pb.DatasetInfo]:
        return self._lt.run(self._async.list_datasets())

    def render(self, dataset, camera, width, height, **kwargs) -> Frame:
        return self._lt.run(self._async.render(dataset, camera, width, height, **kwargs))

    def stream(self, dataset, camera, width, height, **kwargs) -> "SyncStream":
        return SyncStream(self._lt, self._async.stream(dataset, camera, width, height, **kwargs))

    def acquire(self, dataset, shape, dtype, **kwargs) -> "SyncAcquisition":
        return SyncAcquisition(self._lt, self._async.acquire(dataset, shape, dtype, **kwargs))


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
        return self._lt.run(self._inner.__anext__(), timeout)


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
