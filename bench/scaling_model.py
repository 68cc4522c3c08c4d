"""Cost model of sort-last rendering at 64..1024 ranks for a 4096^3 uint16 volume.

    cube3 bench scaling_model [--ns-per-sample X] [--bandwidth GBps] [--latency us] [--json PATH]

It rests on two measured numbers and two stated assumptions:
- ns per sample of the fast engine on one core, measured here by rendering a dense volume
  (--ns-per-sample overrides it; the brick path of cube3.parallel uses the exact caster today,
  which is slower, so this is the target once the fast engine takes the brick registers);
- the blend cost per pixel of the over operator, measured here with numpy;
- network bandwidth per rank (default 12.5 GB/s, 100 Gb/s InfiniBand EDR) and per-message
  latency (default 2 us): assumptions, not measurements.
Model (dense data, one sample per voxel, parallel view, equal bricks, P ranks, cores per rank C):
  samples per rank   S = W * H * L / P with ray length L = 1.2 N voxels (an oblique view)
  render per rank    t_r = S * ns / C
  footprint          F = (1.7 * N / P^(1/3))^2 pixels (a brick's projected bounding box)
  direct send        bytes per rank 16 * W * H (1 - 1/P), messages P - 1
  depth complexity   d = 1.5 P^(1/3) bricks along a ray
  direct send        16 W H (1 - 1/P) bytes, P - 1 messages, W H blends per rank
  direct send + fp   16 max(F, d W H / P) bytes, the strips the footprint covers as messages,
                     d W H / P blends (only fragments that are not empty are sent)
  binary swap        16 W H (1 - 1/P) bytes, log2 P messages, W H (1 - 1/P) blends
  t_c = bytes / bandwidth + messages * latency + blends * blend cost
"""
from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np


def measure_ns_per_sample(n: int = 192, size: int = 384) -> float:
    import cube3

    rng = np.random.default_rng(0)
    vol = (rng.random((n, n, n)) * 20000 + 20000).astype(np.uint16)  # dense, no empty space
    dev = cube3.Device(threads=1)
    v = dev.load_volume(vol)
    tf = cube3.TransferFunction(opacity=[(0, 0.002), (1, 0.004)])  # nearly clear: no early termination
    cam = cube3.Camera.framing(v.bounds, azimuth=30, elevation=20)
    dev.render(v, cam, size, size, transfer_function=tf)
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        dev.render(v, cam, size, size, transfer_function=tf)
        best = min(best, time.perf_counter() - t)
    return best / max(dev.stats().get("samples", 1.0), 1.0) * 1e9


def measure_blend_ns_per_pixel() -> float:
    a = np.random.default_rng(0).random((1024, 1024, 4)).astype(np.float32) * 0.5
    b = a.copy()
    t = time.perf_counter()
    for _ in range(5):
        b = a + (1.0 - a[..., 3:4]) * b
    return (time.perf_counter() - t) / 5 / (1024 * 1024) * 1e9


def model(P: int, N: int, W: int, H: int, ns: float, blend_ns: float, cores: int, bw: float, lat: float) -> dict:
    S = W * H * 1.2 * N / P
    t_r = S * ns * 1e-9 / cores
    F = min((1.7 * N / P ** (1 / 3)) ** 2, W * H)   # pixels of one brick's footprint
    d = min(P, 1.5 * P ** (1 / 3))                  # bricks a ray crosses (depth complexity)
    px = W * H
    # direct send, full-frame partial images: send (P-1)/P of an image, blend P fragments of a strip
    ds = 16.0 * px * (1 - 1 / P) / bw + (P - 1) * lat + px * blend_ns * 1e-9
    # direct send of footprints only: send the footprint, receive the strip's d fragments
    strips_hit = min(P - 1, max(1, math.ceil(math.sqrt(F) / (H / P))))
    dsf = 16.0 * max(F, px / P * d) / bw + strips_hit * lat + px / P * d * blend_ns * 1e-9
    # binary swap, full frame: log2 P rounds halving the region, blending what arrives
    bs = 16.0 * px * (1 - 1 / P) / bw + math.log2(P) * lat + px * (1 - 1 / P) * blend_ns * 1e-9
    brick = N / P ** (1 / 3)
    return {"ranks": P, "brick_side": brick, "brick_gib": (brick + 5) ** 3 * 2 / 2**30, "render_s": t_r,
            "direct_send_s": ds, "direct_send_footprint_s": dsf, "binary_swap_s": bs}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="cube3 bench scaling_model", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ns-per-sample", type=float, help="skip the measurement")
    ap.add_argument("--bandwidth", type=float, default=12.5, help="GB/s per rank (assumed)")
    ap.add_argument("--latency", type=float, default=2.0, help="microseconds per message (assumed)")
    ap.add_argument("--cores", type=int, default=32, help="cores per rank (assumed node size)")
    ap.add_argument("--size", type=int, default=4096, help="volume side")
    ap.add_argument("--image", type=int, default=4096, help="image side")
    ap.add_argument("--json", default=os.path.join("bench", "results", "scaling_model.json"))
    a = ap.parse_args(argv)
    ns = a.ns_per_sample if a.ns_per_sample else measure_ns_per_sample()
    blend = measure_blend_ns_per_pixel()
    print(f"measured: {ns:.2f} ns/sample (fast engine, 1 thread), {blend:.2f} ns/pixel blend (numpy); "
          f"assumed: {a.bandwidth} GB/s, {a.latency} us/message, {a.cores} cores/rank; load {os.getloadavg()[0]:.1f}")
    print(f"{a.size}^3 uint16 ({2 * a.size ** 3 / 2**30:.0f} GiB) -> {a.image}^2, dense, one sample per voxel")
    hdr = (f"{'ranks':>6} {'brick':>6} {'GiB/rank':>9} {'render s':>9} {'dsend s':>9} {'dsend+fp s':>11} "
           f"{'bswap s':>9} {'fps':>6}")
    print(hdr)
    rows = []
    for P in (64, 128, 256, 512, 1024):
        r = model(P, a.size, a.image, a.image, ns, blend, a.cores, a.bandwidth * 1e9, a.latency * 1e-6)
        best_c = min(r["direct_send_footprint_s"], r["binary_swap_s"])
        r["fps"] = 1.0 / (r["render_s"] + best_c)
        rows.append(r)
        print(f"{P:>6} {r['brick_side']:6.0f} {r['brick_gib']:9.2f} {r['render_s']:9.3f} {r['direct_send_s']:9.3f} "
              f"{r['direct_send_footprint_s']:11.3f} {r['binary_swap_s']:9.3f} {r['fps']:6.1f}")
    os.makedirs(os.path.dirname(a.json) or ".", exist_ok=True)
    with open(a.json, "w") as f:
        json.dump({"ns_per_sample": ns, "blend_ns_per_pixel": blend, "assumed": vars(a), "rows": rows}, f, indent=1)
    print(f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
