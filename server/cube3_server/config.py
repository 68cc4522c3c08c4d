"""Server configuration: limits, paths and security, with the defaults `cube3 serve` uses."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

MiB = 1 << 20
GiB = 1 << 30


@dataclass
class Limits:
    max_sessions: int = 64
    max_session_bytes: int = 2 * GiB   # voxel bytes of the datasets one session loads
    idle_timeout_s: float = 600.0
    max_chunk_bytes: int = 4 * MiB     # data in one UploadVolume chunk or Acquire slab
    max_image_side: int = 4096
    unary_deadline_s: float = 60.0     # longest a unary call may run on the server

    @property
    def max_receive_bytes(self) -> int:
        """gRPC receive limit: one chunk plus room for the other fields of its message.
        Raised from the 4 MiB default only as far as the chunk size needs."""
        return self.max_chunk_bytes + 64 * 1024


@dataclass
class ServerConfig:
    limits: Limits
    record_dir: Path | None = None     # where time series are recorded (None: a temporary folder)
    record_compression: str = "auto"   # recorder.COMPRESSIONS: auto (lz4 where the first step shrinks), lz4, none
    data_root: Path | None = None      # LoadVolume paths are confined to this folder
    token: str | None = None           # bearer token required on every rpc but health (principal "admin")
    token_file: Path | None = None     # TOKEN NAME ROLE per line: several principals (cube3_server.auth)
    tls_cert: Path | None = None
    tls_key: Path | None = None
    render_workers: int = 1            # devices rendering at once; each uses cores / workers threads
    engine: str = "fast"
    mpi: int = 0                       # > 0: volumes render on an MPI group of this many ranks
    # Meshes of at least this many tetrahedra steer on their field resampled on a grid
    # (cube3.mesh_proxy; full-quality frames stay projected tetrahedra). 0: every mesh; -1: none.
    mesh_lod_min_tets: int = 200_000

    @classmethod
    def default(cls) -> ServerConfig:
        return cls(limits=Limits())


# Keepalive: the client pings every 30 s; the server allows pings 10 s apart, so the
# client's setting (client.py KEEPALIVE_OPTIONS) never triggers a GOAWAY for "too many pings".
SERVER_KEEPALIVE_OPTIONS = [
    ("grpc.keepalive_time_ms", 60_000),
    ("grpc.keepalive_timeout_ms", 20_000),
    ("grpc.keepalive_permit_without_calls", 1),
    ("grpc.http2.min_ping_interval_without_data_ms", 10_000),
    ("grpc.http2.max_ping_strikes", 2),
]
