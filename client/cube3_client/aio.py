"""The asyncio client: AsyncClient (sessions, uploads, Render, StreamFrames, Acquire).

(usage: the cube3_client package docstring).

Every unary call has a deadline (timeout=, default 30 s); keepalive settings match the
server's (see cube3_server.config); token= sends 'authorization: Bearer TOKEN'.
"""
from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING

import google_crc32c
import grpc
import numpy as np

from cube3_wire.encode import camera_message, render_params
from cube3_wire.names import DTYPE_ENUM
from cube3_wire.v1 import acquisition_pb2_grpc, render_pb2 as pb, render_pb2_grpc

from .acquisition import Acquisition
from .channel import CHANNEL_OPTIONS, DEFAULT_CHUNK, drain
from .frames import Frame

if TYPE_CHECKING:
    from cube3.h264 import H264Decoder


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

    async def __aenter__(self) -> AsyncClient:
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
                            total_bytes: int | None = None, publish: bool = False, direction=None,
                            patient_frame: str = "") -> pb.DatasetInfo:
        """Device.load_volume(array) on the server. publish: visible to every session and kept
        when this client's session closes (else private to it). direction: 9 numbers (row-major)
        or a 3x3, and patient_frame "RAS" for patient data (a cube3.io VolumeFile's own).
        crc32c/total_bytes override the computed values (for tests of the server's checks)."""
        sid = await self.session()
        arr = np.ascontiguousarray(array)
        if arr.ndim != 3 or arr.dtype.newbyteorder("<") not in DTYPE_ENUM:
            raise ValueError(f"array must be 3D uint8/uint16/float32, got {arr.dtype} {arr.shape}")
        raw = arr.astype(arr.dtype.newbyteorder("<"), copy=False).data.cast("B")
        nz, ny, nx = arr.shape
        hdr = pb.UploadHeader(session_id=sid, name=name, dims=[nx, ny, nz],
                              dtype=DTYPE_ENUM[arr.dtype.newbyteorder("<")],
                              spacing=list(spacing or ()), origin=list(origin or ()),
                              total_bytes=raw.nbytes if total_bytes is None else total_bytes,
                              crc32c=google_crc32c.value(raw) if crc32c is None else crc32c, publish=publish,
                              direction=[] if direction is None else np.asarray(direction, float).reshape(-1).tolist(),
                              patient_frame=patient_frame)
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
                          chunk_bytes: int | None = None, publish: bool = False) -> pb.DatasetInfo:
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
                            crc32c=google_crc32c.value(data), scalars=scalars or "", publish=publish)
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

    async def load_volume(self, name: str, path: str, publish: bool = False) -> pb.DatasetInfo:
        """Device.load_volume(path) for a file under the server's data root."""
        sid = await self.session()
        return await self.render_stub.LoadVolume(pb.LoadVolumeRequest(session_id=sid, name=name, path=path,
                                                                      publish=publish),
                                                 timeout=self.timeout, metadata=self._metadata)

    async def delete_dataset(self, name: str) -> None:
        """Free a dataset this client's session made (a time series with its recording)."""
        sid = await self.session()
        await self.render_stub.DeleteDataset(pb.DeleteDatasetRequest(session_id=sid, name=name),
                                             timeout=self.timeout, metadata=self._metadata)

    async def publish_dataset(self, name: str) -> pb.DatasetInfo:
        """Make an upload of this session visible to every session and keep it after the session."""
        sid = await self.session()
        return await self.render_stub.PublishDataset(pb.PublishDatasetRequest(session_id=sid, name=name),
                                                     timeout=self.timeout, metadata=self._metadata)

    async def get_dataset(self, name: str, wait: float = 0.0) -> pb.DatasetInfo:
        sid = await self.session()
        return await self.render_stub.GetDataset(pb.GetDatasetRequest(session_id=sid, name=name, wait_s=wait),
                                                 timeout=self.timeout + wait, metadata=self._metadata)

    async def describe(self) -> pb.DescribeResponse:
        """The server's modes, presets, encodings and limits (no session needed)."""
        return await self.render_stub.Describe(pb.DescribeRequest(), timeout=self.timeout, metadata=self._metadata)

    async def list_datasets(self) -> list[pb.DatasetInfo]:
        sid = await self.session()
        r = await self.render_stub.ListDatasets(pb.ListDatasetsRequest(session_id=sid), timeout=self.timeout,
                                                metadata=self._metadata)
        return list(r.datasets)

    # ------------------------------------------------------------ frames
    async def render(self, dataset: str, camera, width: int, height: int, *, time_step: int | None = None,
                     **params) -> Frame:
        """Device.render on the server: one encoded frame (params as in cube3.Device.render,
        plus encoding='png'|'jpeg'|'rgba8'|'exr_float'|'exr_half' and quality=; 'h264' only in stream())."""
        sid = await self.session()
        req = pb.RenderRequest(session_id=sid, dataset=dataset, params=render_params(camera, width, height, **params))
        if time_step is not None:
            req.time_step = time_step
        return Frame.from_message(await self.render_stub.Render(req, timeout=self.timeout, metadata=self._metadata))

    def stream(self, dataset: str, camera, width: int, height: int, *, wait: float = 0.0,
               interaction: dict | None = None, target_fps: float | None = None, **params) -> FrameStream:
        """A StreamFrames call: iterate frames; steer with set_camera/set_params/seek/play/pause.
        target_fps: frames per second the server holds while the view changes (None: the
        server's default, 30; 0: off, reduced frames at interaction's fixed scale and quality).
        interaction: scale, quality, still_ms, sample_distance_scale, min_width, still_supersample."""
        return FrameStream(self, dataset, render_params(camera, width, height, **params), wait, interaction,
                           target_fps)

    def acquire(self, dataset: str, shape, dtype, *, spacing=None, origin=None, scalar_range=None,
                back_pressure: str = "drop_oldest", block_timeout: float = 0.0, append: bool = False,
                direction=None, patient_frame: str = "") -> Acquisition:
        """An Acquire call: send steps (whole or as slabs), receive acknowledgements. append: add
        steps to an existing series, from `ready.next_step` (without it an existing series is
        refused with ALREADY_EXISTS). direction / patient_frame: as upload_volume's."""
        return Acquisition(self, dataset, shape, np.dtype(dtype), spacing, origin, scalar_range, back_pressure,
                           block_timeout, append, direction, patient_frame)


class FrameStream:
    """One StreamFrames call. Async iterator of Frame; at most one frame is in flight."""

    def __init__(self, client: AsyncClient, dataset: str, params: pb.RenderParams, wait: float,
                 interaction: dict | None, target_fps: float | None = None):
        self._client = client
        self._target_fps = target_fps
        self._dataset = dataset
        self._params = params
        self._wait = wait
        self._interaction = pb.Interaction(**(interaction or {}))
        self._queue: asyncio.Queue = asyncio.Queue()
        self._call: grpc.aio.StreamStreamCall | None = None
        self.generation = 0  # updates sent so far; frames echo the one they answer
        # Updates the server refused (pb.UpdateRefused: update_id, generation, code, message);
        # the stream went on from the state before each. Every update's update_id is its generation.
        self.refused: list[pb.UpdateRefused] = []
        self._h264: H264Decoder | None = None  # an h264 stream's decoder, made on its first frame

    async def __aenter__(self) -> FrameStream:
        await self.start()
        return self

    async def __aexit__(self, *exc) -> None:
        await self.close()

    async def start(self) -> None:
        sid = await self._client.session()
        start = pb.StreamStart(session_id=sid, dataset=self._dataset, params=self._params,
                               interaction=self._interaction, wait_s=self._wait)
        if self._target_fps is not None:
            start.target_fps = self._target_fps
        await self._queue.put(pb.StreamRequest(start=start))

        self._call = self._client.render_stub.StreamFrames(drain(self._queue), metadata=self._client._metadata)

    async def _send(self, msg: pb.StreamRequest) -> int:
        self.generation += 1
        msg.update_id = self.generation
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
        assert self._call is not None, "start() opened the call"
        while True:
            msg = await self._call.read()
            if msg is grpc.aio.EOF:
                raise StopAsyncIteration
            if not msg.HasField("refused"):
                frame = Frame.from_message(msg)
                if frame.format == "h264":
                    frame.pixels = await self._decode_h264(frame)
                return frame
            self.refused.append(msg.refused)

    async def _decode_h264(self, frame: Frame):
        """The stream's decoder takes every h264 frame in order (P frames refer to the one
        before); off the event loop, one at a time (this call awaits it)."""
        if self._h264 is None:
            from cube3.h264 import H264Decoder

            self._h264 = H264Decoder()
        return await asyncio.to_thread(self._h264.decode, frame.data, frame.width, frame.height)

    async def close(self) -> None:
        await self._queue.put(None)
        if self._call is not None:
            self._call.cancel()
