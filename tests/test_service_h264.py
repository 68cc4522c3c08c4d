"""StreamFrames with the h264 encoding: every frame one access unit that decodes in order, key
frames on still frames and on every size change, a still close to the PNG still of the same view,
bytes any H.264 decoder takes; unary Render refuses it. A real server on a localhost port."""
import asyncio
import os
import subprocess
import sys

import grpc
import numpy as np
import pytest

import cube3
from cube3.h264 import H264Encoder, is_key_frame, nal_types
from cube3.image_io import read_image
from cube3_client import AsyncClient
from cube3_wire.decode import dataset_bounds

BOUNDS = (0, 63, 0, 63, 0, 63)
IDR, SLICE, SPS, PPS = 5, 1, 7, 8


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(255.0 ** 2 / mse)


async def orbit(s, cam, updates: int, start: int = 0):
    """Frames of a continuous orbit (the next update as soon as a frame arrives), then every
    frame up to the still frame of the last view."""
    frames = []
    for k in range(1, updates + 1):
        gen = await s.set_camera(cam.orbit(azimuth=7 * (start + k)))
        frames.append(await s.__anext__())
    async for f in s:
        frames.append(f)
        if not f.interactive and f.params_generation == gen:
            break
    return frames


def check_key_frames(frames) -> None:
    """Key frames wherever the rule needs one; P frames may come only after a frame of the same size."""
    prev = None
    for f in frames:
        types = nal_types(f.data)
        needs_key = prev is None or not f.interactive or (f.width, f.height, f.quality) != (
            prev.width, prev.height, prev.quality)
        if needs_key:
            assert is_key_frame(f.data) and types[:3] == [SPS, PPS, IDR], (f.sequence, f.interactive, types)
        else:  # the same size: a P frame, or a key frame after a frame the server dropped
            assert set(types) <= {SPS, PPS, IDR, SLICE}, types
        prev = f


def test_an_h264_stream_decodes_in_order_with_key_frames_on_stills_and_size_changes(server):
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(dataset_bounds(await c.get_dataset("head")), azimuth=20, elevation=10)
            # 97 x 81: odd sides (coded as 98 x 82, cropped); interactive frames 48 x 40.
            async with c.stream("head", cam, 97, 81, encoding="h264", quality=90, target_fps=0,
                                interaction={"scale": 0.5, "quality": 50, "still_ms": 400}) as s:
                first = await s.__anext__()
                frames = [first, *await orbit(s, cam, 8)]
                # A new display size (a params update): the stream restarts at a key frame of that size.
                gen = await s.set_params(cam, 64, 48, encoding="h264", quality=90)
                async for f in s:
                    frames.append(f)
                    if not f.interactive and f.params_generation == gen:
                        break
                frames += await orbit(s, cam, 5, start=8)
        assert all(f.format == "h264" for f in frames)
        check_key_frames(frames)
        inter = [f for f in frames if f.interactive]
        assert {(f.width, f.height) for f in inter} == {(48, 40), (32, 24)}, {(f.width, f.height) for f in inter}
        assert any(not is_key_frame(f.data) for f in inter), "no P frame while steering"
        stills = [f for f in frames if not f.interactive]
        assert {(f.width, f.height) for f in stills} == {(97, 81), (64, 48)}
        assert all(f.quality == 90 and f.level.quality == 90 for f in stills)
        assert all(f.quality == 50 for f in inter)
        for f in frames:  # decoded on arrival by the stream's decoder, cropped to the frame's size
            img = f.image()
            assert img.shape == (f.height, f.width, 3) and img.dtype == np.uint8
        assert stills[0].image().max() > 50, "the head is visible"
        # P frames are smaller than the key frames of their size.
        p_bytes = [len(f.data) for f in inter if not is_key_frame(f.data) and f.width == 48]
        k_bytes = [len(f.data) for f in inter if is_key_frame(f.data) and f.width == 48]
        assert p_bytes and k_bytes and max(p_bytes) < min(k_bytes), (p_bytes, k_bytes)

    asyncio.run(main())


def test_the_h264_still_is_close_to_the_png_still_of_the_same_view(server):
    """Measured: 45.0 dB for the head at 256^2, quality 90 (qp 18), 4:2:0 BT.601 limited range
    (a JPEG of quality 90 of the same frame: 44.6 dB)."""
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(dataset_bounds(await c.get_dataset("head")), azimuth=30, elevation=20)
            look = dict(mode="composite", transfer_function="mr-brain", quality=90)
            async with c.stream("head", cam, 256, 256, encoding="h264", target_fps=30,
                                interaction={"still_ms": 100}, **look) as s:
                frames = await orbit(s, cam, 6)
            still = frames[-1]
            assert still.level.stage == 2 and is_key_frame(still.data)
            last = cam.orbit(azimuth=7 * 6)
            png = await c.render("head", last, 256, 256, encoding="png", **look)
            # OIIO reads a PNG with its alpha associated: the colour is over black, as h264's.
            return still.image(), png.image()[..., :3]

    h264, ref = asyncio.run(main())
    assert h264.shape == ref.shape == (256, 256, 3)
    assert ref.max() > 50
    assert psnr(h264, ref) >= 40.0


def test_render_refuses_h264_naming_the_option(server):
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS)
            with pytest.raises(grpc.RpcError) as err:
                await c.render("shell", cam, 32, 32, encoding="h264")
            return err.value

    err = asyncio.run(main())
    assert err.code() == grpc.StatusCode.INVALID_ARGUMENT
    msg = err.details()
    assert "params.encoding.format = FORMAT_H264" in msg and "StreamFrames only" in msg
    assert "Render takes rgba8, png, jpeg, exr_float, exr_half" in msg


def ffmpeg_exe() -> str | None:
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None


def other_decoder(exe: str) -> str | None:
    """An H.264 decoder of the ffmpeg binary that is not FFmpeg's own: OpenH264 (Cisco's)."""
    out = subprocess.run([exe, "-hide_banner", "-decoders"], capture_output=True, text=True, check=True).stdout
    return "libopenh264" if " libopenh264 " in out else None


def decode_with_ffmpeg(exe: str, decoder: str, data: bytes, width: int, height: int, n: int) -> np.ndarray:
    """Annex-B bytes of one size -> (n, coded height, coded width) luma planes, by the ffmpeg binary."""
    cw, ch = width + width % 2, height + height % 2
    proc = subprocess.run([exe, "-hide_banner", "-loglevel", "error", "-c:v", decoder, "-f", "h264", "-i", "pipe:0",
                           "-f", "rawvideo", "-pix_fmt", "gray", "pipe:1"], input=data, capture_output=True, check=True)
    planes = np.frombuffer(proc.stdout, np.uint8)
    assert planes.size == n * cw * ch, (planes.size, n, cw, ch, proc.stderr[-400:])
    return planes.reshape(n, ch, cw)


def test_another_h264_decoder_decodes_the_stream_bit_exactly(server):
    """The frames' bytes are standard H.264: OpenH264 (inside the ffmpeg binary of imageio-ffmpeg)
    decodes each run of one size to the same luma as FFmpeg's decoder (H.264 decoding is exact)."""
    exe = ffmpeg_exe()
    decoder = other_decoder(exe) if exe else None
    if decoder is None:
        pytest.skip("no ffmpeg binary with the OpenH264 decoder (imageio-ffmpeg)")
    import av

    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(dataset_bounds(await c.get_dataset("head")), elevation=15)
            async with c.stream("head", cam, 96, 81, encoding="h264", target_fps=0,
                                interaction={"scale": 0.5, "still_ms": 300}) as s:
                return [await s.__anext__(), *await orbit(s, cam, 6)]

    frames = asyncio.run(main())
    runs: list[list] = []
    for f in frames:
        if not runs or (f.width, f.height) != (runs[-1][0].width, runs[-1][0].height):
            runs.append([])
        runs[-1].append(f)
    assert len(runs) >= 3 and any(len(r) > 1 for r in runs)  # still, steering frames, still
    for run in runs:
        data = b"".join(f.data for f in run)
        theirs = decode_with_ffmpeg(exe, decoder, data, run[0].width, run[0].height, len(run))
        ours = av.CodecContext.create("h264", "r")
        for f, plane in zip(run, theirs, strict=True):
            (pic,) = ours.decode(av.Packet(f.data))
            assert np.array_equal(pic.to_ndarray(format="gray"), plane), f.sequence


def test_a_frame_not_sent_after_its_encode_makes_the_next_one_a_key_frame():
    """The stream's rule for a refinement cancelled while it encoded: the next frame must not
    refer to a frame the client never got; one cancelled before its encode costs nothing."""
    enc = H264Encoder()
    img = np.zeros((32, 32, 4), np.float32)
    img[8:24, 8:24] = 0.8

    def send(data):
        enc.sent(data)
        return data

    assert is_key_frame(send(enc.encode(img, 60)))
    assert not is_key_frame(send(enc.encode(img, 60)))
    assert enc.encode(img, 60, skip=lambda: True) is None  # cancelled before: nothing encoded
    assert not is_key_frame(send(enc.encode(img, 60)))
    enc.encode(img, 60)  # never sent
    assert is_key_frame(send(enc.encode(img, 60)))
    assert not is_key_frame(send(enc.encode(img, 60)))
    assert is_key_frame(send(enc.encode(img, 60, key=True)))
    assert is_key_frame(send(enc.encode(img[:16, :16], 60)))  # a new size
    assert is_key_frame(send(enc.encode(img, 60)))            # back: its kept context starts at an IDR
    assert enc.opened == 2


def test_cube3_view_streams_h264_and_prints_bytes_per_level(server, tmp_path):
    out = subprocess.run([sys.executable, "-m", "cube3_app.cli", "view", "--server", server.address, "--dataset",
                          "head", "--orbit", "12", "--frames", "12", "--size", "96x96", "--encoding", "h264",
                          "--target-fps", "30", "--output", str(tmp_path)], capture_output=True, text=True,
                         timeout=120, env={**os.environ})
    assert out.returncode == 0, out.stderr
    assert " h264 " in out.stdout and "per level (target 30 frames/s)" in out.stdout
    assert "kB" in out.stdout.split("per level", 1)[1]
    saved = sorted(tmp_path.glob("frame_*.png"))
    assert len(saved) == 12
    img = read_image(saved[0])  # the decoded picture of the first frame (full size), saved
    assert img.shape[:2] == (96, 96) and img[..., :3].max() > 0.2
