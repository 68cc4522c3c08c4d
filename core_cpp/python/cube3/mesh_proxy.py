"""A mesh's level of detail for interactive frames: its field resampled on a regular grid.

Projected tetrahedra cost the same for every cell whatever the image size (a 1.4M-tet mesh
takes ~0.45 s per frame at 128^2 on 2 cores, plus its sort), so shrinking the image
does not make a large mesh's steering frames fast. While the view changes, the service can
instead ray-cast the mesh's own piecewise-linear field sampled at the points of a regular grid
(`MeshProxy`, built once per mesh); the full-quality frame after the view stops is always the
projected tetrahedra in the exact visibility order.

The picture keeps the mesh's conventions: the same transfer function over the same scalar
range, opacity per unit world distance (both renderers correct for their step), no shading.
Grid points no cell holds (outside the mesh, in its cavities) get a value below every value
of the field, which the proxy's transfer function (`MeshProxy.transfer_function`) maps to
zero opacity; the field's own values map exactly as the mesh's transfer function maps them.
Where a ray crosses the boundary, tri-linear interpolation between an inside and an outside
point passes through the values in between: a rind up to one grid cell thick, the price of
this level of detail.
"""
from __future__ import annotations

import math

import numpy as np

from . import _core
from .transfer_function import TransferFunction

MIN_SIDE = 32
MAX_SIDE = 192  # 192^3 float32: 28 MB
POINTS_PER_TET_SIDE = 1.5  # grid points along the long side per cube root of the tetrahedra
GAP = 0.02  # of the field's range: the outside value lies 2 GAP below the field's minimum


def grid_for(bounds, n_tets: int, side: int | None = None):
    """(dims (nx, ny, nz), origin, spacing) of the proxy grid of a mesh: isotropic spacing,
    `side` points along the longest axis (default 1.5 x cbrt(n_tets), within [32, 192])."""
    if side is None:
        side = round(POINTS_PER_TET_SIDE * max(1, n_tets) ** (1 / 3))
        side = max(MIN_SIDE, min(MAX_SIDE, side))
    if side < 2:
        raise ValueError(f"side = {side}: a proxy grid needs at least 2 points along its longest axis")
    lo = np.array(bounds[0::2], float)
    ext = np.array(bounds[1::2], float) - lo
    h = float(ext.max()) / (side - 1)
    if not h > 0:
        raise ValueError(f"mesh bounds {tuple(bounds)} have no extent")
    dims = tuple(math.floor(float(e) / h + 1e-9) + 1 for e in ext)
    return dims, tuple(lo.tolist()), (h, h, h)


class MeshProxy:
    """The field of `mesh` (a cube3.Mesh) on a regular grid, as a volume of `device`."""

    def __init__(self, device, mesh, side: int | None = None, threads: int = 0):
        self.mesh = mesh
        dims, origin, spacing = grid_for(mesh.bounds, mesh.n_tets, side)
        lo, hi = (float(v) for v in mesh.scalar_range)
        self.outside = lo - 2 * GAP * (hi - lo if hi > lo else 1.0)  # below every value of the field
        data = _core.mesh.resample_to_grid(mesh._core, dims, origin, spacing, self.outside, threads)
        self.volume = device.load_volume(data, spacing=spacing, origin=origin, scalar_range=(self.outside, hi))
        self.dims, self.spacing = dims, spacing
        self._remapped: tuple = (None, None)  # (the mesh's transfer function, the proxy's): steering reuses it

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.dims)) * 4

    def transfer_function(self, tf: TransferFunction | None) -> TransferFunction:
        """`tf` (the mesh's transfer function; None = the default) as the proxy volume's, over
        data values from the outside value up: zero opacity up to halfway to the field's
        minimum, then exactly what `tf` gives every value the field takes (the same piecewise
        linear function of the data value, held constant beyond its range's ends as the mesh
        renderer's table holds it)."""
        tf = tf if tf is not None else TransferFunction()
        if tf.table2d is not None:
            raise ValueError("transfer_function.table2d is not supported for meshes (no gradients)")
        lo, hi = tf.resolved_range(self.mesh.scalar_range)
        fmin, fmax = (float(v) for v in self.mesh.scalar_range)
        top = max(hi, fmax, fmin + 1e-30)

        def u(v):  # a data value -> the proxy's normalised scalar
            return np.clip((np.asarray(v, float) - self.outside) / (top - self.outside), 0.0, 1.0)

        def knots(points):  # (x, ...) over the range -> rows (u, ...) for the values above fmin
            pts = np.array(points, float)
            v = lo + pts[:, 0] * (hi - lo)
            at_min = [np.interp(fmin, v, pts[:, c]) for c in range(1, pts.shape[1])]
            keep = v > fmin
            return np.vstack([[u(fmin), *at_min], np.column_stack([u(v[keep]), pts[keep, 1:]])])
        opacity = np.vstack([[(0.0, 0.0), (float(u((self.outside + fmin) / 2)), 0.0)], knots(tf.opacity)])
        return TransferFunction(color=knots(tf.color), opacity=opacity, range=(self.outside, top))

    def _remap(self, tf: TransferFunction | None) -> TransferFunction:
        """transfer_function(tf), made once per function: the same object every frame lets the
        device reuse its committed tables instead of rebuilding them."""
        given, remapped = self._remapped
        if given is None or given is not tf:
            remapped = self.transfer_function(tf)
            self._remapped = (tf, remapped)
        return remapped

    def render(self, device, camera, width: int, height: int, *, transfer_function: TransferFunction | None = None,
               sample_distance: float | None = None) -> np.ndarray:
        """The proxy volume ray-cast: (height, width, 4) float32 premultiplied RGBA."""
        return device.render(self.volume, camera, width, height, mode="composite",
                             transfer_function=self._remap(transfer_function),
                             sample_distance=sample_distance)
