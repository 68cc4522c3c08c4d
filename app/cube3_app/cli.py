"""The `cube3` command: serve, render, scan, view, and the commands other packages register.

Each subcommand's parser lives in cube3_app.commands with the code it runs; packages above
the app (cube3_bench: `cube3 bench`) add theirs through the `cube3_app.commands` entry point
group, so nothing here imports upward. Heavy imports happen only when a command runs.
"""
from __future__ import annotations

import argparse
import difflib
import sys
from importlib.metadata import entry_points

from . import exits

EPILOG = """examples:
  cube3 serve --port 50051                 start the render server on localhost
  cube3 render head.vti -o head.png        render a file with the embedded device
  cube3 scan --server 127.0.0.1:50051 --dataset live --simulate heart
  cube3 view --server 127.0.0.1:50051 --dataset live --frames 30 --output frames/
  cube3 bench volume                       benchmark against VTK

""" + exits.TABLE


def invalid_choice(value, choices) -> str:
    """'--preset mr-brian': "did you mean 'mr-brain'?" and the choices, on one line."""
    names = [str(c) for c in choices]
    close = difflib.get_close_matches(str(value), names, n=1, cutoff=0.5)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return f"invalid choice {value!r}{hint} (choices: {', '.join(names)})"


class Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line and a pointer to --help, not the usage
    block (some commands have twenty lines of it), and whose invalid choices suggest the
    closest one. Subcommand parsers are of this class too."""

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            raise argparse.ArgumentError(action, invalid_choice(value, action.choices))

    def error(self, message: str):
        self.exit(exits.USAGE, f"{self.prog}: error: {message}\n(see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from .commands import register as register_commands

    parser = Parser(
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
    except (KeyboardInterrupt, Exception) as exc:
        return exits.report(args.command, exc, getattr(args, "server", None))


if __name__ == "__main__":
    sys.exit(main())
