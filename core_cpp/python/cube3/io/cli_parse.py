"""The CLI's volume-shape and raw-layout options: --dims NXxNYxNZ (or N), and three numbers for --spacing / --origin."""
from __future__ import annotations

import re


def parse_dims(text: str) -> tuple[int, int, int]:
    """'64x64x32' or '64,64,32' -> (nx, ny, nz); a single 'N' is a cube, N x N x N."""
    parts = re.split(r"[x,\s]+", text.strip().lower())
    try:
        dims = tuple(int(p) for p in parts)
    except ValueError:
        raise ValueError(f"--dims {text!r} must be NXxNYxNZ, e.g. 256x256x128") from None
    if len(dims) == 1:
        dims = dims * 3
    if len(dims) != 3 or min(dims) < 1:
        raise ValueError(f"--dims {text!r} must be three positive integers NXxNYxNZ (or one, N, for a cube)")
    return dims


def parse_vec3(name: str, text: str) -> tuple[float, float, float]:
    """'1,1,2.5' or '1x1x2.5' -> three floats."""
    parts = [p for p in re.split(r"[x,\s]+", text.strip().lower()) if p]
    try:
        v = tuple(float(p) for p in parts)
    except ValueError:
        raise ValueError(f"{name} {text!r} must be three numbers, e.g. 1,1,2.5") from None
    if len(v) != 3:
        raise ValueError(f"{name} {text!r} must be three numbers, e.g. 1,1,2.5")
    return v
