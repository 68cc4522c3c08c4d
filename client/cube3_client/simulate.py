"""Procedural time series for the simulated scanner (`cube3 scan --simulate KIND`).

Each series yields uint16 volumes (nz, ny, nx) with values over 0..65535, cheap enough
to generate at scanner rates (separable or thresholded fields, no per-voxel loops).
"""
from __future__ import annotations

import math

import numpy as np

KINDS = ("heart", "blobs", "crack")
VMAX = 65535


def _axes(n: int):
    c = np.linspace(-1.0, 1.0, n, dtype=np.float32)
    return c[:, None, None], c[None, :, None], c[None, None, :]  # z, y, x


class Heart:
    """A beating heart-like shell: an ellipsoidal wall whose radius pulses, one beat per `period` steps."""

    R_MIN, R_MAX = 0.45, 0.60  # the wall's radius over a beat

    def __init__(self, n: int, period: int = 20):
        z, y, x = _axes(n)
        self.r = np.sqrt(x * x + (1.2 * y) ** 2 + (0.9 * z) ** 2)
        self.period = period
        self.width = max(2.5 / n, 0.05)
        # The wall is non-zero only where |r - radius| < width: a shell holding ~10% of the
        # voxels. A step computes just those (the same float32 arithmetic, so the same values)
        # and leaves the rest zero: ~5x faster than the whole grid, so the scanner keeps up
        # with the ingest it is meant to exercise.
        r = self.r.ravel()
        margin = 2 * self.width
        self._shell = np.flatnonzero((r > self.R_MIN - margin) & (r < self.R_MAX + margin))
        self._r_shell = r[self._shell]

    def radius(self, t: int) -> float:
        beat = 0.5 + 0.5 * math.sin(2 * math.pi * t / self.period)
        return 0.45 + 0.15 * beat  # R_MIN .. R_MAX

    def __call__(self, t: int) -> np.ndarray:
        out = np.zeros(self.r.shape, np.uint16)
        wall = np.clip(1.0 - np.abs(self._r_shell - self.radius(t)) / self.width, 0.0, 1.0)
        out.ravel()[self._shell] = (wall * VMAX).astype(np.uint16)
        return out

    def reference(self, t: int) -> np.ndarray:
        """The same step over the whole grid (what __call__ is tested against)."""
        wall = np.clip(1.0 - np.abs(self.r - self.radius(t)) / self.width, 0.0, 1.0)
        return (wall * VMAX).astype(np.uint16)


class Blobs:
    """Gaussian blobs advected around a vortex (separable, so one step costs a few N^3 products)."""

    def __init__(self, n: int, count: int = 4, seed: int = 3):
        rng = np.random.default_rng(seed)
        self.c = np.linspace(-1.0, 1.0, n, dtype=np.float32)
        self.start = rng.uniform(-0.5, 0.5, size=(count, 3))
        self.speed = rng.uniform(0.5, 1.5, size=count)
        self.sigma = rng.uniform(0.12, 0.2, size=count)

    def __call__(self, t: int) -> np.ndarray:
        out = np.zeros((self.c.size,) * 3, np.float32)
        for (x0, y0, z0), w, s in zip(self.start, self.speed, self.sigma, strict=True):
            a = 0.1 * w * t  # rotation about z, plus a slow drift in z
            x = x0 * math.cos(a) - y0 * math.sin(a)
            y = x0 * math.sin(a) + y0 * math.cos(a)
            z = ((z0 + 0.02 * t + 1) % 2) - 1
            gx, gy, gz = (np.exp(-((self.c - v) ** 2) / (2 * s * s)) for v in (x, y, z))
            out += gz[:, None, None] * (gy[:, None] * gx[None, :])[None]
        return (np.clip(out, 0, 1) * VMAX).astype(np.uint16)


class Crack:
    """A block of material with a crack that grows through it along x, one column per step."""

    def __init__(self, n: int, steps: int = 40):
        z, y, x = _axes(n)
        self.z, self.y, self.x = z, y, x
        self.block = ((np.abs(x) < 0.8) & (np.abs(y) < 0.6) & (np.abs(z) < 0.6))
        self.wobble = 0.08 * np.sin(7 * y) * np.cos(5 * z)
        self.steps = steps
        self.width = max(1.5 / n, 0.03)

    def __call__(self, t: int) -> np.ndarray:
        tip = -0.8 + 1.6 * min(1.0, (t % (self.steps + 1)) / self.steps)
        crack = (np.abs(self.y - self.wobble) < self.width * (1 + (tip - self.x))) & (self.x < tip)
        return np.where(self.block & ~crack, 50000, 0).astype(np.uint16)


def series(kind: str, n: int):
    """The generator function step -> volume of a procedural series."""
    if kind not in KINDS:
        raise ValueError(f"--simulate {kind!r} is not one of {', '.join(KINDS)}")
    if not 4 <= n <= 1024:
        raise ValueError(f"a simulated series has 4..1024 voxels per side, not {n} (cube3 scan --dims)")
    return {"heart": Heart, "blobs": Blobs, "crack": Crack}[kind](n)
