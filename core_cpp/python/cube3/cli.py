"""The `cube3` command: serve, render, scan, view, bench.

Each subcommand's parser lives with the code it runs (cube3_server.cli, cube3.commands,
cube3_client.cli, cube3_bench); heavy imports happen only when a command runs.
"""
from __future__ import annotations

import argparse
import sys

EPILOG = """examples:
  cube3 serve --port 50051                 start the render server on localhost
  cube3 render head.vti -o head.png        render a file with the embedded device
  cube3 scan --server 127.0.0.1:50051 --dataset live --simulate heart
  cube3 view --server 127.0.0.1:50051 --dataset live --frames 30 --output frames/
  cube3 bench volume                       benchmark against VTK
"""


def build_parser() -> argparse.ArgumentParser:
    from cube3_bench.cli import register as register_bench
    from cube3_client.cli import register as register_client
    from cube3_server.cli import register as register_serve

    from .commands import register as register_local

    parser = argparse.ArgumentParser(
        prog="cube3", description="Cube-3 real-time volume rendering: server, renderer, scanner and viewer.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    register_serve(sub)
    register_local(sub)
    register_client(sub)
    register_bench(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.run(args) or 0)
    except KeyboardInterrupt:
        return 130
    except (ValueError, TypeError, FileNotFoundError) as exc:
        print(f"cube3 {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
