"""Writing frames through OpenImageIO: premultiplied float RGBA in, PNG/EXR/TIFF/JPEG out."""
from __future__ import annotations

import os

import numpy as np


def to_rgba8(frame: np.ndarray) -> np.ndarray:
    """(h, w, 4) float premultiplied RGBA -> uint8, composited over black."""
    return (np.clip(frame, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def write_image(path, frame: np.ndarray, quality: int = 90) -> None:
    """Write a frame; the format follows the file extension (OIIO)."""
    import OpenImageIO as oiio

    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext in (".exr",):
        pixels = np.ascontiguousarray(frame, dtype=np.float32)
        fmt = oiio.FLOAT
    else:
        pixels = to_rgba8(frame)
        fmt = oiio.UINT8
    if ext in (".jpg", ".jpeg"):
        pixels = pixels[..., :3].copy()
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    if ext in (".jpg", ".jpeg"):
        spec.attribute("Compression", f"jpeg:{int(quality)}")
    out = oiio.ImageOutput.create(path)
    if out is None:
        raise ValueError(f"{path}: no image writer for '{ext}' ({oiio.geterror()})")
    try:
        if not out.open(path, spec):
            raise ValueError(f"{path}: cannot open for writing ({out.geterror()})")
        if not out.write_image(pixels):
            raise ValueError(f"{path}: write failed ({out.geterror()})")
    finally:
        out.close()


def read_image(path) -> np.ndarray:
    """Read an image as (h, w, c) float32 in [0, 1] (OIIO)."""
    import OpenImageIO as oiio

    path = os.fspath(path)
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise ValueError(f"{path}: cannot be read as an image ({oiio.geterror()})")
    try:
        return np.asarray(inp.read_image(format="float"))
    finally:
        inp.close()
