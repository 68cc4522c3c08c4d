"""Cube-3: real-time volume rendering after Pfister, Kaufman and Chiueh's Cube-3 architecture.

Public API (stable): Device, Volume, Camera, TransferFunction, Shading, CancelToken,
RenderCancelled.
"""
from .camera import Camera
from .device import CancelToken, Device, RenderCancelled, Shading, Volume
from .transfer_function import TransferFunction

__all__ = ["CancelToken", "Camera", "Device", "RenderCancelled", "Shading", "TransferFunction", "Volume"]
__version__ = "0.1.0"
