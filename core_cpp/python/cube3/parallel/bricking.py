"""Bricking: recursive bisection of a volume into one brick per rank, with ghost layers.

Each brick owns the half-open index box [lo, hi) of sample positions (index coordinates
g = (p - origin) / spacing), and holds voxels [lo - ghost, hi + ghost] so tri-linear
interpolation (needs floor(g) + 1) and central-difference gradients (g +- 1) inside the
owned box read only local voxels. Ownership is half-open with -inf / +inf at the volume's
faces, so every sample of the full volume belongs to exactly one brick: no seams.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GHOST = 2  # voxels: 1 for tri-linear, 1 more for the gradient stencil


@dataclass(frozen=True)
class Brick:
    rank: int
    lo: tuple[int, int, int]   # owned sample box, index coordinates (x, y, z), inclusive
    hi: tuple[int, int, int]   # exclusive (the volume's last index + 1 at its far faces)
    shape: tuple[int, int, int]  # the whole volume (nz, ny, nx)
    ghost: int = GHOST

    @property
    def data_lo(self) -> tuple[int, int, int]:
        """First voxel (x, y, z) the brick holds."""
        x, y, z = self.lo
        g = self.ghost
        return (max(0, x - g), max(0, y - g), max(0, z - g))

    @property
    def data_hi(self) -> tuple[int, int, int]:
        """One past the last voxel (x, y, z) the brick holds."""
        nz, ny, nx = self.shape
        x, y, z = self.hi
        e = self.ghost + 1
        return (min(nx, x + e), min(ny, y + e), min(nz, z + e))

    def slices(self) -> tuple[slice, slice, slice]:
        """numpy (z, y, x) slices of the voxels this brick holds."""
        lo, hi = self.data_lo, self.data_hi
        return (slice(lo[2], hi[2]), slice(lo[1], hi[1]), slice(lo[0], hi[0]))

    def world_origin(self, origin, spacing) -> tuple[float, float, float]:
        x, y, z = (float(origin[a] + spacing[a] * self.data_lo[a]) for a in range(3))
        return (x, y, z)

    def world_region(self, origin, spacing) -> tuple[np.ndarray, np.ndarray]:
        """Owned half-open world box [lo, hi), infinite at the volume's faces."""
        n = self.shape[::-1]
        lo = np.array([-np.inf if self.lo[a] == 0 else origin[a] + spacing[a] * self.lo[a] for a in range(3)])
        hi = np.array([np.inf if self.hi[a] >= n[a] else origin[a] + spacing[a] * self.hi[a] for a in range(3)])
        return lo, hi

    @property
    def held_voxels(self) -> int:
        lo, hi = self.data_lo, self.data_hi
        return int(np.prod([hi[a] - lo[a] for a in range(3)]))


@dataclass(frozen=True)
class _Node:
    axis: int = -1          # split axis (x=0, y=1, z=2); -1 for a leaf
    split: int = 0          # index coordinate of the split plane
    low: _Node | None = None
    high: _Node | None = None
    rank: int = -1          # leaf only


class BrickTree:
    """The k-d tree of a decomposition: bricks and their visibility order for a camera."""

    def __init__(self, root: _Node, bricks: list[Brick], origin, spacing):
        self.root = root
        self.bricks = bricks
        self.origin = np.asarray(origin, dtype=np.float64)
        self.spacing = np.asarray(spacing, dtype=np.float64)

    def front_to_back(self, camera, unshear=None) -> list[int]:
        """Ranks in front-to-back order for every ray of the camera (a BSP property: at each
        split the half that holds the eye, or that the view direction enters first, is in front).
        unshear: RenderParams.unshear of a sheared grid (the splits are planes of its grid frame,
        where the view direction and the eye are the camera's mapped by it)."""
        order: list[int] = []
        direction, eye = np.asarray(camera.direction, dtype=np.float64), np.asarray(camera.position, np.float64)
        if unshear is not None:
            m = np.asarray(unshear, dtype=np.float64).reshape(3, 3)
            direction, eye = m @ direction, m @ eye

        def visit(node: _Node):
            if node.axis < 0:
                order.append(node.rank)
                return
            plane = self.origin[node.axis] + self.spacing[node.axis] * node.split
            if camera.parallel_projection:
                low_first = direction[node.axis] > 0
            else:
                low_first = eye[node.axis] < plane
            first, second = (node.low, node.high) if low_first else (node.high, node.low)
            assert first is not None and second is not None, "an inner node has both halves"
            visit(first)
            visit(second)

        visit(self.root)
        return order


def _ivec3(v) -> tuple[int, int, int]:
    return (int(v[0]), int(v[1]), int(v[2]))


def decompose(shape, nranks: int, origin=(0, 0, 0), spacing=(1, 1, 1), ghost: int = GHOST) -> BrickTree:
    """Split a (nz, ny, nx) volume into nranks bricks by recursive bisection of the longest
    extent (in world units), with brick sizes proportional to the ranks on each side."""
    if isinstance(nranks, bool) or not isinstance(nranks, (int, np.integer)) or nranks < 1:
        raise ValueError(f"nranks = {nranks!r} must be a positive integer")
    n = np.array(shape[::-1], dtype=np.int64)  # (nx, ny, nz)
    if np.any(n < 1):
        raise ValueError(f"shape {tuple(shape)} must be positive")
    spacing = np.asarray(spacing, dtype=np.float64)
    bricks: list[Brick] = []

    def split(lo, hi, ranks):
        if ranks == 1:
            rank = len(bricks)
            bricks.append(Brick(rank, _ivec3(lo), _ivec3(hi), tuple(shape), ghost))
            return _Node(rank=rank)
        ext = (hi - lo) * spacing
        for axis in np.argsort(-ext, kind="stable"):
            if hi[axis] - lo[axis] >= 2:
                break
        else:
            raise ValueError(f"volume {tuple(shape)} is too small for {nranks} bricks")
        r_low = ranks // 2
        at = int(lo[axis] + round((hi[axis] - lo[axis]) * r_low / ranks))
        at = min(max(at, lo[axis] + 1), hi[axis] - 1)
        hi_low = hi.copy()
        hi_low[axis] = at
        lo_high = lo.copy()
        lo_high[axis] = at
        low = split(lo, hi_low, r_low)
        high = split(lo_high, hi, ranks - r_low)
        return _Node(axis=int(axis), split=at, low=low, high=high)

    # The owned boxes tile [0, n) in index coordinates; the far faces are closed through the
    # infinite world regions, so samples at index n - 1 belong to the last brick.
    root = split(np.zeros(3, dtype=np.int64), n.copy(), int(nranks))
    return BrickTree(root, bricks, origin, spacing)
