"""`cube3 bench table2`: the Cube-3 paper's Table 2 (Fast-Bus performance, m = 16) from
counted transfers.

For each dataset size the sim engine's view unit builds the PRPs of a parallel view, their
beam lists and one Fast Bus channel map per beam transfer, and counts the bus time slices
a frame needs (cube3._core.units.count_parallel_frame); the required bus clock is that
count times the frame rate (§4: the pipeline is bus bound). No formula is used; the
paper's n^2 f m comes out of the count. There is no VTK anchor: this is a hardware model.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import time

# (n, frame rate Hz, the paper's bus frequency MHz)
PAPER = [(128, 30, 8), (256, 30, 33), (512, 15, 66), (512, 30, 125)]


def rows(m: int = 16, direction=(0.0, 0.0, 1.0), max_n: int = 512):
    from cube3._core import units

    counts = {}
    out = []
    for n, f, paper in PAPER:
        if n > max_n:
            continue
        if n not in counts:
            counts[n] = units.count_parallel_frame(n, n, n, direction, m)
        c = counts[n]
        mhz = c["time_slices"] * f / 1e6
        out.append({"n": n, "frame_rate_hz": f, "prps": c["prps"], "beams": c["beams"],
                    "voxels": c["voxels"], "time_slices": c["time_slices"], "bus_mhz": mhz,
                    "paper_mhz": paper, "ratio": mhz / paper})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cube3 bench table2", description=__doc__.splitlines()[0])
    p.add_argument("--m", type=int, default=16, help="Fast Bus multiplexing rate (default 16)")
    p.add_argument("--direction", default="0,0,1", help="view direction in index space (default 0,0,1)")
    p.add_argument("--max-n", type=int, default=512, help="skip the rows of larger datasets")
    p.add_argument("--out", default="bench/results/table2.json", help="JSON output")
    args = p.parse_args(argv)
    d = tuple(float(v) for v in args.direction.split(","))
    t = time.perf_counter()
    table = rows(args.m, d, args.max_n)
    elapsed = time.perf_counter() - t
    print(f"Table 2: Fast-Bus performance requirements (m = {args.m}), counted from the view's bus maps")
    print(f"{'dataset':>13} {'f (Hz)':>7} {'PRPs':>6} {'beams':>8} {'time slices':>12} {'bus MHz':>8} "
          f"{'paper MHz':>9} {'ratio':>6}")
    for r in table:
        n = r["n"]
        print(f"{f'{n}x{n}x{n}':>13} {r['frame_rate_hz']:>7} {r['prps']:>6} {r['beams']:>8} {r['time_slices']:>12} "
              f"{r['bus_mhz']:>8.1f} {r['paper_mhz']:>9} {r['ratio']:>6.3f}")
    print(f"(counted in {elapsed:.2f} s)")
    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"m": args.m, "direction": d, "rows": table}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
