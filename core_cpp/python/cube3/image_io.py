"""Pictures out: frames through OpenImageIO (PNG/EXR/TIFF/JPEG, numbered sequences) and
movies (MP4 through the ffmpeg in the imageio-ffmpeg wheel, animated GIF) through imageio.

Frames are (h, w, 4) float32 premultiplied RGBA; 8-bit outputs are composited over black,
EXR keeps the float premultiplied RGBA as it is."""
from __future__ import annotations

import os
import re
import subprocess
from collections.abc import Generator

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


# ---------------------------------------------------------------------------------------------
# Sequences and movies

MOVIE_EXTS = (".mp4", ".gif", ".webm", ".mkv", ".avi", ".mov")


def is_movie(path) -> bool:
    return os.fspath(path).lower().endswith(MOVIE_EXTS)


def is_sequence_pattern(path) -> bool:
    """'frames/f_%04d.png' or 'frames/f_####.png': one file per frame."""
    return bool(re.search(r"%0?\d*d", os.fspath(path))) or "#" in os.path.basename(os.fspath(path))


def sequence_path(pattern, index: int) -> str:
    """The file of frame `index` of a pattern: %04d (printf) or #### (one # per digit)."""
    pattern = os.fspath(pattern)
    if re.search(r"%0?\d*d", pattern):
        return pattern % index
    return re.sub(r"#+", lambda m: f"{index:0{len(m.group(0))}d}", pattern)


def write_sequence(pattern, frames, start: int = 0) -> list[str]:
    """Write each frame to pattern % (start + k) (PNG/EXR/TIFF by extension); return the paths."""
    paths = []
    for k, frame in enumerate(frames):
        path = sequence_path(pattern, start + k)
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        write_image(path, frame)
        paths.append(path)
    if not paths:
        raise ValueError(f"{os.fspath(pattern)}: no frames to write")
    return paths


class MovieWriter:
    """An MP4 (H.264 through the ffmpeg binary that the imageio-ffmpeg wheel ships) or an animated
    GIF (Pillow), frame by frame:

    with MovieWriter("orbit.mp4", fps=24) as mw:
        mw.append(frame)          # (h, w, 4) float premultiplied RGBA, composited over black
    """

    def __init__(self, path, fps: float = 24.0, quality: int = 8):
        self.path = os.fspath(path)
        self.ext = os.path.splitext(self.path)[1].lower()
        if self.ext not in MOVIE_EXTS:
            raise ValueError(f"{self.path}: not a movie file ({', '.join(MOVIE_EXTS)})")
        if not fps > 0:
            raise ValueError(f"fps = {fps} must be positive")
        os.makedirs(os.path.dirname(self.path) or ".", exist_ok=True)
        self.fps, self.quality = float(fps), int(quality)
        self.count = 0
        self.size: tuple[int, ...] | None = None
        self._gif: list = []
        self._ffmpeg: Generator[None, bytes | None, None] | None = None  # imageio_ffmpeg.write_frames

    def append(self, frame: np.ndarray) -> None:
        rgb = np.ascontiguousarray(to_rgba8(frame)[..., :3])
        if self.size is None:
            self.size = rgb.shape[:2]
            if self.ext != ".gif":
                import imageio_ffmpeg

                # yuv420p needs even sides: macro_block_size=2 pads an odd side by one pixel.
                self._ffmpeg = imageio_ffmpeg.write_frames(
                    self.path, (rgb.shape[1], rgb.shape[0]), fps=self.fps, quality=self.quality,
                    codec="libx264" if self.ext in (".mp4", ".mkv", ".mov", ".avi") else None,
                    pix_fmt_out="yuv420p", macro_block_size=2, ffmpeg_log_level="error")
                self._ffmpeg.send(None)
        elif rgb.shape[:2] != self.size:
            raise ValueError(f"{self.path}: frame {self.count} is {rgb.shape[1]}x{rgb.shape[0]}; "
                             f"the movie is {self.size[1]}x{self.size[0]}")
        if self._ffmpeg is not None:
            self._ffmpeg.send(rgb.tobytes())
        else:
            self._gif.append(rgb)
        self.count += 1

    def close(self) -> None:
        if self._ffmpeg is not None:
            self._ffmpeg.close()
            self._ffmpeg = None
        elif self._gif:
            from PIL import Image

            imgs = [Image.fromarray(f) for f in self._gif]
            imgs[0].save(self.path, save_all=True, append_images=imgs[1:], loop=0,
                         duration=max(10, round(1000.0 / self.fps)))
            self._gif = []
        if self.count == 0:
            raise ValueError(f"{self.path}: no frames were written")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.close()
        elif self._ffmpeg is not None:
            self._ffmpeg.close()
        return False


def write_movie(path, frames, fps: float = 24.0) -> int:
    """Write frames to an MP4/GIF; returns the frame count."""
    with MovieWriter(path, fps) as mw:
        for f in frames:
            mw.append(f)
    return mw.count


def read_movie(path) -> list[np.ndarray]:
    """Every frame of a movie as (h, w, 3) uint8 (ffmpeg from imageio-ffmpeg; GIF via Pillow)."""
    path = os.fspath(path)
    try:
        if path.lower().endswith(".gif"):
            from PIL import Image, ImageSequence

            with Image.open(path) as im:
                return [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)]
        import imageio_ffmpeg

        r = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-hide_banner", "-i", path,
                            "-f", "rawvideo", "-pix_fmt", "rgb24", "-"], capture_output=True, timeout=300)
        m = re.search(rb"Video: .*?, (\d+)x(\d+)", r.stderr)
        if r.returncode != 0 or m is None:
            raise RuntimeError(r.stderr.decode(errors="replace").strip().splitlines()[-1:] or "ffmpeg failed")
        w, h = int(m.group(1)), int(m.group(2))
        return list(np.frombuffer(r.stdout, np.uint8).reshape(-1, h, w, 3))
    except (OSError, RuntimeError, ValueError, subprocess.SubprocessError) as exc:
        raise ValueError(f"{path}: cannot be read as a movie ({exc})") from exc


def over_background(frame: np.ndarray, rgb) -> np.ndarray:
    """Premultiplied RGBA composited over an opaque colour (r, g, b) in [0, 1]: alpha becomes 1."""
    out = np.array(frame, dtype=np.float32, copy=True)
    out[..., :3] += (1.0 - out[..., 3:4]) * np.asarray(rgb, dtype=np.float32)
    out[..., 3] = 1.0
    return out


def parse_color(text: str) -> tuple[float, float, float]:
    """'black', 'white', 'grey', '#1a1a20', '0.1,0.1,0.12' or '26,26,32' -> (r, g, b) in [0, 1]."""
    names = {"black": (0.0, 0.0, 0.0), "white": (1.0, 1.0, 1.0), "grey": (0.5, 0.5, 0.5), "gray": (0.5, 0.5, 0.5),
             "slate": (0.1, 0.1, 0.12)}
    t = text.strip().lower()
    if t in names:
        return names[t]
    try:
        if t.startswith("#") and len(t) == 7:
            r, g, b = (int(t[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
            return (r, g, b)
        v = [float(p) for p in t.split(",")]
    except ValueError:
        v = []
    if len(v) != 3 or min(v) < 0 or max(v) > 255:
        raise ValueError(f"colour {text!r} must be a name ({', '.join(names)}), #rrggbb, or r,g,b")
    scale = 255.0 if max(v) > 1 else 1.0
    return (v[0] / scale, v[1] / scale, v[2] / scale)
