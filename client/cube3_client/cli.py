"""`cube3 scan` (simulated acquisition device) and `cube3 view` (frame viewer)."""
from __future__ import annotations

import argparse
import sys

SCAN_EXAMPLE = """examples:
  cube3 scan --server 127.0.0.1:50051 --dataset live --simulate heart --size 128 --steps 20 --rate 5
  cube3 scan --server 127.0.0.1:50051 --dataset ct4d --file series.nii.gz --slabs 8
"""
VIEW_EXAMPLE = """examples:
  cube3 view --server 127.0.0.1:50051 --dataset live --frames 30 --output frames/
"""


def register(sub) -> None:
    p = sub.add_parser("scan", help="simulated acquisition device feeding time steps",
                       description="Stream time steps of a 4D dataset to a server, like a scanner.",
                       epilog=SCAN_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--server", default="127.0.0.1:50051", help="HOST:PORT")
    p.add_argument("--dataset", required=True, help="dataset name on the server")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--simulate", choices=["heart", "blobs", "crack"], help="procedural time series")
    src.add_argument("--file", help="4D file to replay")
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--rate", type=float, default=5.0, help="steps per second")
    p.add_argument("--slabs", type=int, default=1, help="send each step as K slabs")
    p.set_defaults(run=run_scan)

    v = sub.add_parser("view", help="stream frames from a server and save them",
                       description="Stream frames of a dataset from a server; print fps and latency.",
                       epilog=VIEW_EXAMPLE, formatter_class=argparse.RawDescriptionHelpFormatter)
    v.add_argument("--server", default="127.0.0.1:50051", help="HOST:PORT")
    v.add_argument("--dataset", required=True)
    v.add_argument("--frames", type=int, default=30)
    v.add_argument("--output", default=None, help="folder for PNG/EXR frames")
    v.set_defaults(run=run_view)


def run_scan(args) -> int:
    print("cube3 scan: the acquisition client is not built yet in this version", file=sys.stderr)
    return 3


def run_view(args) -> int:
    print("cube3 view: the streaming viewer is not built yet in this version", file=sys.stderr)
    return 3
