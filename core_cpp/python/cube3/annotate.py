"""Annotations drawn on a frame (`cube3 render --annotate`): lines of text at the top left (the
file, the time step) and a scale bar at the bottom left, in the data's units, measured in the
plane through the camera's focal point. Plain numpy + Pillow, on premultiplied RGBA frames."""
from __future__ import annotations

import math

import numpy as np

from .camera import Camera


def world_per_pixel(camera: Camera, height: int) -> float:
    """World units per pixel in the plane through the focal point, perpendicular to the view."""
    if camera.parallel_projection:
        return 2.0 * camera.parallel_scale / height
    d = float(np.linalg.norm(np.subtract(camera.focal_point, camera.position)))
    return 2.0 * d * math.tan(math.radians(camera.view_angle) / 2.0) / height


def nice_length(most: float) -> float:
    """The largest 1, 2 or 5 times a power of ten that is at most `most` (> 0)."""
    k = 10.0 ** math.floor(math.log10(most))
    return max(m * k for m in (1.0, 2.0, 5.0) if m * k <= most)


def annotate(frame: np.ndarray, lines: list[str], camera: Camera | None = None, units: str = "") -> np.ndarray:
    """A copy of an (h, w, 4) float premultiplied RGBA frame with `lines` at the top left and, when
    a camera is given, a scale bar about a fifth of the width long, labelled in `units`."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = frame.shape[:2]
    out = np.array(frame, dtype=np.float32, copy=True)
    font = ImageFont.load_default()
    text = Image.new("L", (w, h), 0)
    draw = ImageDraw.Draw(text)
    margin = max(3, h // 40)
    y = margin
    for line in lines:
        x0, y0, x1, y1 = draw.textbbox((margin, y), line, font=font)
        out[max(0, y0 - 2):min(h, y1 + 2), max(0, x0 - 3):min(w, x1 + 3)] = (0.08, 0.08, 0.09, 0.75)
        draw.text((margin, y), line, fill=255, font=font)
        y = y1 + 4
    if camera is not None:
        per_px = world_per_pixel(camera, h)
        length = nice_length(0.2 * w * per_px)
        px = max(1, round(length / per_px))
        label = f"{length:g} {units or 'units'}"
        ybar = h - margin - 4
        x0, y0, x1, y1 = draw.textbbox((margin, ybar - 16), label, font=font)
        out[max(0, y0 - 2):h - margin + 2, max(0, margin - 3):min(w, max(x1, margin + px) + 3)] = \
            (0.08, 0.08, 0.09, 0.75)
        out[ybar - 1:ybar + 2, margin:min(w, margin + px)] = (1.0, 1.0, 1.0, 1.0)
        draw.text((margin, ybar - 16), label, fill=255, font=font)
    t = np.asarray(text, dtype=np.float32)[..., None] / 255.0
    out[..., :3] = out[..., :3] * (1 - t) + t
    out[..., 3:] = np.maximum(out[..., 3:], t)
    return out
