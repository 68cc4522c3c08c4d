"""H.264 frames for StreamFrames: one stream's stateful encoder (libx264 through PyAV) and decoder.

The wire form (Format FORMAT_H264 in proto/cube3/v1/render.proto says the same for other
languages): each frame's bytes are one H.264 access unit in Annex-B byte-stream form (start code
00 00 00 01 before every NAL unit), 8-bit 4:2:0, no B-frames, one picture per access unit, so a
decoder fed the access units in order gives one picture for each, at once. Every key frame is an
IDR picture preceded by its SPS and PPS, so decoding can start at any key frame. Key frames come
on the first frame, on every refinement (a still frame) and whenever the coded size or the
quality changes (the stream starts again at an IDR with that size's SPS: the encoder keeps a
libx264 context per size and quality, KEPT_CONTEXTS of them); steering frames of one size and
quality are P frames, each referring to the frame before.

Pixels: the premultiplied RGBA frame composited over black (as JPEG frames are), BT.601
limited-range Y'CbCr (signalled in the SPS's VUI: BT.709/sRGB primaries, sRGB transfer, BT.601
matrix, limited range). 4:2:0 needs an even width and height: an odd side is padded by
repeating the last column or row, and the decoder crops the picture to the frame's width and
height (H.264's own cropping counts 2 pixels at a time in 4:2:0, so it cannot say 1).
"""
from __future__ import annotations

import collections
import fractions
import threading
from collections.abc import Callable

import numpy as np

from cube3.image_io import to_rgba8

# libx264 settings: the fastest preset (CAVLC, no B-frames: the stream is Constrained Baseline,
# which every H.264 decoder takes), no look-ahead or frame threads (zerolatency: each frame in
# gives its access unit out), one thread (the render workers share the cores).
PRESET = "ultrafast"
THREADS = 1
KEPT_CONTEXTS = 4  # libx264 contexts one stream keeps open (sizes and qualities it may return to)
VUI = "colorprim=bt709:transfer=iec61966-2-1:colormatrix=smpte170m:range=tv"


def qp(quality: int) -> int:
    """The x264 quantiser of P frames for an Encoding.quality of 1..100 (lower: better; key frames
    get x264's I offset, ~3 lower): quality 90 (the default) -> 18, 85 -> 20, 50 -> 30, 1 -> 45.
    A constant quantiser, not a constant rate factor: a CRF's quality depends on the frames
    before, and a still frame must look the same whatever the steering before it was (with
    CRF 20 a still's key frame came out at 12 instead of 24 kB, 38.7 dB, after steering)."""
    q = min(max(int(quality), 1), 100)
    return round(45 - 0.3 * q)


def padded(rgba: np.ndarray) -> np.ndarray:
    """(h, w, c) pixels with the last row and column repeated to an even height and width."""
    h, w = rgba.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return rgba
    return np.pad(rgba, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


class H264Encoder:
    """One stream's encoder: frames in order, one access unit out for each.

    A P frame refers to the frame encoded before it, so that one must have reached the
    client: the stream calls `sent(data)` with each access unit it sends, and a frame whose
    predecessor was not sent (a refinement cancelled by an update while it encoded) is a key
    frame. Safe to call from several threads (one at a time encodes); `encode(..., skip=f)`
    checks f() under the lock and encodes nothing when it is true (a cancelled frame: then
    nothing is owed). sent() takes no lock (the event loop calls it and must not wait for an
    encode): it stores a reference, which the next encode compares with its last output."""

    def __init__(self, preset: str = PRESET, threads: int = THREADS):
        self.preset = preset
        self.threads = threads
        self._lock = threading.Lock()
        # (coded width, height, qp) -> [libx264 context, next pts], the newest last; the one
        # in use is `_config`. A context is kept for a return to its size and quality (opening
        # one costs ~6-8 ms, more than a P frame): it then starts again at an IDR.
        self._contexts: collections.OrderedDict[tuple[int, int, int], list] = collections.OrderedDict()
        self._config: tuple[int, int, int] | None = None  # (coded width, height, qp)
        self._last: bytes | None = None  # the last access unit encoded
        self._sent: bytes | None = None  # the last one the stream sent (sent())
        self.opened = 0  # libx264 contexts opened

    def _context(self, config: tuple[int, int, int]) -> list:
        entry = self._contexts.pop(config, None) or [self._open(*config), 0]
        self._contexts[config] = entry
        while len(self._contexts) > KEPT_CONTEXTS:
            self._contexts.popitem(last=False)
        return entry

    def _open(self, width: int, height: int, quantiser: int):
        import av

        ctx = av.CodecContext.create("libx264", "w")
        ctx.width, ctx.height, ctx.pix_fmt = width, height, "yuv420p"
        ctx.time_base = fractions.Fraction(1, 30)
        ctx.thread_count = self.threads
        ctx.max_b_frames = 0
        ctx.gop_size = 1 << 30  # no periodic IDR (x264's 250): key frames come when needed (above)
        ctx.options = {"preset": self.preset, "tune": "zerolatency", "qp": str(quantiser),
                       "forced-idr": "1", "x264-params": VUI}
        ctx.open()
        self.opened += 1
        return ctx

    def encode(self, frame: np.ndarray, quality: int, key: bool = False,
               skip: Callable[[], bool] | None = None) -> bytes | None:
        """An (h, w, 4) float32 premultiplied frame -> one Annex-B access unit (an IDR key frame
        when `key`, on a new size or quality, and after a frame that was not sent); None when skip()
        is true."""
        import av
        from av.video.frame import PictureType

        rgba = padded(to_rgba8(frame))
        h, w = rgba.shape[:2]
        quantiser = qp(quality)
        with self._lock:
            if skip is not None and skip():
                return None
            config = (w, h, quantiser)
            entry = self._context(config)
            if config != self._config:  # a new size or quality: the decoder's reference is another size
                self._config, key = config, True
            vf = av.VideoFrame.from_ndarray(rgba, format="rgba").reformat(
                format="yuv420p", dst_colorspace="ITU601", dst_color_range="MPEG")
            vf.pts = entry[1]
            entry[1] += 1
            if key or self._sent is not self._last:
                vf.pict_type = PictureType.I  # an IDR with forced-idr
            data = without_sei(b"".join(bytes(p) for p in entry[0].encode(vf)))
            if not data:
                raise RuntimeError("libx264 gave no access unit for a frame (zerolatency should give one)")
            self._last = data
            return data

    def sent(self, data: bytes) -> None:
        """The stream sent this access unit (the object encode() returned)."""
        self._sent = data


def nal_units(data: bytes) -> list[bytes]:
    """The NAL units of an Annex-B access unit, each with its start code (3 or 4 bytes)."""
    starts = []
    i = 0
    while (i := data.find(b"\x00\x00\x01", i)) >= 0:
        starts.append(i - 1 if i > 0 and data[i - 1] == 0 else i)
        i += 3
    return [data[a:b] for a, b in zip(starts, [*starts[1:], len(data)], strict=True)]


def without_sei(data: bytes) -> bytes:
    """The access unit less its SEI units (type 6): x264 writes a ~600-byte SEI with its version
    and settings into the first frame of every encoder, which restarts on each size change."""
    if b"\x00\x00\x01\x06" not in data:
        return data
    return b"".join(u for u in nal_units(data) if u[u.index(b"\x01") + 1] & 0x1F != 6)


def is_key_frame(data: bytes) -> bool:
    """Whether an Annex-B access unit holds an IDR picture (NAL unit type 5)."""
    return 5 in nal_types(data)


def nal_types(data: bytes) -> list[int]:
    """The NAL unit types of an Annex-B access unit, in order (7 SPS, 8 PPS, 5 IDR slice, 1 slice)."""
    return [u[u.index(b"\x01") + 1] & 0x1F for u in nal_units(data) if u.index(b"\x01") + 1 < len(u)]


class H264Decoder:
    """One stream's decoder (FFmpeg's h264 through PyAV): access units in the order received."""

    def __init__(self):
        import av

        self._ctx = av.CodecContext.create("h264", "r")
        self._ctx.thread_count = 1  # frame threads would hold pictures back
        self._started = False

    def decode(self, data: bytes, width: int, height: int) -> np.ndarray:
        """One access unit -> its picture, (height, width, 3) uint8 RGB (the padding cropped)."""
        import av

        if not self._started and not is_key_frame(data):
            raise ValueError("an h264 stream must start at a key frame (an IDR access unit)")
        try:
            pictures = self._ctx.decode(av.Packet(data))
        except av.FFmpegError as exc:
            raise ValueError(f"h264 access unit does not decode: {exc}") from None
        if len(pictures) != 1:
            raise ValueError(f"h264 access unit gave {len(pictures)} pictures, expected 1")
        self._started = True
        pic = pictures[0]
        if pic.width < width or pic.height < height or pic.width > width + 1 or pic.height > height + 1:
            raise ValueError(f"h264 picture is {pic.width} x {pic.height}, the frame {width} x {height}")
        rgb = pic.reformat(format="rgb24", src_colorspace="ITU601", src_color_range="MPEG").to_ndarray()
        return np.ascontiguousarray(rgb[:height, :width])
