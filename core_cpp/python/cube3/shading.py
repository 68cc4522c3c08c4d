"""Phong shading coefficients (VTK's vtkVolumeProperty defaults); plain data, no device."""
from __future__ import annotations

from dataclasses import dataclass

from . import _validate as V


@dataclass(frozen=True)
class Shading:
    """Phong coefficients (VTK's defaults); the light is a headlight at the camera."""

    ambient: float = 0.1
    diffuse: float = 0.7
    specular: float = 0.2
    specular_power: float = 10.0

    def __post_init__(self):
        for name in ("ambient", "diffuse", "specular", "specular_power"):
            V.finite_number(f"shading.{name}", getattr(self, name), lo=0)
