"""Sort-last MPI rendering: strong scaling over 1..N ranks and compositing cost.

    cube3 bench mpi [--quick] [--size 256] [--ranks 1 2 3 4] [--json PATH]

Strong scaling: one volume (synthetic uint16, stored as .npy so each rank memory-maps only
its brick) rendered by `mpirun -n N python -m cube3.parallel.mpi_render`; per rank we record
brick load, brick render and direct-send compositing time, and the wall time of the whole
job. Compositing: direct send of random partial images of 256^2..1024^2 over N ranks.
This machine has 2 cores: beyond 2 ranks the ranks share cores (mpirun --oversubscribe),
so the table shows the cost of the decomposition, not a speed-up.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np


def _mpirun(n: int) -> list[str]:
    cmd = [shutil.which("mpirun") or "mpirun", "-n", str(n), "--oversubscribe"]
    if os.geteuid() == 0:
        cmd.append("--allow-run-as-root")
    return cmd


def composite_worker(argv) -> int:
    """Runs under mpirun: time direct_send for each image size (median of repeats)."""
    from mpi4py import MPI

    from cube3.parallel.compositing import direct_send

    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    rng = np.random.default_rng(comm.Get_rank())
    rows = []
    n, me = comm.Get_size(), comm.Get_rank()
    for s in a.sizes:
        full = (rng.random((s, s, 4)) * 0.5).astype(np.float32)
        # A brick's footprint: this rank's 1/n of the columns plus 10 % of the image either side
        # (projected bricks overlap in an oblique view); zero elsewhere.
        part = np.zeros_like(full)
        c0, c1 = max(0, me * s // n - s // 10), min(s, (me + 1) * s // n + s // 10)
        part[:, c0:c1] = full[:, c0:c1]
        order = list(range(n))
        row = {"size": s, "bytes_per_rank_full": s * s * 16, "footprint_fraction": (c1 - c0) / s}
        for name, img in (("composite_ms", full), ("footprint_ms", part)):
            times = []
            for _ in range(a.repeats):
                comm.Barrier()
                t = time.perf_counter()
                direct_send(comm, img, order, "composite")
                times.append(time.perf_counter() - t)
            worst = comm.reduce(float(np.median(times)), op=MPI.MAX, root=0)  # None off root
            row[name] = worst * 1e3 if worst is not None else None
        if me == 0:
            rows.append(row)
    if comm.Get_rank() == 0:
        with open(a.out, "w") as f:
            json.dump(rows, f)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cube3 bench mpi", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="128^3, 256^2 image, fewer repeats")
    ap.add_argument("--size", type=int, default=256, help="volume side (uint16)")
    ap.add_argument("--image", type=int, default=512, help="image side")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--json", default=os.path.join("bench", "results", "mpi.json"))
    a = ap.parse_args(argv)
    if shutil.which("mpirun") is None:
        print("cube3 bench mpi: needs OpenMPI's mpirun (apt-get install openmpi-bin libopenmpi-dev)", file=sys.stderr)
        return 2
    if a.quick:
        a.size, a.image = 128, 256
    n = a.size
    z, y, x = np.mgrid[:n, :n, :n].astype(np.float32) / (n - 1) - 0.5
    r = np.sqrt(x * x + y * y + z * z)
    vol = (np.exp(-((r - 0.3) ** 2) / 0.004) * 50000 + 3000 * (np.sin(20 * x) + 1)).astype(np.uint16)
    del x, y, z, r
    result: dict[str, Any] = {"volume": [n, n, n], "image": [a.image, a.image], "cpus": os.cpu_count(),
              "load": os.getloadavg(), "scaling": [], "compositing": []}
    with tempfile.TemporaryDirectory() as tmp:
        src = os.path.join(tmp, "vol.npy")
        np.save(src, vol)
        print(f"strong scaling: {n}^3 uint16, {a.image}^2 composite + shading, {os.cpu_count()} cores, "
              f"load {os.getloadavg()[0]:.2f}")
        print(f"{'ranks':>5} {'wall s':>8} {'load ms':>8} {'render ms':>10} {'composite ms':>13} {'held MB/rank':>13}")
        for k in a.ranks:
            out = os.path.join(tmp, f"o{k}.npy")
            tj = os.path.join(tmp, f"t{k}.json")
            cmd = _mpirun(k) + [sys.executable, "-m", "cube3.parallel.mpi_render", src, "-o", out, "--size",
                                f"{a.image}x{a.image}", "--shading", "--timings", tj]
            t = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            wall = time.perf_counter() - t
            if p.returncode != 0:
                print(p.stdout + p.stderr, file=sys.stderr)
                return 1
            with open(tj) as f:
                per = json.load(f)["per_rank"]
            row = {"ranks": k, "wall_s": wall,
                   "load_ms": max(q["load_s"] for q in per) * 1e3,
                   "render_ms": max(q["render_s"] for q in per) * 1e3,
                   "composite_ms": max(q["composite_s"] for q in per) * 1e3,
                   "held_mb_per_rank": max(q["held_voxels"] for q in per) * 2 / 2**20}
            result["scaling"].append(row)
            print(f"{k:>5} {wall:8.2f} {row['load_ms']:8.1f} {row['render_ms']:10.1f} {row['composite_ms']:13.1f} "
                  f"{row['held_mb_per_rank']:13.1f}")
        sizes = [256, 512] if a.quick else [256, 512, 1024]
        print("\ndirect-send compositing (median, slowest rank): full-frame partials | footprints "
              "(1/N of the columns + 10 % overlap each side)")
        print(f"{'ranks':>5} " + " ".join(f"{str(s) + '^2 full':>12} {'footprint':>10}" for s in sizes))
        for k in [q for q in a.ranks if q > 1]:
            out = os.path.join(tmp, f"c{k}.json")
            cmd = _mpirun(k) + [sys.executable, "-m", "cube3_bench.mpi", "--composite-worker", "--sizes",
                                *map(str, sizes), "--repeats", "3" if a.quick else "7", "--out", out]
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                print(p.stdout + p.stderr, file=sys.stderr)
                return 1
            with open(out) as f:
                rows = json.load(f)
            result["compositing"].append({"ranks": k, "rows": rows})
            print(f"{k:>5} " + " ".join(f"{q['composite_ms']:10.2f}ms {q['footprint_ms']:8.2f}ms" for q in rows))
    os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
    with open(a.json, "w") as f:
        json.dump(result, f, indent=1)
    print(f"\nwrote {a.json}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--composite-worker":
        sys.exit(composite_worker(sys.argv[2:]))
    sys.exit(main())
