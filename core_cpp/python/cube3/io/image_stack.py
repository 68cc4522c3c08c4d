"""Image slices through OpenImageIO: a multi-page TIFF, or a list of numbered PNG/TIFF/EXR/JPEG files,
one image = one z slice (flipped so that image row 0 is the largest y)."""
from __future__ import annotations

import os

import numpy as np

from .types import VolumeFile, VolumeFileError, _device_array, _single

IMAGE_EXTS = (".png", ".tif", ".tiff", ".exr", ".jpg", ".jpeg")


def _n_subimages(path: str) -> int:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        return 0
    try:
        n = 1
        while inp.seek_subimage(n, 0):
            n += 1
        return n
    finally:
        inp.close()


def _read_oiio(path: str, subimage: int = 0) -> np.ndarray:
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise VolumeFileError(f"{path}: cannot be read as an image ({oiio.geterror()})")
    try:
        if subimage and not inp.seek_subimage(subimage, 0):
            raise VolumeFileError(f"{path}: has no page {subimage}")
        px = inp.read_image(format=inp.spec().format)  # the file's own pixel type
        if px is None:
            raise VolumeFileError(f"{path}: cannot read page {subimage} ({inp.geterror()})")
    finally:
        inp.close()
    px = np.asarray(px)
    if px.ndim == 2:
        return px
    if px.shape[2] == 1:
        return px[..., 0]
    rgb = px[..., :3] if px.shape[2] >= 3 else px[..., :1]
    if np.all(rgb == rgb[..., :1]):
        return rgb[..., 0]
    lum = rgb.astype(np.float32) @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    return lum.astype(px.dtype) if px.dtype.kind in "ui" else lum


def _image_stack(path: str, files: list[str], multipage: bool = False) -> VolumeFile:
    """Slices -> volume: page/file k is z = k; image row 0 is the top (largest y)."""
    if multipage:
        planes = [_read_oiio(files[0], k) for k in range(_n_subimages(files[0]))]
        names = [f"{files[0]} page {k}" for k in range(len(planes))]
    else:
        planes = [_read_oiio(f) for f in files]
        names = files
    for name, p in zip(names, planes, strict=True):
        if p.shape != planes[0].shape:
            raise VolumeFileError(f"{name}: slice is {p.shape[1]}x{p.shape[0]} pixels; "
                                  f"the first slice ({names[0]}) is {planes[0].shape[1]}x{planes[0].shape[0]}")
        if p.dtype != planes[0].dtype:
            raise VolumeFileError(f"{name}: pixel type {p.dtype} differs from the first slice's {planes[0].dtype}")
    vol = np.stack(planes)[:, ::-1, :]
    fmt = os.path.splitext(files[0])[1].lstrip(".").lower()
    return _single(path, _device_array(path, vol), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0), None,
                   ("multipage-" if multipage else "stack-") + fmt)
