"""A persistent MPI render group that acts as a cube3 Device (for `cube3 serve --mpi N`).

The host process keeps an `MPIDevice`; it starts `mpirun -n N python -m cube3.parallel.group`
and talks to rank 0 over a loopback socket. Rank 0 broadcasts each command to the group:
volumes are scattered brick by brick (each rank holds only its brick and ghosts), writes of
slabs and bricks go only to the ranks whose bricks they touch, commits are collective, and
renders are sort-last (render_brick + direct send) with the image returned to the host.

Wire format on the socket: 8-byte big-endian header length, JSON header, 8-byte payload
length, raw payload bytes.
"""
from __future__ import annotations

import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import threading
from typing import Any

import numpy as np

from ..camera import Camera
from ..device import VolumeGeometry, check_volume_array
from ..transfer_function import TransferFunction


def _send(sock: socket.socket, header: dict, payload: bytes | memoryview = b"") -> None:
    h = json.dumps(header).encode()
    sock.sendall(struct.pack(">Q", len(h)) + h + struct.pack(">Q", len(payload)))
    if len(payload):
        sock.sendall(payload)


def _recv_exact(sock: socket.socket, n: int) -> bytearray:
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = sock.recv_into(view[got:], n - got)
        if k == 0:
            raise ConnectionError("render group connection closed")
        got += k
    return buf


def _recv(sock: socket.socket) -> tuple[dict, bytearray]:
    (hl,) = struct.unpack(">Q", _recv_exact(sock, 8))
    header = json.loads(bytes(_recv_exact(sock, hl)))
    (pl,) = struct.unpack(">Q", _recv_exact(sock, 8))
    return header, _recv_exact(sock, pl) if pl else bytearray()


def _tf_spec(tf: TransferFunction | None) -> dict | None:
    if tf is None:
        return None
    if tf.table2d is not None:
        raise ValueError("transfer_function: 2D tables are not supported by the MPI render group yet")
    return {"color": tf.color.tolist(), "opacity": tf.opacity.tolist(), "range": tf.range}


class MPIVolume(VolumeGeometry):
    """A volume held by the render group, brick by brick (the cube3.Volume interface)."""

    def __init__(self, group: MPIDevice, vid: int, shape, dtype, spacing, origin, scalar_range):
        self._group, self.id = group, vid
        self.shape, self.dtype = tuple(shape), np.dtype(dtype)
        self.spacing, self.origin = tuple(spacing), tuple(origin)
        self.scalar_range = tuple(scalar_range)
        self.version = 1

    def write(self, data) -> None:
        data = self._check(data, "data")
        if data.shape != self.shape:
            raise ValueError(f"data: shape {data.shape} differs from the volume's {self.shape}")
        self.write_brick((0, 0, 0), data)

    def write_slab(self, z0: int, data) -> None:
        data = self._check(data, "slab")
        if data.shape[1:] != self.shape[1:] or not 0 <= z0 <= self.shape[0] - data.shape[0]:
            raise ValueError(f"slab: {data.shape} at z0 = {z0} does not fit the volume {self.shape}")
        self.write_brick((0, 0, int(z0)), data)

    def write_brick(self, offset, data) -> None:
        data = self._check(data, "brick")
        x0, y0, z0 = (int(v) for v in offset)
        nz, ny, nx = data.shape
        if x0 < 0 or y0 < 0 or z0 < 0 or x0 + nx > self.shape[2] or y0 + ny > self.shape[1] or z0 + nz > self.shape[0]:
            raise ValueError(f"brick {data.shape} at {(x0, y0, z0)} is outside the volume {self.shape}")
        self._group._call({"cmd": "write", "id": self.id, "offset": [x0, y0, z0], "shape": list(data.shape)},
                          np.ascontiguousarray(data).data.cast("B"))

    def commit(self) -> None:
        self._group._call({"cmd": "commit", "id": self.id})
        self.version += 1


class MPIDevice:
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
        cmd += [sys.executable, "-m", "cube3.parallel.group", "--connect", f"127.0.0.1:{srv.getsockname()[1]}"]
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

    def _call(self, header: dict, payload=b"") -> tuple[dict, bytearray]:
        with self._lock:
            if self._proc.poll() is not None:
                raise RuntimeError(f"the MPI render group has exited ({self._proc.returncode})")
            _send(self._sock, header, payload)
            reply, data = _recv(self._sock)
        if "error" in reply:
            raise (ValueError if reply.get("kind") == "value" else RuntimeError)(reply["error"])
        return reply, data

    def load_volume(self, array, spacing=None, origin=None, scalar_range=None) -> MPIVolume:
        if isinstance(array, (str, os.PathLike)):
            from ..io import read_volume

            array, fs, fo = read_volume(array)
            spacing = fs if spacing is None else spacing
            origin = fo if origin is None else origin
        data = check_volume_array(array)
        spacing = tuple(float(v) for v in (spacing or (1.0, 1.0, 1.0)))
        origin = tuple(float(v) for v in (origin or (0.0, 0.0, 0.0)))
        if scalar_range is None:
            scalar_range = (float(data.min()), float(data.max()))
        with self._lock:
            vid = self._next
            self._next += 1
        self._call({"cmd": "load", "id": vid, "shape": list(data.shape), "dtype": str(data.dtype),
                    "spacing": spacing, "origin": origin}, data.data.cast("B"))
        return MPIVolume(self, vid, data.shape, data.dtype, spacing, origin, scalar_range)

    def free(self, volume: MPIVolume) -> None:
        self._call({"cmd": "free", "id": volume.id})

    def render(self, volume: MPIVolume, camera: Camera, width: int, height: int, **kw) -> np.ndarray:
        return self.render_with_version(volume, camera, width, height, **kw)[0]

    def render_with_version(self, volume: MPIVolume, camera: Camera, width: int, height: int, *,
                            mode="composite", transfer_function=None, **kw) -> tuple[np.ndarray, int]:
        """The frame and the volume version (commits the group had applied) that it shows."""
        if not isinstance(volume, MPIVolume):
            raise TypeError(f"volume must come from this MPIDevice, got {type(volume).__name__}")
        if not isinstance(camera, Camera):
            raise TypeError(f"camera must be a cube3.Camera, got {type(camera).__name__}")
        from .. import _validate as V
        from ..device import MODES, Shading

        V.one_of("mode", mode, MODES)  # checked here too, so no rank enters a collective alone
        width, height = V.image_side("width", width), V.image_side("height", height)
        shading = kw.pop("shading", False)
        if isinstance(shading, Shading):
            shading = {k: getattr(shading, k) for k in ("ambient", "diffuse", "specular", "specular_power")}
        header = {"cmd": "render", "id": volume.id, "width": width, "height": height, "mode": mode,
                  "camera": {k: getattr(camera, k) for k in ("position", "focal_point", "view_up", "view_angle",
                                                             "parallel_projection", "parallel_scale")},
                  "tf": _tf_spec(transfer_function), "scalar_range": volume.scalar_range, "shading": shading,
                  "kw": {k: (list(v) if isinstance(v, tuple) else v) for k, v in kw.items()}}
        reply, data = self._call(header)
        img = np.frombuffer(data, dtype=np.float32).reshape(height, width, 4).copy()
        return img, int(reply["version"])

    def stats(self) -> dict:
        return {"ranks": float(self.nranks)}

    def close(self) -> None:
        try:
            self._call({"cmd": "close"})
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


def _worker(address: str) -> int:
    """Every rank's loop: rank 0 reads commands from the host and broadcasts them."""
    from mpi4py import MPI

    from ..device import Device, Shading
    from .bricking import decompose
    from .compositing import direct_send
    from .mpi_render import render_brick

    comm = MPI.COMM_WORLD
    rank, size = comm.Get_rank(), comm.Get_size()
    sock = None
    if rank == 0:
        host, port = address.rsplit(":", 1)
        sock = socket.create_connection((host, int(port)))

    def from_host() -> tuple[dict, bytearray]:
        assert sock is not None, "only rank 0 talks to the host"
        return _recv(sock)

    def to_host(header: dict, payload: bytes | memoryview = b"") -> None:
        assert sock is not None, "only rank 0 talks to the host"
        _send(sock, header, payload)

    threads = max(1, (os.cpu_count() or 1) // size)
    dev = Device(threads=threads)

    def held(volume):
        """A renderer (mpi_render's signature) for a brick this rank already holds."""
        def render(_data, _spacing, _origin, camera, width, height, scalar_range=None, **kw):
            return dev.render(volume, camera, width, height, **kw)
        return render
    vols: dict[int, dict] = {}  # id -> {tree, brick, volume, shape, dtype}

    while True:
        header, payload = from_host() if rank == 0 else ({}, bytearray())
        header = comm.bcast(header, root=0)
        cmd = header["cmd"]
        reply: dict[str, Any] = {"ok": True}
        out: bytes | memoryview = b""
        try:
            if cmd == "close":
                if rank == 0:
                    to_host(reply)
                return 0
            if cmd == "load":
                shape, dtype = tuple(header["shape"]), np.dtype(header["dtype"])
                tree = decompose(shape, size, header["origin"], header["spacing"])
                brick = tree.bricks[rank]
                if rank == 0:
                    full = np.frombuffer(payload, dtype=dtype).reshape(shape)
                    for r in range(1, size):
                        comm.Send(np.ascontiguousarray(full[tree.bricks[r].slices()]), dest=r, tag=1)
                    mine = np.ascontiguousarray(full[brick.slices()])
                else:
                    lo, hi = brick.data_lo, brick.data_hi
                    mine = np.empty((hi[2] - lo[2], hi[1] - lo[1], hi[0] - lo[0]), dtype=dtype)
                    comm.Recv(mine, source=0, tag=1)
                vol = dev.load_volume(mine, spacing=header["spacing"],
                                      origin=brick.world_origin(tree.origin, tree.spacing))
                vols[header["id"]] = {"tree": tree, "brick": brick, "volume": vol, "shape": shape, "dtype": dtype,
                                      "version": 1}
            elif cmd == "free":
                vols.pop(header["id"], None)
            elif cmd == "write":
                v = vols[header["id"]]
                x0, y0, z0 = header["offset"]
                nz, ny, nx = header["shape"]
                if rank == 0:
                    blk = np.frombuffer(payload, dtype=v["dtype"]).reshape(nz, ny, nx)
                for r in range(size):
                    b = v["tree"].bricks[r]
                    lo, hi = b.data_lo, b.data_hi
                    box_lo = (max(x0, lo[0]), max(y0, lo[1]), max(z0, lo[2]))
                    box_hi = (min(x0 + nx, hi[0]), min(y0 + ny, hi[1]), min(z0 + nz, hi[2]))
                    if any(b <= a for a, b in zip(box_lo, box_hi, strict=True)):
                        continue
                    part_shape = (box_hi[2] - box_lo[2], box_hi[1] - box_lo[1], box_hi[0] - box_lo[0])
                    if rank == 0:
                        part = np.ascontiguousarray(blk[box_lo[2] - z0:box_hi[2] - z0, box_lo[1] - y0:box_hi[1] - y0,
                                                        box_lo[0] - x0:box_hi[0] - x0])
                        if r != 0:
                            comm.Send(part, dest=r, tag=2)
                    elif rank == r:
                        part = np.empty(part_shape, dtype=v["dtype"])
                        comm.Recv(part, source=0, tag=2)
                    if rank == r:
                        v["volume"].write_brick((box_lo[0] - lo[0], box_lo[1] - lo[1], box_lo[2] - lo[2]), part)
            elif cmd == "commit":
                vols[header["id"]]["volume"].commit()
                vols[header["id"]]["version"] += 1
            elif cmd == "render":
                v = vols[header["id"]]
                cam = Camera(**header["camera"])
                tf = TransferFunction(**header["tf"]) if header["tf"] else None
                shading = header["shading"]
                if isinstance(shading, dict):
                    shading = Shading(**shading)
                v["volume"].scalar_range = tuple(header["scalar_range"])
                img, ext = render_brick(held(v["volume"]), None, v["brick"], v["tree"], v["shape"], cam,
                                        header["width"], header["height"], mode=header["mode"],
                                        scalar_range=v["volume"].scalar_range, transfer_function=tf,
                                        shading=shading, **header["kw"])
                final = direct_send(comm, img, v["tree"].front_to_back(cam), header["mode"], ext)
                reply["version"] = v["version"]
                if rank == 0:
                    out = np.ascontiguousarray(final, dtype=np.float32).data.cast("B")
            else:
                raise ValueError(f"unknown command {cmd!r}")
        except Exception as exc:  # reported to the host; the group keeps serving
            kind = "value" if isinstance(exc, (ValueError, TypeError)) else "runtime"
            reply = {"error": f"rank {rank}: {exc}", "kind": kind}
        errors = comm.gather(reply.get("error"), root=0)
        if rank == 0:
            assert errors is not None, "rank 0 is the root of the gather"
            errs = list(dict.fromkeys(e.split(": ", 1)[1] for e in errors if e))  # unique, rank-free
            if errs:
                kind = reply.get("kind", "runtime") if reply.get("error") else "runtime"
                to_host({"error": "; ".join(errs), "kind": kind})
            else:
                to_host(reply, out)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    sys.exit(_worker(ap.parse_args().connect))
