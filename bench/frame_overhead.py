"""`cube3 bench frame_overhead`: the fixed cost of one frame, apart from ray marching.

A tiny image (default 8x8) of a 128^3 volume makes the marching negligible, so what is timed is
what every frame pays: argument checks, the register block, the classification tables, the
brick skip tables and the dispatch to threads. Three cases on the fast engine:

- committed: the same camera and transfer function objects every frame (steering with one look),
- new camera: a new Camera object each frame (the camera is checked and converted again),
- new transfer function: a new TransferFunction each frame (tables rebuilt too),

and VTK's vtkFixedPointVolumeRayCastMapper on the same volume and image size in the same run,
with the ratio. Prints a table, writes JSON (--out, default bench/results/frame_overhead.json).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from cube3 import Camera, Device, TransferFunction

from .volume import VtkRenderer


def per_frame(fn, frames: int) -> float:
    """Median microseconds per call over five batches."""
    fn(0)
    batches = []
    for b in range(5):
        t = time.perf_counter()
        for i in range(frames):
            fn(b * frames + i)
        batches.append((time.perf_counter() - t) / frames * 1e6)
    return statistics.median(batches)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cube3 bench frame_overhead", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--side", type=int, default=128, help="volume side (uint16; default 128)")
    p.add_argument("--size", type=int, default=8, help="image side (default 8)")
    p.add_argument("--frames", type=int, default=200, help="frames per batch (default 200)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--no-vtk", action="store_true")
    p.add_argument("--out", default="bench/results/frame_overhead.json")
    a = p.parse_args(argv)
    n, s = a.side, a.size
    data = (np.random.default_rng(1).random((n, n, n)) * 60000).astype(np.uint16)
    dev = Device(threads=a.threads)
    vol = dev.load_volume(data)
    cam = Camera.framing(vol.bounds, azimuth=30, elevation=20)
    cams = [cam.orbit(azimuth=0.1 * k) for k in range(16)]
    tf = TransferFunction(opacity=[(0, 0), (1, 0.3)])
    tfs = [TransferFunction(opacity=[(0, 0), (1, 0.3 + 0.001 * k)]) for k in range(16)]
    rows = {
        "committed": per_frame(lambda i: dev.render(vol, cam, s, s, transfer_function=tf), a.frames),
        "new camera": per_frame(lambda i: dev.render(vol, cams[i % 16], s, s, transfer_function=tf), a.frames),
        "new transfer function": per_frame(lambda i: dev.render(vol, cam, s, s, transfer_function=tfs[i % 16]),
                                           a.frames),
    }
    vtk_us = None
    if not a.no_vtk:
        vr = VtkRenderer(data, (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), s, a.threads)
        vr.configure(tf, float(data.min()), float(data.max()), "composite", 1.0)
        vtk_us = per_frame(lambda i: vr.render(cams[i % 16]), max(10, a.frames // 10))
        vr.close()
    print(f"cube3 bench frame_overhead: {n}^3 uint16 volume, {s}x{s} image, {a.threads} threads, "
          f"median of 5 x {a.frames} frames")
    print(f"{'case':<24}{'us/frame':>10}{'x VTK':>10}")
    for name, us in rows.items():
        ratio = f"{vtk_us / us:9.1f}x" if vtk_us else "-"
        print(f"{name:<24}{us:10.1f}{ratio:>10}")
    if vtk_us:
        print(f"{'VTK fixed-point':<24}{vtk_us:10.1f}")
    out = {"side": n, "size": s, "threads": a.threads, "us_per_frame": rows, "vtk_us_per_frame": vtk_us,
           "cpus": os.cpu_count()}
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {a.out}")
    return 0
