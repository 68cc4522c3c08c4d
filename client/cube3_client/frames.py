"""A frame as the client receives it: the encoded bytes, what the server says about them,
and decoding to pixels (numpy alone for rgba8; OpenImageIO for PNG, JPEG and EXR; PyAV for the
H.264 frames of a stream, which its FrameStream decodes as they arrive)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cube3_wire.names import FORMATS
from cube3_wire.types import FrameLevel
from cube3_wire.v1 import render_pb2 as pb


@dataclass
class Frame:
    """A frame as received: the encoded bytes and what the server says about them."""

    sequence: int
    time_step: int
    width: int
    height: int
    format: str
    data: bytes
    render_ms: float
    encode_ms: float
    interactive: bool
    quality: int
    params_generation: int
    update_id: int = 0  # the client's id of the update this frame shows (StreamFrames)
    received: float = field(default_factory=time.perf_counter)  # local perf_counter at arrival
    # StreamFrames: the stage and reduction of this frame (None for Render), and the update_ids
    # of every update it is the first to show (updates merged while a frame rendered).
    level: FrameLevel | None = None
    update_ids: tuple[int, ...] = ()
    # Pixels decoded on arrival, for the stream encodings (h264: each frame refers to the ones
    # before, so the stream's decoder takes every frame in order); None: image() decodes data.
    pixels: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def from_message(cls, m: pb.Frame) -> Frame:
        lv = m.level if m.HasField("level") else None
        level = None if lv is None else FrameLevel(lv.stage, lv.image_scale, lv.sample_distance_scale, lv.quality,
                                                   lv.supersample, lv.rung, lv.rungs, lv.mesh_proxy)
        return cls(m.sequence, m.time_step, m.width, m.height, FORMATS.get(m.format, str(m.format)), m.data,
                   m.render_ms, m.encode_ms, m.interactive, m.quality, m.params_generation, m.update_id,
                   level=level, update_ids=tuple(m.update_ids))

    def image(self) -> np.ndarray:
        """Decoded pixels: uint8 (h, w, 4) for rgba8/png, (h, w, 3) for jpeg and h264, float32
        (h, w, 4) for exr."""
        if self.pixels is not None:
            return self.pixels
        if self.format == "h264":
            raise ValueError("an h264 frame decodes only in its stream, in order (AsyncClient.stream does)")
        from cube3.frame_codec import decode

        return decode(self.data, self.format, self.width, self.height)

    def save(self, path) -> None:
        """Write the frame as an image file (the format follows the extension), through OIIO."""
        from cube3.image_io import write_image

        img = self.image()
        if img.dtype == np.uint8:
            img = img.astype(np.float32) / 255.0
        if img.shape[2] == 3:
            img = np.concatenate([img, np.ones_like(img[..., :1])], axis=2)
        write_image(path, img)
