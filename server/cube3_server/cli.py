"""`cube3 serve`: the render server."""
from __future__ import annotations

import argparse

EXAMPLE = """examples:
  cube3 serve                         listen on 127.0.0.1:50051
  cube3 serve --port 0                pick a free port and print it
  cube3 serve --host 0.0.0.0 --port 6000 --grace 10
"""


def register(sub) -> None:
    p = sub.add_parser("serve", help="run the gRPC render server",
                       description="Run the Cube-3 gRPC render server (health + reflection included).",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1, localhost only)")
    p.add_argument("--port", type=int, default=50051, help="port (default 50051; 0 picks a free port)")
    p.add_argument("--grace", type=float, default=5.0, help="seconds in-flight calls get at shutdown")
    p.add_argument("--drain", type=float, default=1.0,
                   help="seconds health reports NOT_SERVING before the listener closes (default 1)")
    p.set_defaults(run=run)


def run(args) -> int:
    import asyncio
    import logging

    from .app import serve

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port {args.port} must be in 0..65535")
    asyncio.run(serve(args.host, args.port, args.grace, args.drain))
    return 0
