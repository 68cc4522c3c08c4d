"""Transfer functions, mirroring vtkColorTransferFunction + vtkPiecewiseFunction."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from . import _validate as V


@dataclass(frozen=True, eq=False)
class TransferFunction:
    """Piecewise-linear colour points (x, r, g, b) and opacity points (x, a) over x in [0, 1].

    x is the normalised scalar u = (v - lo) / (hi - lo) for range = (lo, hi); range=None uses
    the volume's scalar range. Opacity is per unit world distance (VTK's scalar opacity unit
    distance 1). An optional 2D table over (u, |grad u| / gradient_max), shaped
    (n_gradient, n_value, 4) RGBA in [0, 1], replaces both functions.
    """

    # Any array-like in; float64 (n, 4) / (n, 2) arrays and a float32 table after __post_init__.
    color: Any = ((0.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0, 1.0))
    opacity: Any = ((0.0, 0.0), (1.0, 1.0))
    range: tuple[float, float] | None = None
    table2d: Any = None
    gradient_max: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "color", V.points("transfer_function.color", self.color, 4))
        object.__setattr__(self, "opacity", V.points("transfer_function.opacity", self.opacity, 2))
        if self.range is not None:
            lo, hi = (V.finite_number("transfer_function.range", r) for r in self.range)
            if not hi > lo:
                raise ValueError(f"transfer_function.range = ({lo}, {hi}) must be increasing")
            object.__setattr__(self, "range", (lo, hi))
        if self.table2d is not None:
            t = np.asarray(self.table2d, dtype=np.float32)
            if t.ndim != 3 or t.shape[2] != 4 or t.shape[0] < 2 or t.shape[1] < 2:
                raise ValueError(f"transfer_function.table2d must be (n_gradient, n_value, 4), got {t.shape}")
            if not np.all(np.isfinite(t)) or t.min() < 0 or t.max() > 1:
                raise ValueError("transfer_function.table2d values must be in [0, 1]")
            object.__setattr__(self, "table2d", np.ascontiguousarray(t))
            V.finite_number("transfer_function.gradient_max", self.gradient_max, lo=0, lo_open=True)

    @classmethod
    def grey_ramp(cls, opacity: float = 1.0, range=None) -> TransferFunction:
        """Linear grey colour, constant opacity: MIP of it is the normalised max."""
        return cls(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, opacity), (1, opacity)], range=range)

    @classmethod
    def from_vtk(cls, color, opacity) -> TransferFunction:
        """A function given as VTK writes it: points in data units, as the nodes of a
        vtkColorTransferFunction (x, r, g, b) and a vtkPiecewiseFunction (x, a), or those
        objects themselves (ParaView's, 3D Slicer's). The range spans every point's x, and the
        points are normalised over it, so the picture is the one VTK draws of the same data."""
        color_pts = _vtk_nodes(color, 4, "color")
        opacity_pts = _vtk_nodes(opacity, 2, "opacity")
        xs = [p[0] for p in color_pts] + [p[0] for p in opacity_pts]
        lo, hi = min(xs), max(xs)
        if not hi > lo:
            raise ValueError(f"transfer_function: the points span no range (every x is {lo:g})")

        def norm(x: float) -> float:
            return (x - lo) / (hi - lo)

        return cls(color=[(norm(x), r, g, b) for x, r, g, b in color_pts],
                   opacity=[(norm(x), a) for x, a in opacity_pts], range=(lo, hi))

    def eval(self, u):
        """Exact (r, g, b, a) at normalised scalars u (float64), clamped at the end points."""
        u = np.asarray(u, dtype=np.float64)
        c, o = self.color, self.opacity
        rgb = np.stack([np.interp(u, c[:, 0], c[:, k]) for k in (1, 2, 3)], axis=-1)
        return rgb, np.interp(u, o[:, 0], o[:, 1])

    def resolved_range(self, scalar_range) -> tuple[float, float]:
        lo, hi = self.range if self.range is not None else scalar_range
        if not hi > lo:
            hi = lo + 1.0
        return float(lo), float(hi)


def _vtk_nodes(points, ncols: int, name: str) -> list[tuple[float, ...]]:
    """Rows of `ncols` numbers from a list, or from a VTK function's nodes (GetNodeValue)."""
    if hasattr(points, "GetSize") and hasattr(points, "GetNodeValue"):
        rows = []
        for i in range(points.GetSize()):
            node = [0.0] * (6 if ncols == 4 else 4)  # (x, r, g, b, midpoint, sharpness) / (x, a, ...)
            points.GetNodeValue(i, node)
            rows.append(tuple(float(v) for v in node[:ncols]))
    else:
        try:
            rows = [tuple(float(v) for v in p) for p in points]
        except (TypeError, ValueError):
            raise TypeError(f"transfer_function.{name} must be ({'x, r, g, b' if ncols == 4 else 'x, a'}) points "
                            f"in data units or a VTK function, got {points!r}") from None
    if not rows or any(len(r) != ncols for r in rows):
        raise ValueError(f"transfer_function.{name} must be a non-empty list of {ncols}-tuples in data units")
    return rows
