"""The ranks of the MPI render group (cube3_server.render_group): `mpirun -n N python -m
cube3_server.group_ranks --connect HOST:PORT`. Rank 0 reads the host's requests (group.proto)
and broadcasts each one as it came; every rank decodes it with cube3_wire.decode (so a bad
request fails on every rank alike, before any collective) and does its part."""
from __future__ import annotations

import argparse
import os
import socket
import sys

import google_crc32c
import numpy as np

from cube3 import orientation, vocabulary as voc
from cube3_wire import decode, framing
from cube3_wire.v1 import group_pb2 as gpb


class Ranks:
    """One rank's state: the bricks it holds, by volume id."""

    def __init__(self, comm, sock: socket.socket | None):
        from cube3.device import Device

        self.comm, self.sock = comm, sock
        self.rank, self.size = comm.Get_rank(), comm.Get_size()
        self.dev = Device(threads=max(1, (os.cpu_count() or 1) // self.size))
        self.vols: dict[int, dict] = {}  # id -> {tree, brick, volume, shape, dtype, version}

    def serve(self) -> int:
        while True:
            body, payload = framing.receive_raw(self.sock) if self.rank == 0 and self.sock else (b"", bytearray())
            req = gpb.GroupRequest()
            req.ParseFromString(self.comm.bcast(body, root=0))
            op = req.WhichOneof("op")
            reply = gpb.GroupReply()
            out: bytes | memoryview = b""
            try:
                if op == "close":
                    if self.sock is not None:
                        framing.send(self.sock, reply)
                    return 0
                out = self._do(op, req, payload, reply)
            except Exception as exc:  # reported to the host; the group keeps serving
                setattr(reply, "invalid" if isinstance(exc, (ValueError, TypeError)) else "failed",
                        f"rank {self.rank}: {exc}")
            self._answer(reply, out)

    def _answer(self, reply: gpb.GroupReply, out) -> None:
        kind = reply.WhichOneof("outcome")
        errors = self.comm.gather((kind, getattr(reply, kind)) if kind else None, root=0)
        if self.rank != 0 or self.sock is None:
            return
        failures = [e for e in errors if e]
        if failures:
            texts = list(dict.fromkeys(text.split(": ", 1)[1] for _, text in failures))  # unique, rank-free
            answer = gpb.GroupReply()
            setattr(answer, "invalid" if all(k == "invalid" for k, _ in failures) else "failed", "; ".join(texts))
            framing.send(self.sock, answer)
        else:
            framing.send(self.sock, reply, out)

    def _do(self, op: str | None, req: gpb.GroupRequest, payload: bytearray, reply: gpb.GroupReply):
        if op == "load":
            self._load(req.volume, req.load, payload)
        elif op == "free":
            self.vols.pop(req.volume, None)
        elif op == "write":
            self._write(self._volume(req.volume), req.write, payload)
        elif op == "commit":
            v = self._volume(req.volume)
            v["volume"].commit()
            v["version"] += 1
        elif op == "render":
            return self._render(self._volume(req.volume), req.render, reply)
        else:
            raise ValueError(f"unknown group request {op!r}")
        return b""

    def _volume(self, vid: int) -> dict:
        v = self.vols.get(vid)
        if v is None:
            raise ValueError(f"volume {vid} is not held by the group")
        return v

    def _load(self, vid: int, header, payload: bytearray) -> None:
        from cube3.parallel.bricking import decompose

        spec = decode.upload_header(header)
        tree = decompose(spec.shape, self.size, spec.origin, spec.spacing)
        brick = tree.bricks[self.rank]
        problem = None
        if self.rank == 0 and (len(payload) != spec.total_bytes or google_crc32c.value(payload) != spec.crc32c):
            problem = f"load: {len(payload)} bytes whose CRC-32C is not the header's"
        problem = self.comm.bcast(problem, root=0)  # every rank fails alike, before the scatter
        if problem:
            raise RuntimeError(problem)
        if self.rank == 0:
            full = np.frombuffer(payload, dtype=spec.dtype).reshape(spec.shape)
            for r in range(1, self.size):
                self.comm.Send(np.ascontiguousarray(full[tree.bricks[r].slices()]), dest=r, tag=1)
            mine = np.ascontiguousarray(full[brick.slices()])
        else:
            lo, hi = brick.data_lo, brick.data_hi
            mine = np.empty((hi[2] - lo[2], hi[1] - lo[1], hi[0] - lo[0]), dtype=spec.dtype)
            self.comm.Recv(mine, source=0, tag=1)
        origin, shear = brick.world_origin(tree.origin, tree.spacing), None
        if spec.direction is not None and orientation.is_sheared(spec.direction):
            # A sheared grid (render_group): the brick is a volume of direction R in the cameras' frame.
            shear = np.asarray(spec.direction, dtype=np.float64).reshape(3, 3)
            origin = tuple(float(v) for v in shear @ np.asarray(origin, dtype=np.float64))
        vol = self.dev.load_volume(mine, spacing=spec.spacing, origin=origin, direction=shear)
        self.vols[vid] = {"tree": tree, "brick": brick, "volume": vol, "shape": spec.shape, "dtype": spec.dtype,
                          "version": 1, "unshear": vol.unshear}

    def _write(self, v: dict, slab, payload: bytearray) -> None:
        """Cross-sections z0 .. z1: each rank whose brick they touch gets its part from rank 0."""
        nz, ny, nx = v["shape"]
        z0, z1 = int(slab.z0), int(slab.z1)
        if not 0 <= z0 < z1 <= nz:
            raise ValueError(f"slab: z0 .. z1 = {z0} .. {z1} is outside the volume's 0 .. {nz}")
        blk = None
        if self.rank == 0:
            blk = np.frombuffer(payload, dtype=v["dtype"]).reshape(z1 - z0, ny, nx)
        for r in range(self.size):
            b = v["tree"].bricks[r]
            lo, hi = b.data_lo, b.data_hi
            a, e = max(z0, lo[2]), min(z1, hi[2])
            if e <= a:
                continue
            if self.rank == 0:
                assert blk is not None, "rank 0 holds the slab"
                part = np.ascontiguousarray(blk[a - z0:e - z0, lo[1]:hi[1], lo[0]:hi[0]])
                if r != 0:
                    self.comm.Send(part, dest=r, tag=2)
            elif self.rank == r:
                part = np.empty((e - a, hi[1] - lo[1], hi[0] - lo[0]), dtype=v["dtype"])
                self.comm.Recv(part, source=0, tag=2)
            if self.rank == r:
                v["volume"].write_brick((0, 0, a - lo[2]), part)

    def _render(self, v: dict, request, reply: gpb.GroupReply):
        from cube3.parallel.compositing import direct_send
        from cube3.parallel.mpi_render import render_brick

        view = decode.view(request.params, voc.MAX_IMAGE_SIDE)
        kw = dict(view.kwargs)
        mode, tf = kw.pop("mode"), kw.pop("transfer_function")
        dev, vol = self.dev, v["volume"]

        def held(_data, _spacing, _origin, camera, width, height, scalar_range=None, direction=None, **args):
            return dev.render(vol, camera, width, height, **args)

        img, ext = render_brick(held, None, v["brick"], v["tree"], v["shape"], view.camera, view.width, view.height,
                                mode=mode, scalar_range=tf.range, transfer_function=tf, **kw)
        final = direct_send(self.comm, img, v["tree"].front_to_back(view.camera, v["unshear"]), mode, ext)
        reply.version = v["version"]
        return np.ascontiguousarray(final, dtype=np.float32).data.cast("B") if self.rank == 0 else b""


def main(argv=None) -> int:
    from mpi4py import MPI

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--connect", required=True, help="HOST:PORT of the server's render group socket")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    sock = None
    if comm.Get_rank() == 0:
        host, port = args.connect.rsplit(":", 1)
        sock = socket.create_connection((host, int(port)))
    return Ranks(comm, sock).serve()


if __name__ == "__main__":
    sys.exit(main())
