"""StreamFrames with a target frame rate: levels chosen by the server, progressive refinement
when the view stops, cancellation by a new update, merged updates, the fast PNG encoder.
A real server on a localhost port; nothing here asserts on wall-clock time."""
import asyncio

import numpy as np
import pytest

import cube3
from cube3_client import AsyncClient

BOUNDS = (0, 63, 0, 63, 0, 63)
INTERACTIVE, FULL, SUPERSAMPLED = 1, 2, 3
TF = "ramp"


async def until(s, pred, limit=400):
    """Frames of stream s up to and including the first one satisfying pred."""
    frames = []
    async for f in s:
        frames.append(f)
        if pred(f) or len(frames) >= limit:
            break
    return frames


def test_the_server_lowers_the_level_of_an_expensive_view_and_every_frame_says_its_level(server):
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS, elevation=10)
            # 100 samples per voxel: even the floor (128^2 at 8x the sample distance, ~22M samples)
            # is far above the 3.5 ms budget of 240 fps, so the controller must walk all the way down.
            async with c.stream("shell", cam, 512, 512, encoding="jpeg", quality=90, transfer_function=TF,
                                sample_distance=0.01, target_fps=240,
                                interaction={"min_width": 128, "still_ms": 10_000}) as s:
                await s.__anext__()
                frames = []
                for k in range(1, 25):
                    gen = await s.set_camera(cam.orbit(azimuth=3 * k))
                    frames += await until(s, lambda f, g=gen: f.params_generation >= g)
                assert all(f.level is not None for f in frames)
                inter = [f for f in frames if f.interactive]
                assert inter and all(f.level.stage == INTERACTIVE and f.level.rungs > 1 for f in inter)
                assert all(f.format == "jpeg" for f in inter)
                first, last = inter[0], inter[-1]
                assert last.level.rung > first.level.rung, [f.level.rung for f in inter]
                assert last.width < first.width and all(f.width >= 128 for f in inter)
                assert last.width == 128 and last.level.sample_distance_scale > 1
                assert all(abs(f.level.image_scale - f.width / 512) < 1e-9 for f in inter)

    asyncio.run(main())


def test_after_the_last_update_refinements_ascend_to_a_full_frame_equal_to_render(server):
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS, elevation=10)
            params = dict(encoding="png", transfer_function=TF, mode="composite")
            async with c.stream("shell", cam, 96, 80, interaction={"still_ms": 50}, **params) as s:
                await s.__anext__()
                for k in range(1, 4):
                    gen = await s.set_camera(cam.orbit(azimuth=10 * k))
                frames = await until(s, lambda f: f.params_generation == gen and f.level.stage == FULL)
                last_view = [f for f in frames if f.params_generation == gen]
                stages = [f.level.stage for f in last_view]
                assert stages == sorted(stages) and stages[-1] == FULL, stages
                assert all(f.format == "jpeg" for f in last_view if f.interactive)
                full = last_view[-1]
                assert (full.width, full.height, full.format, full.level.image_scale) == (96, 80, "png", 1.0)
                ref = await c.render("shell", cam.orbit(azimuth=30), 96, 80, **params)
                np.testing.assert_array_equal(full.image(), ref.image())

            async with c.stream("shell", cam, 64, 64, interaction={"still_ms": 20, "still_supersample": 2},
                                **params) as s:
                first = await until(s, lambda f: f.level.stage == SUPERSAMPLED)
                assert [f.level.stage for f in first] == [FULL, SUPERSAMPLED]
                sup = first[-1]
                assert (sup.width, sup.height, sup.level.supersample) == (64, 64, 2)
                ref = (await c.render("shell", cam, 64, 64, **params)).image().astype(float)
                diff = np.abs(sup.image().astype(float) - ref)
                assert 0 < diff.mean() < 4  # the same picture, antialiased

    asyncio.run(main())


def test_an_update_cancels_the_refinement_in_flight(server):
    """The supersampled still (16 rays per pixel, 20 samples per voxel) is still rendering when
    the update sent on the full frame's arrival lands: it is never sent, and the next frame
    answers the update."""
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS, elevation=10)
            async with c.stream("shell", cam, 128, 128, encoding="jpeg", transfer_function=TF, sample_distance=0.05,
                                interaction={"still_ms": 20, "still_supersample": 4}) as s:
                f = await s.__anext__()
                assert f.level.stage == FULL
                gen = await s.set_camera(cam.orbit(azimuth=20))
                frames = await until(s, lambda f: f.params_generation == gen and f.level.stage == FULL)
                assert all(f.params_generation == gen for f in frames), [(f.params_generation, f.level.stage)
                                                                          for f in frames]
                assert frames[0].update_ids == (gen,)
                stages = [f.level.stage for f in frames]
                assert stages == sorted(stages) and stages[0] == INTERACTIVE, stages

    asyncio.run(main())


def test_updates_during_a_frame_are_merged_and_listed(server):
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS, elevation=10)
            params = dict(encoding="png", transfer_function=TF)
            async with c.stream("shell", cam, 256, 256, sample_distance=0.05, interaction={"still_ms": 30},
                                **params) as s:
                # Sent while the first (slow) frame renders: a parameter change, then cameras.
                ids = [await s.set_params(cam.orbit(azimuth=5), 128, 128, mode="mip", **params)]
                for k in range(2, 6):
                    ids.append(await s.set_camera(cam.orbit(azimuth=5 * k)))
                frames = await until(s, lambda f: f.params_generation == ids[-1] and f.level.stage == FULL)
                listed = [u for f in frames for u in f.update_ids]
                assert listed == ids, [(f.params_generation, f.update_ids) for f in frames]
                assert any(len(f.update_ids) > 1 for f in frames), "no frame merged updates"
                assert all(f.update_id == max(f.update_ids) for f in frames if f.update_ids)
                full = frames[-1]
                ref = await c.render("shell", cam.orbit(azimuth=25), 128, 128, mode="mip", **params)
                np.testing.assert_array_equal(full.image(), ref.image())  # the newest camera, the mode kept

    asyncio.run(main())


def test_bad_stream_targets_are_refused(server):
    import grpc

    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS)
            for kw, words in (({"target_fps": -1}, "start.target_fps = -1"),
                              ({"interaction": {"min_width": 99}}, "min_width = 99"),
                              ({"interaction": {"still_supersample": 9}}, "still_supersample = 9")):
                with pytest.raises(grpc.RpcError) as err:
                    async for _ in c.stream("shell", cam, 64, 64, **kw):
                        pass
                assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT and words in err.value.details()

    asyncio.run(main())


def straight_rgba8(frame: np.ndarray) -> np.ndarray:
    """The reference of the PNG encoder's conversion, in numpy: float32 premultiplied RGBA ->
    uint8 straight alpha, round half up, transparent pixels black."""
    f = np.asarray(frame, np.float32)
    a = np.clip(f[..., 3], 0.0, 1.0)
    inv = np.zeros(a.shape, np.float32)
    np.divide(np.float32(255.0), a, out=inv, where=a > 0)
    out = np.clip(f * inv[..., None], 0.0, 255.0)
    out[..., 3] = a * np.float32(255.0)
    return (out + np.float32(0.5)).astype(np.uint8)


@pytest.mark.parametrize("seed", [7, None])
def test_the_fast_png_encoder_round_trips_exactly(seed):
    """The PNG holds straight alpha, exactly the numpy reference's bytes (read by an independent
    decoder, Pillow), and OIIO's reader gives the premultiplied frame back; seed None is a
    fresh random frame on every run."""
    import io

    from PIL import Image

    from cube3.frame_codec import decode, encode, encode_png
    from cube3.image_io import to_rgba8

    rng = np.random.default_rng(seed)
    h, w = int(rng.integers(1, 300)), int(rng.integers(1, 300))
    img = rng.random((h, w, 4)).astype(np.float32)
    img[..., :3] *= img[..., 3:]  # premultiplied
    img[h // 3: h // 2] = 0  # transparent rows
    img[h // 2, :, 3] = 1.0  # opaque ones
    data = encode(img, "png")
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    stored = np.asarray(Image.open(io.BytesIO(data)).convert("RGBA"))
    np.testing.assert_array_equal(stored, straight_rgba8(img))
    np.testing.assert_array_equal(straight_rgba8(img)[h // 2], to_rgba8(img)[h // 2])
    back = decode(data, "png", w, h).astype(int)
    assert np.abs(back - to_rgba8(img)).max() <= 1
    rgba = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(encode_png(rgba))).convert("RGBA")), rgba)


def test_the_png_encoder_names_a_wrong_shape_or_dtype():
    from cube3.frame_codec import encode, encode_png

    with pytest.raises(ValueError, match=r"\(h, w, 4\) array of premultiplied float RGBA, not shape \(4, 4, 3\)"):
        encode(np.zeros((4, 4, 3), np.float32), "png")
    with pytest.raises(ValueError, match="uint8 array, not float32"):
        encode_png(np.zeros((4, 4, 4), np.float32))
    with pytest.raises(ValueError, match="positive width and height"):
        encode(np.zeros((0, 4, 4), np.float32), "png")
