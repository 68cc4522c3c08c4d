"""Cube-3: real-time volume rendering after Pfister, Kaufman and Chiueh's Cube-3 architecture.

Public API (stable): Device, Volume, Camera, TransferFunction, Shading, CancelToken,
RenderCancelled.

The plain types (Camera, TransferFunction, Shading, cube3.presets, cube3.vocabulary) load
nothing compiled; the device names (Device, Volume, CancelToken, RenderCancelled) load the
C++ core (cube3._core) on first use, so a remote client imports `cube3` without it.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .camera import Camera
from .shading import Shading
from .transfer_function import TransferFunction

if TYPE_CHECKING:
    from .device import CancelToken, Device, RenderCancelled, Volume

_DEVICE_NAMES = ("CancelToken", "Device", "RenderCancelled", "Volume")

__all__ = ["Camera", "CancelToken", "Device", "RenderCancelled", "Shading", "TransferFunction", "Volume"]
__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name in _DEVICE_NAMES:
        # Loaded on first use only (importlib, not an import statement: importing cube3 must not
        # reach the compiled core, and the import contracts in pyproject.toml check exactly that).
        device = importlib.import_module(".device", __name__)
        return getattr(device, name)
    raise AttributeError(f"module 'cube3' has no attribute {name!r}")
