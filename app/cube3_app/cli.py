"""The `cube3` command: serve, render, scan, view, and the commands other packages register.

Each subcommand's parser lives in cube3_app.commands with the code it runs; packages above
the app (cube3_bench: `cube3 bench`) add theirs through the `cube3_app.commands` entry point
group, so nothing here imports upward. Heavy imports happen only when a command runs.
"""
from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points

EPILOG = """examples:
  cube3 serve --port 50051                 start the render server on localhost
  cube3 render head.vti -o head.png        render a file with the embedded device
  cube3 scan --server 127.0.0.1:50051 --dataset live --simulate heart
  cube3 view --server 127.0.0.1:50051 --dataset live --frames 30 --output frames/
  cube3 bench volume                       benchmark against VTK
"""


def build_parser() -> argparse.ArgumentParser:
    from .commands import register as register_commands

    parser = argparse.ArgumentParser(
        prog="cube3", description="Cube-3 real-time volume rendering: server, renderer, scanner and viewer.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    register_commands(sub)
    for entry in sorted(entry_points(group="cube3.commands"), key=lambda e: e.name):
        entry.load()(sub)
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
