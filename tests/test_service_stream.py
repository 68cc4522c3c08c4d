"""StreamFrames: reduced frames while the view changes, then a full-quality one; latest wins."""
import asyncio

import grpc
import pytest

import cube3
from cube3_client import AsyncClient

BOUNDS = (0, 63, 0, 63, 0, 63)


def test_interactive_frames_then_a_full_quality_frame(server):
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS, elevation=10)
            async with c.stream("shell", cam, 64, 48, encoding="jpeg", quality=90, transfer_function="ramp",
                                target_fps=0, interaction={"scale": 0.5, "quality": 40, "still_ms": 300}) as s:
                first = await s.__anext__()
                assert (first.width, first.height, first.interactive, first.quality) == (64, 48, False, 90)
                for k in range(1, 6):
                    await s.set_camera(cam.orbit(azimuth=10 * k))
                frames = []
                async for f in s:
                    frames.append(f)
                    if not f.interactive and f.params_generation == s.generation:
                        break
                inter = [f for f in frames if f.interactive]
                assert inter, "no reduced frame while the view changed"
                assert all((f.width, f.height, f.quality) == (32, 24, 40) for f in inter)
                last = frames[-1]
                assert (last.width, last.height, last.quality, last.interactive) == (64, 48, 90, False)
                gens = [f.params_generation for f in frames]
                assert gens == sorted(gens), gens
                assert [f.sequence for f in [first] + frames] == list(range(1, len(frames) + 2))
                assert all(f.time_step == -1 for f in frames)  # a static volume

    asyncio.run(main())


def test_a_bad_stream_update_is_refused_and_the_stream_goes_on(server):
    """A bad update is answered by an UpdateRefused naming the field; the stream keeps the state
    before it and answers the next update; only a stream that cannot go on ends with a status."""
    from cube3_wire.encode import camera_message
    from cube3_wire.v1 import render_pb2 as pb

    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS)
            s = c.stream("shell", cam, 16, 16)
            await s.start()
            await s.__anext__()
            await s.seek(3)  # 'shell' is not a time series
            nan = camera_message(cam)
            nan.position[1] = float("nan")
            await s._send(pb.StreamRequest(camera=nan))  # what a client without checks may send
            good = await s.set_camera(cam.orbit(azimuth=40))
            async for f in s:
                if f.params_generation == good and not f.interactive:
                    break
            assert f.update_id == good and f.width == 16
            assert [(r.update_id, r.generation, r.code) for r in s.refused] == [
                (1, 1, grpc.StatusCode.INVALID_ARGUMENT.value[0]), (2, 2, grpc.StatusCode.INVALID_ARGUMENT.value[0])]
            assert "not a recorded time series" in s.refused[0].message
            assert "camera.position" in s.refused[1].message and "not finite" in s.refused[1].message
            await s.close()
            with pytest.raises(grpc.RpcError) as err:
                async for _ in c.stream("no-such", cam, 16, 16):
                    pass
            assert err.value.code() == grpc.StatusCode.NOT_FOUND

    asyncio.run(main())


def test_no_repeated_still_frame_when_reducing_changes_nothing(server):
    """scale 1 and the same JPEG quality: each camera update gets exactly one full frame."""
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS)
            async with c.stream("shell", cam, 32, 32, encoding="jpeg", quality=80, target_fps=0,
                                interaction={"scale": 1.0, "quality": 80, "still_ms": 50}) as s:
                await s.__anext__()
                for k in range(3):
                    gen = await s.set_camera(cam.orbit(azimuth=5 * (k + 1)))
                    f = await s.__anext__()
                    while f.params_generation < gen:
                        f = await s.__anext__()
                    assert not f.interactive and f.params_generation == gen
                await asyncio.sleep(0.3)  # a still frame would come now; none may
                await s.set_camera(cam)
                f = await s.__anext__()
                assert f.params_generation == 4, "an extra still frame was sent"

    asyncio.run(main())


def test_updates_during_still_frames_are_answered_by_steering_frames(server):
    """The still frame follows a pause; an update that lands while it renders (it may also
    land before or after: the checks hold either way) is answered by a reduced frame, frames
    never go back to an older update, and sequence numbers stay consecutive."""
    async def main():
        async with AsyncClient(server.address) as c:
            cam = cube3.Camera.framing(BOUNDS, elevation=10)
            async with c.stream("shell", cam, 384, 384, encoding="jpeg", quality=90, transfer_function="ramp",
                                sample_distance=0.25,  # a slow still frame, so updates tend to land in it
                                target_fps=0, interaction={"scale": 0.25, "quality": 40, "still_ms": 100}) as s:
                frames = [await s.__anext__()]
                for k in range(1, 9):
                    gen = await s.set_camera(cam.orbit(azimuth=7 * k))
                    while True:
                        f = await s.__anext__()
                        frames.append(f)
                        if f.params_generation >= gen:
                            break
                    assert f.interactive and (f.width, f.height) == (96, 96), (k, f.interactive, f.width)
                    await asyncio.sleep(0.11 + 0.01 * k)  # past still_ms: the still frame starts
                gens = [f.params_generation for f in frames]
                assert gens == sorted(gens), gens
                assert [f.sequence for f in frames] == list(range(1, len(frames) + 1))
                stills = [f for f in frames[1:] if not f.interactive]
                assert all((f.width, f.height, f.quality) == (384, 384, 90) for f in stills)

    asyncio.run(main())
