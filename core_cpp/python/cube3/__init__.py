"""Cube-3: real-time volume rendering after Pfister, Kaufman and Chiueh's Cube-3 architecture.

Public API (stable): Device, Volume, Camera, TransferFunction, Shading.
"""
from .camera import Camera
from .device import Device, Shading, Volume
from .transfer_function import TransferFunction

__all__ = ["Camera", "Device", "Shading", "TransferFunction", "Volume"]
__version__ = "0.1.0"
