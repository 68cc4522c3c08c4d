"""The camera, in VTK's model (vtkCamera), so that any frame can be compared with a VTK render."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import _validate as V

# Anatomical views as 3D Slicer's view buttons: (towards the camera from the focal point, view-up),
# in RAS. The four side views have superior up; the views from above and below have anterior up.
VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "anterior": ((0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
    "posterior": ((0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "left": ((-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "right": ((1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "superior": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "inferior": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
}
# With no --view: anterior for data in a patient frame; otherwise VTK's reset camera, which looks
# down -z with +y up (the same as "superior").
DEFAULT_PATIENT_VIEW = "anterior"


def default_view(patient_frame: str | None) -> str:
    """The view a camera starts from: anterior for data in a patient frame (cube3.orientation)."""
    return DEFAULT_PATIENT_VIEW if patient_frame else "superior"


@dataclass(frozen=True)
class Camera:
    """position / focal_point / view_up / view_angle / parallel_projection / parallel_scale, as in VTK.

    >>> Camera(position=(0, 0, 5), focal_point=(0, 0, 0), view_up=(0, 1, 0))
    """

    position: tuple = (0.0, 0.0, 1.0)
    focal_point: tuple = (0.0, 0.0, 0.0)
    view_up: tuple = (0.0, 1.0, 0.0)
    view_angle: float = 30.0
    parallel_projection: bool = False
    parallel_scale: float = 1.0

    def __post_init__(self):
        pos = V.vec3("camera.position", self.position)
        foc = V.vec3("camera.focal_point", self.focal_point)
        up = V.vec3("camera.view_up", self.view_up)
        ang = V.finite_number("camera.view_angle", self.view_angle, lo=0, hi=180, lo_open=True, hi_open=True)
        scale = V.finite_number("camera.parallel_scale", self.parallel_scale, lo=0, lo_open=True)
        d = np.subtract(foc, pos)
        if not np.any(d):
            raise ValueError(f"camera.position equals camera.focal_point {pos}")
        if not np.any(up):
            raise ValueError("camera.view_up is the zero vector")
        s = np.linalg.norm(np.cross(d / np.linalg.norm(d), np.asarray(up) / np.linalg.norm(up)))
        if s < 1e-6:
            raise ValueError(f"camera.view_up {up} is parallel to the view direction {tuple(d.tolist())}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "focal_point", foc)
        object.__setattr__(self, "view_up", up)
        object.__setattr__(self, "view_angle", ang)
        object.__setattr__(self, "parallel_projection", bool(self.parallel_projection))
        object.__setattr__(self, "parallel_scale", scale)

    @property
    def direction(self) -> np.ndarray:
        d = np.subtract(self.focal_point, self.position)
        return d / np.linalg.norm(d)

    @classmethod
    def framing(cls, bounds, *, view: str | None = None, azimuth: float = 0.0, elevation: float = 0.0,
                roll: float = 0.0, zoom: float = 1.0, parallel: bool = False, view_angle: float = 30.0) -> Camera:
        """Frame a box as vtkRenderer.ResetCamera does, then vtkCamera.Azimuth, Elevation, Roll, Zoom.

        bounds = (xmin, xmax, ymin, ymax, zmin, zmax). view: one of VIEWS
        (anterior, posterior, left, right, superior, inferior in RAS world space) to start
        from; None starts as VTK's default camera does, looking down -z with +y up. azimuth
        turns about view_up, elevation about the right axis, roll about the view direction
        (degrees); zoom > 1 narrows the view angle (parallel: the parallel scale), as
        vtkCamera.Zoom.
        """
        b = np.asarray(bounds, dtype=np.float64).reshape(6)
        if not np.all(np.isfinite(b)):
            raise ValueError(f"bounds = {tuple(b.tolist())} is not finite")
        center = np.array([(b[0] + b[1]) / 2, (b[2] + b[3]) / 2, (b[4] + b[5]) / 2])
        radius = 0.5 * float(np.linalg.norm([b[1] - b[0], b[3] - b[2], b[5] - b[4]])) or 0.5
        dist = radius / math.sin(math.radians(view_angle) / 2)
        back, up = (np.array(v) for v in _start_view(view))
        back, up = _orbit(back, up, azimuth, elevation)
        cam = cls(position=tuple(center + dist * back), focal_point=tuple(center), view_up=tuple(up),
                  view_angle=view_angle, parallel_projection=parallel, parallel_scale=radius)
        return cam.rolled(roll).zoomed(zoom)

    def orbit(self, azimuth: float = 0.0, elevation: float = 0.0) -> Camera:
        """A copy rotated about the focal point (vtkCamera.Azimuth then Elevation)."""
        foc = np.asarray(self.focal_point)
        off = np.asarray(self.position) - foc
        dist = float(np.linalg.norm(off))
        back, up = _orbit(off / dist, np.asarray(self.view_up, dtype=np.float64), azimuth, elevation)
        return replace(self, position=tuple(foc + dist * back), view_up=tuple(up))

    def rolled(self, degrees: float) -> Camera:
        """A copy with view_up turned about the view direction (vtkCamera.Roll)."""
        degrees = V.finite_number("roll", degrees)
        if not degrees:
            return self
        up = _rotate(np.asarray(self.view_up, dtype=np.float64), self.direction, degrees)
        return replace(self, view_up=tuple(up))

    def zoomed(self, factor: float) -> Camera:
        """A copy seeing factor times closer (vtkCamera.Zoom): the view angle divided by factor,
        or for a parallel projection the parallel scale."""
        factor = V.finite_number("zoom", factor, lo=0, lo_open=True)
        if factor == 1.0:
            return self
        if self.parallel_projection:
            return replace(self, parallel_scale=self.parallel_scale / factor)
        return replace(self, view_angle=self.view_angle / factor)


def _start_view(view: str | None):
    if view is None:
        return (0.0, 0.0, 1.0), (0.0, 1.0, 0.0)
    if view not in VIEWS:
        raise ValueError(f"view = {view!r} is not one of {', '.join(VIEWS)}")
    return VIEWS[view]


def _rotate(v: np.ndarray, axis: np.ndarray, deg: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    t = math.radians(deg)
    return v * math.cos(t) + np.cross(axis, v) * math.sin(t) + axis * np.dot(axis, v) * (1 - math.cos(t))


def _orbit(back: np.ndarray, up: np.ndarray, azimuth: float, elevation: float):
    up = up - np.dot(up, back) * back
    up = up / np.linalg.norm(up)
    back = _rotate(back, up, azimuth)
    right = np.cross(up, back)
    back = _rotate(back, right, -elevation)  # positive: the camera rises, as vtkCamera.Elevation
    up = np.cross(back, right)
    return back / np.linalg.norm(back), up / np.linalg.norm(up)
