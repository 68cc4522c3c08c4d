"""A persistent MPI render group that acts as a cube3 Device (for `cube3 serve --mpi N`).

The host keeps a RenderGroup; it starts `mpirun -n N python -m cube3_server.group_ranks` and
talks to rank 0 over a loopback socket in the service's own messages (group.proto: an
UploadHeader to load, a StepSlab to write, a RenderRequest to render; cube3_wire.framing).
Rank 0 broadcasts each request to the group: volumes are scattered brick by brick (each rank
holds only its brick and ghosts), writes go only to the ranks whose bricks they touch,
commits are collective, and renders are sort-last (render_brick + direct send) with the image
returned to the host.
"""
from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import threading

import google_crc32c
import numpy as np

from cube3 import Camera, TransferFunction, orientation
from cube3.device import VolumeGeometry, check_volume_array, parse_clip_planes, volume_source
from cube3.presets import with_range
from cube3_wire import encode, framing
from cube3_wire.names import DTYPE_ENUM
from cube3_wire.v1 import acquisition_pb2 as apb, group_pb2 as gpb, render_pb2 as pb

# Render arguments that RenderParams carries (the rest of Device.render's are the sort-last
# registers the group sets itself, or the cancel token: a group render runs to the end).
RENDER_ARGS = ("shading", "gradient", "clip_planes", "sample_distance", "depth_cue_weight", "opaque_threshold")


class GroupVolume(VolumeGeometry):
    """A volume held by the render group, brick by brick: cube3.Volume's write, write_slab and
    commit (not take_buffer / commit_buffer, which hand out device memory). The ranks hold it
    axis-aligned in its own frame (cube3.orientation); direction and the world origin are here."""

    def __init__(self, group: RenderGroup, vid: int, shape, dtype, spacing, origin, scalar_range, direction):
        self._group, self.id = group, vid
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)
        self.spacing, self.origin = tuple(spacing), tuple(origin)
        self.direction = orientation.as_tuple(direction)
        self.scalar_range = tuple(scalar_range)
        self.version = 1

    def write(self, data) -> None:
        data = self._check(data, "data")
        if data.shape != self.shape:
            raise ValueError(f"data: shape {data.shape} differs from the volume's {self.shape}")
        self.write_slab(0, data)

    def write_slab(self, z0: int, data) -> None:
        data = self._check(data, "slab")
        if data.shape[1:] != self.shape[1:] or not 0 <= z0 <= self.shape[0] - data.shape[0]:
            raise ValueError(f"slab: {data.shape} at z0 = {z0} does not fit the volume {self.shape}")
        slab = apb.StepSlab(step=self.version, z0=int(z0), z1=int(z0) + data.shape[0])
        self._group._call(gpb.GroupRequest(volume=self.id, write=slab), np.ascontiguousarray(data).data.cast("B"))

    def commit(self) -> None:
        self._group._call(gpb.GroupRequest(volume=self.id, commit=True))
        self.version += 1


class RenderGroup:
    """cube3.Device's volume interface, rendered by N MPI ranks (sort-last)."""

    def __init__(self, nranks: int, *, timeout: float = 120.0):
        if isinstance(nranks, bool) or not isinstance(nranks, int) or nranks < 1:
            raise ValueError(f"nranks = {nranks!r} must be a positive integer")
        mpirun = shutil.which("mpirun")
        if mpirun is None:
            raise RuntimeError("the MPI render group needs OpenMPI's mpirun (apt-get install openmpi-bin)")
        self.nranks = nranks
        self.engine = f"mpi:{nranks}"
        self._lock = threading.Lock()
        self._next = 1
        srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        srv.bind(("127.0.0.1", 0))
        srv.listen(1)
        srv.settimeout(timeout)
        cmd = [mpirun, "-n", str(nranks), "--oversubscribe"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.append("--allow-run-as-root")
        cmd += [sys.executable, "-m", "cube3_server.group_ranks", "--connect", f"127.0.0.1:{srv.getsockname()[1]}"]
        self._proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
        try:
            self._sock, _ = srv.accept()
        except TimeoutError:
            self._proc.kill()
            raise RuntimeError(f"mpirun -n {nranks}: rank 0 did not connect within {timeout:.0f} s") from None
        finally:
            srv.close()
        self._sock.settimeout(None)

    @property
    def threads(self) -> int:
        return self.nranks

    def _call(self, request: gpb.GroupRequest, payload: bytes | memoryview = b"") -> tuple[gpb.GroupReply, bytearray]:
        with self._lock:
            if self._proc.poll() is not None:
                raise RuntimeError(f"the MPI render group has exited ({self._proc.returncode})")
            framing.send(self._sock, request, payload)
            reply, data = framing.receive(self._sock, gpb.GroupReply)
        outcome = reply.WhichOneof("outcome")
        if outcome == "invalid":
            raise ValueError(reply.invalid)
        if outcome == "failed":
            raise RuntimeError(reply.failed)
        return reply, data

    def load_volume(self, array, spacing=None, origin=None, scalar_range=None, direction=None) -> GroupVolume:
        array, spacing, origin, direction = volume_source(array, spacing, origin, direction)
        d = orientation.direction_matrix(direction)
        data = check_volume_array(array)
        spacing = tuple(float(v) for v in (spacing or (1.0, 1.0, 1.0)))
        origin = tuple(float(v) for v in (origin or (0.0, 0.0, 0.0)))
        if scalar_range is None:
            scalar_range = (float(data.min()), float(data.max()))
        with self._lock:
            vid = self._next
            self._next += 1
        nz, ny, nx = data.shape
        raw = data.data.cast("B")
        # The ranks hold the volume in its grid frame (cube3.orientation); a sheared grid's R goes
        # with it as the header's direction, in the frame the cameras are sent in (Q^T world).
        _, shear = orientation.rigid_and_shear(d)
        header = pb.UploadHeader(name=f"v{vid}", dims=[nx, ny, nz], dtype=DTYPE_ENUM[data.dtype], spacing=spacing,
                                 origin=orientation.grid_origin(origin, d), total_bytes=raw.nbytes,
                                 crc32c=google_crc32c.value(raw),
                                 direction=[] if shear is None else shear.reshape(9).tolist())
        self._call(gpb.GroupRequest(volume=vid, load=header), raw)
        return GroupVolume(self, vid, data.shape, data.dtype, spacing, origin, scalar_range, d)

    def free(self, volume: GroupVolume) -> None:
        self._call(gpb.GroupRequest(volume=volume.id, free=True))

    def render(self, volume: GroupVolume, camera: Camera, width: int, height: int, **kw) -> np.ndarray:
        return self.render_with_version(volume, camera, width, height, **kw)[0]

    def render_with_version(self, volume: GroupVolume, camera: Camera, width: int, height: int, *,
                            mode="composite", transfer_function=None, **kw) -> tuple[np.ndarray, int]:
        """The frame and the volume version (commits the group had applied) that it shows."""
        if not isinstance(volume, GroupVolume):
            raise TypeError(f"volume must come from this RenderGroup, got {type(volume).__name__}")
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a cube3.Camera, got {type(camera).__name__}")
        for name in kw:
            if name not in RENDER_ARGS:
                raise ValueError(f"{name}: not an argument the MPI render group takes ({', '.join(RENDER_ARGS)})")
        tf = transfer_function if transfer_function is not None else TransferFunction()
        if tf.table2d is not None:
            raise ValueError("transfer_function: 2D tables are not supported by the MPI render group yet")
        tf = with_range(tf, tf.resolved_range(volume.scalar_range))
        mirrored = False
        if volume.oriented:  # the ranks render in the volume's own frame (cube3.orientation)
            camera, kw["clip_planes"], mirrored = orientation.view_in_volume_frame(
                volume.direction, camera, parse_clip_planes(kw.get("clip_planes", ())))
        params = encode.render_params(camera, width, height, mode=mode, transfer_function=tf, **kw)
        reply, data = self._call(gpb.GroupRequest(volume=volume.id, render=pb.RenderRequest(params=params)))
        img = np.frombuffer(data, dtype=np.float32).reshape(height, width, 4).copy()
        return (orientation.mirror(img) if mirrored else img), int(reply.version)

    def stats(self) -> dict:
        return {"ranks": float(self.nranks)}

    def close(self) -> None:
        try:
            self._call(gpb.GroupRequest(close=True))
        except (ConnectionError, OSError, RuntimeError):
            pass
        self._sock.close()
        try:
            self._proc.wait(30)
        except subprocess.TimeoutExpired:
            self._proc.kill()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
