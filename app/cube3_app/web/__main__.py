"""python -m cube3_app.web --server HOST:PORT [--host H] [--port P]: the viewer alone."""
from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m cube3_app.web",
                                description="The Cube-3 browser viewer, bridged to a running server.")
    p.add_argument("--server", default="127.0.0.1:50051", help="gRPC server HOST:PORT")
    p.add_argument("--host", default="127.0.0.1", help="address the page is served on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; 0 picks a free port)")
    p.add_argument("--dataset", default="live", help="dataset a page shows when its URL names none")
    p.add_argument("--target-fps", type=float, default=30.0, metavar="N",
                   help="frames/s a page's stream holds while it is dragged, the server lowering the level "
                        "(default 30; 0: fixed half-size frames; a page's ?target_fps= overrides)")
    args = p.parse_args(argv)

    async def run():
        from . import start_web_viewer

        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        runner, port = await start_web_viewer(args.server, args.host, args.port,
                                              os.environ.get("CUBE3_TOKEN") or None, args.dataset,
                                              target_fps=args.target_fps)
        print(f"cube3 web viewer on http://{args.host}:{port}/ (server {args.server})", flush=True)
        await stop.wait()
        await runner.cleanup()

    asyncio.run(run())
    return 0


if __name__ == "__main__":
    sys.exit(main())
