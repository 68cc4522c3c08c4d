"""Frame encoders: premultiplied float RGBA -> RGBA8, PNG, JPEG, EXR.

PNG is written by the C++ core (cube3/png_encoder.hpp: straight alpha and the Up filter in
one pass, libdeflate at level 1, the GIL released): a dense 512^2 frame takes ~5 ms where
numpy + zlib took 15 ms and OIIO's writer ~57 ms (docs/service.md has the measurements).
JPEG and EXR go through OpenImageIO, whose Python binding writes files only, so each encode
goes through a private file in a memory-backed folder (/dev/shm when there is one) that is read
back and removed. Every PNG decodes with any reader (OIIO's included).
"""
from __future__ import annotations

import itertools
import os
import tempfile
import threading

import numpy as np

from cube3.image_io import to_rgba8

from . import _core

FORMATS = ("rgba8", "png", "jpeg", "exr_float", "exr_half")
_EXT = {"png": ".png", "jpeg": ".jpg", "exr_float": ".exr", "exr_half": ".exr"}
_counter = itertools.count()
_scratch_dir: str | None = None
_scratch_lock = threading.Lock()


def _scratch() -> str:
    global _scratch_dir
    with _scratch_lock:
        if _scratch_dir is None:
            base = "/dev/shm" if os.access("/dev/shm", os.W_OK) else None
            _scratch_dir = tempfile.mkdtemp(prefix="cube3-enc-", dir=base)
        return _scratch_dir


def encode(frame: np.ndarray, fmt: str, quality: int = 90) -> bytes:
    """Encode an (h, w, 4) float32 premultiplied frame."""
    if fmt == "rgba8":
        return to_rgba8(frame).tobytes()
    if fmt not in _EXT:
        raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "png":
        return _core.encode_png_premultiplied(np.asarray(frame, np.float32), PNG_LEVEL)
    import OpenImageIO as oiio

    h, w, _ = frame.shape
    if fmt.startswith("exr"):
        pixels = np.ascontiguousarray(frame, dtype=np.float32)
        spec = oiio.ImageSpec(w, h, 4, oiio.HALF if fmt == "exr_half" else oiio.FLOAT)
        spec.attribute("compression", "zip")
    else:  # jpeg
        pixels = np.ascontiguousarray(to_rgba8(frame)[..., :3])
        spec = oiio.ImageSpec(w, h, 3, oiio.UINT8)
        spec.attribute("Compression", f"jpeg:{int(quality)}")
    path = os.path.join(_scratch(), f"{os.getpid()}-{next(_counter)}{_EXT[fmt]}")
    out = oiio.ImageOutput.create(path)
    try:
        if out is None or not out.open(path, spec) or not out.write_image(pixels):
            raise RuntimeError(f"encoding {fmt} failed: {oiio.geterror() if out is None else out.geterror()}")
        out.close()
        with open(path, "rb") as f:
            return f.read()
    finally:
        try:
            os.unlink(path)
        except FileNotFoundError:
            pass


PNG_LEVEL = 1  # libdeflate's fastest; 12 is its smallest


def encode_png(rgba: np.ndarray, level: int = PNG_LEVEL) -> bytes:
    """An 8-bit RGBA PNG of an (h, w, 4) uint8 array (straight alpha), stored as it is."""
    if rgba.dtype != np.uint8 or rgba.ndim != 3 or rgba.shape[2] != 4:
        raise ValueError(f"encode_png needs an (h, w, 4) uint8 array, not {rgba.dtype} {rgba.shape}")
    return _core.encode_png_rgba8(np.ascontiguousarray(rgba), level)


def decode(data: bytes, fmt: str, width: int, height: int) -> np.ndarray:
    """Decode a frame: (h, w, 4) uint8 for rgba8/png, (h, w, 3) uint8 for jpeg, float32 for exr."""
    if fmt == "rgba8":
        arr = np.frombuffer(data, np.uint8)
        if arr.size != width * height * 4:
            raise ValueError(f"rgba8 frame has {arr.size} bytes, expected {width} x {height} x 4")
        return arr.reshape(height, width, 4)
    if fmt not in _EXT:
        raise ValueError(f"format {fmt!r} is not one of {', '.join(FORMATS)}")
    import OpenImageIO as oiio

    path = os.path.join(_scratch(), f"{os.getpid()}-d{next(_counter)}{_EXT[fmt]}")
    with open(path, "wb") as f:
        f.write(data)
    try:
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise ValueError(f"cannot decode {fmt} frame: {oiio.geterror()}")
        try:
            return np.asarray(inp.read_image(format="float" if fmt.startswith("exr") else "uint8"))
        finally:
            inp.close()
    finally:
        os.unlink(path)
