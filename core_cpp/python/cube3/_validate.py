"""Boundary checks shared by the public API: each raises an error that names the argument."""
from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np


def vec3(name: str, value) -> tuple[float, float, float]:
    try:
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be three numbers, got {value!r}") from None
    if arr.size != 3:
        raise ValueError(f"{name} must be three numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} = {tuple(arr.tolist())} is not finite")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def positive_vec3(name: str, value) -> tuple[float, float, float]:
    v = vec3(name, value)
    if min(v) <= 0:
        raise ValueError(f"{name} = {v} must be positive")
    return v


def finite_number(name: str, value, *, lo: float | None = None, hi: float | None = None,
                  lo_open: bool = False, hi_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} = {v} is not finite")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name} = {v} must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{name} = {v} must be {'<' if hi_open else '<='} {hi}")
    return v


def image_side(name: str, value, limit: int = 16384) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if v <= 0 or v > limit:
        raise ValueError(f"{name} = {v} must be in 1..{limit}")
    return v


def points(name: str, value, ncols: int) -> np.ndarray:
    """Transfer-function points: rows of ncols numbers in [0, 1], x strictly increasing."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a list of {ncols}-tuples, got {value!r}") from None
    if arr.ndim != 2 or arr.shape[1] != ncols or arr.shape[0] < 1:
        raise ValueError(f"{name} must be a list of {ncols}-tuples, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} has non-finite values")
    bad = np.argwhere((arr < 0) | (arr > 1))
    if bad.size:
        i, k = bad[0]
        raise ValueError(f"{name}[{i}][{k}] = {arr[i, k]} is outside [0, 1]")
    dx = np.diff(arr[:, 0])
    if np.any(dx <= 0):
        i = int(np.argmax(dx <= 0)) + 1
        raise ValueError(f"{name}: x must increase, but point {i} has x = {arr[i, 0]} "
                         f"after x = {arr[i - 1, 0]}")
    return arr


def one_of(name: str, value, choices: Sequence[str]) -> str:
    if value not in choices:
        raise ValueError(f"{name} = {value!r} is not one of {', '.join(map(repr, choices))}")
    return value


def renamed(exc: Exception, name: str, as_written: str) -> str:
    """An error's message with the argument `name` (and its dotted members) named as the caller
    wrote it: a wire decoder turns "camera.position = ..." into "params.camera.position = ...",
    so a value is checked once, by its constructor, and the message still names the field."""
    return re.sub(rf"\b{re.escape(name)}(?=[.\s:]|$)", as_written, str(exc))
