"""The render pool's order: interactive frames before unary renders and still frames (with
aging, so steering cannot starve them), first come first served within a priority; a
stream's queued job renders the newest view. The pool's clock is a fake: no wall-clock
assertions."""
from __future__ import annotations

import asyncio
import threading

import numpy as np
import pytest

import cube3
from cube3_server import rendering as R
from cube3_wire.types import View


class FakeClock:
    def __init__(self):
        self.t = 1000.0

    def __call__(self):
        return self.t


async def occupy(pool, priority=R.NORMAL):
    """Submits a job that holds the pool's one worker until the returned gate is set; returns
    (gate, the job's future) once the worker is busy with it."""
    gate, started = threading.Event(), threading.Event()
    blocker = pool.submit(priority, lambda: (started.set(), gate.wait()))
    await asyncio.to_thread(started.wait)
    return gate, blocker


def test_priority_pool_runs_interactive_first_then_in_arrival_order():
    async def main():
        pool = R.PriorityPool(1, "test", clock=FakeClock())
        ran = []
        gate, blocker = await occupy(pool)  # the one worker is busy from here on
        jobs = [(R.STILL, "still-1"), (R.NORMAL, "unary-1"), (R.INTERACTIVE, "steer-1"), (R.STILL, "still-2"),
                (R.INTERACTIVE, "steer-2"), (R.NORMAL, "unary-2")]
        futs = [pool.submit(p, ran.append, name) for p, name in jobs]
        gate.set()
        await blocker
        await asyncio.gather(*futs)
        assert ran == ["steer-1", "steer-2", "unary-1", "unary-2", "still-1", "still-2"]
        pool.shutdown()

    asyncio.run(main())


def test_priority_pool_ages_waiting_jobs_past_later_interactive_ones():
    """A unary render waiting longer than its slack goes before steering frames that came
    after its deadline; a still frame likewise after its (longer) slack."""
    async def main():
        clock = FakeClock()
        pool = R.PriorityPool(1, "test", clock=clock)
        ran = []
        gate, blocker = await occupy(pool)
        futs = [pool.submit(R.STILL, ran.append, "still"), pool.submit(R.NORMAL, ran.append, "unary")]
        clock.t += R.SLACK_S[R.NORMAL] / 2
        futs.append(pool.submit(R.INTERACTIVE, ran.append, "steer-early"))   # before unary's deadline
        clock.t += R.SLACK_S[R.NORMAL]
        futs.append(pool.submit(R.INTERACTIVE, ran.append, "steer-late"))    # after unary's deadline
        clock.t += R.SLACK_S[R.STILL]
        futs.append(pool.submit(R.INTERACTIVE, ran.append, "steer-latest"))  # after still's deadline
        assert pool.pending() == [R.INTERACTIVE, R.NORMAL, R.INTERACTIVE, R.STILL, R.INTERACTIVE]
        gate.set()
        await blocker
        await asyncio.gather(*futs)
        assert ran == ["steer-early", "unary", "steer-late", "still", "steer-latest"]
        pool.shutdown()

    asyncio.run(main())


def test_priority_pool_passes_exceptions_and_skips_cancelled_jobs():
    async def main():
        pool = R.PriorityPool(1, "test", clock=FakeClock())
        ran = []
        gate, blocker = await occupy(pool)
        dropped = pool.submit(R.STILL, ran.append, "dropped")
        kept = pool.submit(R.STILL, ran.append, "kept")
        dropped.cancel()
        bad = pool.submit(R.INTERACTIVE, lambda: 1 / 0)
        gate.set()
        await blocker
        await kept
        try:
            await bad
            raise AssertionError("the job's ZeroDivisionError was lost")
        except ZeroDivisionError:
            pass
        assert ran == ["kept"]
        pool.shutdown()
        try:
            pool.submit(R.NORMAL, ran.append, "late")
            raise AssertionError("a closed pool took a job")
        except RuntimeError:
            pass

    asyncio.run(main())


def test_lazy_view_is_read_when_the_worker_takes_the_job():
    """A stream's job asks for its view when it starts, so an update made while it was
    queued is rendered (and reported) instead of the state at submission."""
    async def main():
        renderer = R.Renderer(workers=1)
        data = np.random.default_rng(7).random((16, 16, 16), dtype=np.float32)
        vol = renderer.loader.load_volume(data, scalar_range=(0.0, 1.0))
        cams = [cube3.Camera.framing(vol.bounds, azimuth=a) for a in (0, 90)]
        state = {"gen": 0}

        def current():
            g = state["gen"]
            return View(cams[g], 24, 16, {}, "rgba8", 0), g

        gate, started, lane_started = threading.Event(), threading.Event(), threading.Event()
        blocker = renderer._pool.submit(R.NORMAL, lambda: (started.set(), gate.wait()))
        await asyncio.to_thread(started.wait)
        lane = renderer._pool.submit(R.INTERACTIVE, lambda: (lane_started.set(), gate.wait()))
        await asyncio.to_thread(lane_started.wait)  # the interactive lane is busy too
        job = asyncio.ensure_future(renderer.render(vol, current, R.INTERACTIVE))
        await asyncio.sleep(0.01)
        state["gen"] = 1  # the update arrives while the job waits
        gate.set()
        await asyncio.gather(blocker, lane)
        rendered, tag = await job
        assert tag == 1
        direct = await renderer.render(vol, View(cams[1], 24, 16, {}, "rgba8", 0))
        assert rendered.data == direct.data
        renderer.close()

    asyncio.run(main())


def test_interactive_lane_takes_steering_frames_only():
    """With the one worker busy (a still frame), a steering frame runs on the lane at once;
    a still or unary job waits for the worker."""
    async def main():
        pool = R.PriorityPool(1, "test", lanes=1, clock=FakeClock())
        ran = []
        gate, blocker = await occupy(pool, R.STILL)
        still = pool.submit(R.STILL, ran.append, "still")
        unary = pool.submit(R.NORMAL, ran.append, "unary")
        steer = pool.submit(R.INTERACTIVE, ran.append, "steer")
        await steer  # finishes while the worker is still blocked
        assert ran == ["steer"] and pool.pending() == [R.NORMAL, R.STILL]
        gate.set()
        await asyncio.gather(blocker, still, unary)
        assert ran == ["steer", "unary", "still"]
        pool.shutdown()

    asyncio.run(main())


def test_an_update_cancels_the_still_frame_and_its_worker_renders_the_update():
    """A still frame superseded by a camera update is cancelled on the device (cube3.CancelToken):
    its future never gets a frame, and the steering frame goes to the freed worker (its warm
    device), not to the interactive lane. Progress is read from the pool's state, not timed."""
    async def main():
        renderer = R.Renderer(workers=1)
        data = np.random.default_rng(11).random((48, 48, 48), dtype=np.float32)
        vol = renderer.loader.load_volume(data, scalar_range=(0.0, 1.0))
        cam = cube3.Camera.framing(vol.bounds, azimuth=30)
        # A still frame of seconds: 4096^2 at a quarter-voxel step.
        big = View(cam, 4096, 4096, {"sample_distance": 0.25}, "rgba8", 0)
        small = View(cam.orbit(azimuth=5), 32, 32, {}, "rgba8", 0)
        threads = {}

        def viewer(name, v):
            def current():
                threads[name] = threading.current_thread().name
                return v, name
            return current

        token = cube3.CancelToken()
        still = asyncio.ensure_future(renderer.render(vol, viewer("still", big), R.STILL, cancel=token))
        while not renderer._pool._cancellable:  # the worker is inside the device render
            await asyncio.sleep(0.005)
        token.cancel()  # what FrameStream does when an update lands in the still frame
        still.cancel()
        steer = await renderer.render(vol, viewer("steer", small), R.INTERACTIVE)
        assert threads["still"] == threads["steer"] == "cube3-render-0"  # not the lane
        with pytest.raises(asyncio.CancelledError):
            await still
        frame, tag = steer
        assert tag == "steer"
        assert frame.data == (await renderer.render(vol, small)).data
        assert not renderer._pool._cancellable
        renderer.close()

    asyncio.run(main())


def test_a_cancelled_job_raises_render_cancelled_and_the_worker_goes_on():
    """Awaited without cancelling the future, a cancelled render raises cube3.RenderCancelled
    (never a frame), at any point: before the worker takes it or during the device render."""
    async def main():
        renderer = R.Renderer(workers=1)
        data = np.random.default_rng(5).random((16, 16, 16), dtype=np.float32)
        vol = renderer.loader.load_volume(data, scalar_range=(0.0, 1.0))
        view = View(cube3.Camera.framing(vol.bounds), 24, 16, {}, "rgba8", 0)
        tok = cube3.CancelToken()
        tok.cancel()
        with pytest.raises(cube3.RenderCancelled):
            await renderer.render(vol, view, R.STILL, cancel=tok)
        with pytest.raises(cube3.RenderCancelled):
            await renderer.render(vol, lambda: (view, 0), R.STILL, cancel=tok)
        ok = await renderer.render(vol, view, R.STILL, cancel=cube3.CancelToken())
        assert ok.data == (await renderer.render(vol, view)).data
        renderer.close()

    asyncio.run(main())
