"""`cube3 serve`: the render server."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from cube3_server.recorder import COMPRESSIONS

from ..options import check_mpi, default_server, split_address

EXAMPLE = """examples:
  cube3 serve                         listen on 127.0.0.1:50051 (or $CUBE3_SERVER)
  cube3 serve --port 0                pick a free port and print it
  cube3 serve --host 0.0.0.0 --port 6000 --grace 10
  cube3 serve --web                   also serve the browser viewer on http://127.0.0.1:8080/
  cube3 serve --web --web-port 9000   the viewer on another port (0 picks a free one)
  cube3 serve --record-dir scans/     record time series into ./scans (kept)
  cube3 serve --record-dir temp       record into a temporary folder, deleted at shutdown

Time series are recorded (OME-Zarr, one folder per dataset) into --record-dir, by default
$XDG_DATA_HOME/cube3/recordings (~/.local/share/cube3/recordings when XDG_DATA_HOME is unset),
and reopened when the server starts again; the server prints the folder when it starts.
"""
TEMPORARY = "temp"


def default_record_dir() -> Path:
    """$XDG_DATA_HOME/cube3/recordings, ~/.local/share/cube3/recordings without XDG_DATA_HOME."""
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "cube3" / "recordings"


def record_dir(choice: str | None) -> Path | None:
    """--record-dir: a folder (kept), 'temp' (None: the server's temporary folder), or the default."""
    if choice == TEMPORARY:
        return None
    return Path(choice) if choice else default_record_dir()


def register(sub) -> None:
    p = sub.add_parser("serve", help="run the gRPC render server",
                       description="Run the Cube-3 gRPC render server (health + reflection included).",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--host", default=None,
                   help="address to bind (default: the host of $CUBE3_SERVER, else 127.0.0.1, localhost only)")
    p.add_argument("--port", type=int, default=None,
                   help="port (default: the port of $CUBE3_SERVER, else 50051; 0 picks a free port)")
    p.add_argument("--grace", type=float, default=5.0, help="seconds in-flight calls get at shutdown")
    p.add_argument("--drain", type=float, default=1.0,
                   help="seconds health reports NOT_SERVING before the listener closes (default 1)")
    p.add_argument("--record-dir", default=None, metavar="DIR",
                   help="folder for time-series recordings (OME-Zarr), kept and reopened at start (default "
                        "$XDG_DATA_HOME/cube3/recordings, or ~/.local/share/cube3/recordings); 'temp': a temporary "
                        "folder, deleted at shutdown")
    p.add_argument("--record-compression", choices=COMPRESSIONS, default="auto",
                   help="how recorded steps are stored: Blosc LZ4 with byte shuffle (lz4) or without (lz4-noshuffle), "
                   "raw (none), or auto (the default): LZ4 only where a sample of a series' first step shrinks "
                   "at least 2x, without the shuffle where that costs little ratio")
    p.add_argument("--data-root", default=None, help="LoadVolume paths are confined to this folder")
    p.add_argument("--token", default=None, help="require 'authorization: Bearer TOKEN' on every rpc but health "
                   "(or set CUBE3_TOKEN)")
    p.add_argument("--token-file", default=None,
                   help="principals: 'TOKEN NAME ROLE' per line, ROLE viewer, producer or admin (see docs/service.md)")
    p.add_argument("--tls-cert", default=None, help="PEM certificate chain (with --tls-key: serve TLS)")
    p.add_argument("--tls-key", default=None, help="PEM private key")
    p.add_argument("--max-sessions", type=int, default=64, help="sessions open at once (default 64)")
    p.add_argument("--max-session-mb", type=float, default=2048, help="voxel MiB one session may load")
    p.add_argument("--idle-timeout", type=float, default=600, help="seconds before an unused session closes")
    p.add_argument("--chunk-mb", type=float, default=4, help="largest data chunk per message, MiB (1..16)")
    p.add_argument("--render-workers", type=int, default=1, help="frames rendered at once (each on cores/N threads)")
    p.add_argument("--mesh-lod-min-tets", type=int, default=200_000, metavar="N",
                   help="meshes of at least N tetrahedra steer on their field resampled on a grid, ray-cast "
                        "(full-quality frames stay projected tetrahedra); 0: every mesh, -1: none (default 200000)")
    p.add_argument("--mpi", type=int, default=0, metavar="N",
                   help="render volumes on N local MPI ranks (sort-last; needs OpenMPI + mpi4py)")
    p.add_argument("--web", action="store_true", help="also serve the browser viewer (HTTP + WebSocket)")
    p.add_argument("--web-port", type=int, default=None,
                   help="viewer port (default $CUBE3_WEB_PORT, else 8080; 0 picks a free port)")
    p.add_argument("--web-host", default=None, help="viewer address (default: the same as --host)")
    p.add_argument("--web-target-fps", type=float, default=30.0, metavar="N",
                   help="frames/s the viewer's streams hold while a page is dragged (default 30; 0: off)")
    p.set_defaults(run=run)


def web_port_default() -> int:
    text = os.environ.get("CUBE3_WEB_PORT") or "8080"
    if not text.isdigit():
        raise ValueError(f"$CUBE3_WEB_PORT {text!r} must be a port number")
    return int(text)


def run(args) -> int:
    import asyncio
    import logging

    from cube3.process import keep_freed_memory

    keep_freed_memory()  # before gRPC starts its threads (see cube3.process)
    from cube3_server.app import serve
    from cube3_server.config import Limits, MiB, ServerConfig

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    env_host, env_port = split_address(default_server(), "$CUBE3_SERVER")
    host = env_host if args.host is None else args.host
    port = env_port if args.port is None else args.port
    if not 0 <= port <= 65535:
        raise ValueError(f"--port {port} must be in 0..65535")
    if not 1 <= args.chunk_mb <= 16:
        raise ValueError(f"--chunk-mb {args.chunk_mb} must be in 1..16")
    for name in ("max_sessions", "render_workers"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} {getattr(args, name)} must be >= 1")
    if args.mesh_lod_min_tets < -1:
        raise ValueError(f"--mesh-lod-min-tets {args.mesh_lod_min_tets} must be >= -1 (-1: no mesh level of detail)")
    for name in ("max_session_mb", "idle_timeout"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name.replace('_', '-')} {getattr(args, name)} must be > 0")
    limits = Limits(max_sessions=args.max_sessions, max_session_bytes=int(args.max_session_mb * MiB),
                    idle_timeout_s=args.idle_timeout, max_chunk_bytes=int(args.chunk_mb * MiB))
    config = ServerConfig(limits=limits, record_dir=record_dir(args.record_dir),
                          record_compression=args.record_compression,
                          data_root=Path(args.data_root) if args.data_root else None,
                          token=args.token or (None if args.token_file else os.environ.get("CUBE3_TOKEN") or None),
                          token_file=Path(args.token_file) if args.token_file else None,
                          tls_cert=args.tls_cert, tls_key=args.tls_key, render_workers=args.render_workers,
                          mpi=args.mpi, mesh_lod_min_tets=args.mesh_lod_min_tets)
    check_mpi(args.mpi)
    web_port = args.web_port if args.web_port is not None else web_port_default()
    if not 0 <= web_port <= 65535:
        raise ValueError(f"--web-port {web_port} must be in 0..65535")
    if args.web and args.token_file:
        raise ValueError("--web with --token-file is not supported yet (the viewer bridge holds one token)")
    companions = []
    if args.web:
        from ..web.bridge import check_target_fps

        companions.append(web_companion(args.web_host or host, web_port, config.token, args.tls_cert, args.tls_key,
                                        check_target_fps(args.web_target_fps)))
    asyncio.run(serve(host, port, args.grace, args.drain, config, companions=companions))
    return 0


def web_companion(host: str, port: int, token: str | None, tls_cert: str | None = None,
                  tls_key: str | None = None, target_fps: float = 30.0):
    """The browser viewer on host:port, bridged to the server once it listens. With TLS the page
    is served over HTTPS with the server's certificate, and the bridge connects to the server as
    "localhost" (the name such a certificate is made for) trusting that certificate."""

    async def start(grpc_address: str):
        from ..web import start_web_viewer

        if tls_cert:
            grpc_address = "localhost:" + grpc_address.rsplit(":", 1)[1]
        runner, web_port = await start_web_viewer(grpc_address, host, port, token, tls_cert=tls_cert,
                                                  tls_key=tls_key, target_fps=target_fps)
        print(f"cube3 web viewer on {'https' if tls_cert else 'http'}://{host}:{web_port}/", flush=True)
        return runner.cleanup
    return start
