"""`cube3 bench NAME`: run one benchmark (each is also `python bench/NAME.py`)."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

EXAMPLE = """examples:
  cube3 bench list                 show the benchmarks
  cube3 bench volume --quick       the fast engine against VTK
"""


def register(sub) -> None:
    p = sub.add_parser("bench", help="run a benchmark (prints a table, writes JSON)",
                       description="Run a benchmark; extra arguments go to it.",
                       epilog=EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", help="benchmark name, or 'list'")
    p.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the benchmark")
    p.set_defaults(run=run)


def available() -> list[str]:
    import cube3_bench

    return sorted(m.name for m in pkgutil.iter_modules(cube3_bench.__path__) if m.name not in ("cli", "common"))


def run(args) -> int:
    names = available()
    if args.name == "list":
        print("\n".join(names) if names else "(no benchmarks yet)")
        return 0
    if args.name not in names:
        print(f"cube3 bench: unknown benchmark {args.name!r}; available: {', '.join(names) or 'none'}",
              file=sys.stderr)
        return 2
    mod = importlib.import_module(f"cube3_bench.{args.name}")
    return int(mod.main(args.args) or 0)
