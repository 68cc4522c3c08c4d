"""4D acquisition over localhost: a scanner feeds steps while viewers stream frames.

Every step s is a volume whose voxels all equal value(s) = 10 (s + 1). Viewed along -x
with MIP and a grey ramp over [0, 255], a frame's pixel row k shows cross-section z of
the step it renders, so a frame of a whole step is uniform with value(s), and a frame
that mixed two steps (a half-written step) would have rows of two values.
"""
import asyncio
import signal

import grpc
import numpy as np
import pytest

import cube3
from conftest import ServerProcess
from cube3_client import AsyncClient, Client
from cube3_wire.v1 import acquisition_pb2 as apb, acquisition_pb2_grpc

N = 32
TF = cube3.TransferFunction.grey_ramp(range=(0, 255))


def value(step: int) -> int:
    return 10 * (step + 1)


def step_volume(step: int) -> np.ndarray:
    return np.full((N, N, N), value(step), np.uint8)


def side_camera() -> cube3.Camera:
    c = (N - 1) / 2
    return cube3.Camera(position=(10 * N, c, c), focal_point=(c, c, c), view_up=(0, 0, 1),
                        parallel_projection=True, parallel_scale=N / 2)


def check_frame(frame) -> int:
    """The step a frame's pixels show; fails if it is not the step the frame claims."""
    img = frame.image()[..., 0].astype(int)
    if frame.width > N:  # pixel centres beyond the box's faces see nothing: keep the inside
        m = frame.width // N
        img = img[m:-m, m:-m]
    vals = np.unique(img)
    assert vals.size == 1, f"frame {frame.sequence} (step {frame.time_step}) mixes values {vals.tolist()}"
    assert vals[0] == value(frame.time_step), (
        f"frame {frame.sequence} claims step {frame.time_step} (value {value(frame.time_step)}) but shows {vals[0]}")
    return frame.time_step


@pytest.fixture
def rec_server(tmp_path):
    srv = ServerProcess("--record-dir", str(tmp_path / "rec"))
    yield srv
    srv.stop()


async def view_until(client, dataset, last_step, frames, width=N, height=N, stall_after=None, stalled=None):
    """Stream frames (checking each) until one shows last_step."""
    async with client.stream(dataset, side_camera(), width, height, wait=30, mode="mip", transfer_function=TF,
                             encoding="rgba8") as s:
        async for f in s:
            frames.append(f)
            if stall_after is not None and len(frames) >= stall_after:
                await stalled.wait()  # stop reading until told
                stall_after = None
            if f.time_step == last_step:
                return


async def scan(client, dataset, steps, slabs=4, policy="drop_oldest", start=0):
    acks = []
    acq = client.acquire(dataset, (N, N, N), np.uint8, scalar_range=(0, 255), back_pressure=policy,
                         block_timeout=30, append=start > 0)
    ready = await acq.start()
    assert ready.next_step == start
    for s in range(start, start + steps):
        await acq.send_step(s, step_volume(s), slabs=slabs)
    acks += await acq.finish()
    return acks


def test_twenty_steps_two_viewers_every_frame_shows_its_step(rec_server):
    async def main():
        async with AsyncClient(rec_server.address) as scanner, AsyncClient(rec_server.address) as v1, \
                AsyncClient(rec_server.address) as v2:
            f1, f2 = [], []
            viewers = [asyncio.create_task(view_until(v, "live20", 19, f)) for v, f in ((v1, f1), (v2, f2))]
            await asyncio.sleep(0.3)  # viewers wait for the dataset to appear
            # BLOCK: each step is acknowledged only after both viewers rendered it.
            first = await scan(scanner, "live20", 1, policy="block")
            await asyncio.sleep(0.3)
            rest = []
            acq = scanner.acquire("live20", (N, N, N), np.uint8, back_pressure="block", block_timeout=30, append=True)
            assert (await acq.start()).next_step == 1
            for s in range(1, 20):
                await acq.send_step(s, step_volume(s), slabs=4)
            rest = await acq.finish()
            await asyncio.wait_for(asyncio.gather(*viewers), 60)
            acks = first + rest
            assert [a.step for a in acks] == list(range(20))
            assert all(a.discarded == 0 for a in acks)
            assert [a.viewers_waited for a in rest] == [2] * 19, [a.viewers_waited for a in rest]
            for frames in (f1, f2):
                shown = [check_frame(f) for f in frames]
                assert shown == sorted(shown), f"steps went backwards: {shown}"
                assert [f.sequence for f in frames] == list(range(1, len(frames) + 1))
                assert set(range(1, 20)) <= set(shown), f"BLOCK let a viewer miss steps: {shown}"
            info = await scanner.get_dataset("live20")
            assert list(info.recorded_steps) == list(range(20)) and info.live_step == 19

    asyncio.run(main())


def test_stalled_viewer_slows_neither_scanner_nor_other_viewer(rec_server):
    async def main():
        async with AsyncClient(rec_server.address) as scanner, AsyncClient(rec_server.address) as good, \
                AsyncClient(rec_server.address) as slow:
            await scan(scanner, "stall", 1)
            fg, fs = [], []
            stalled = asyncio.Event()
            g = asyncio.create_task(view_until(good, "stall", 19, fg))
            # The slow viewer takes big raw frames and stops reading after its first one.
            s = asyncio.create_task(view_until(slow, "stall", 19, fs, 512, 512, stall_after=1, stalled=stalled))
            while not fs or not fg:
                await asyncio.sleep(0.05)
            acq = scanner.acquire("stall", (N, N, N), np.uint8, back_pressure="block", block_timeout=30, append=True)
            assert (await acq.start()).next_step == 1
            for step in range(1, 20):
                await acq.send_step(step, step_volume(step), slabs=2)
            acks = await acq.finish()
            await asyncio.wait_for(g, 60)
            assert [a.step for a in acks] == list(range(1, 20))
            # The last steps waited only for the viewer that reads (none took 30 s of block_timeout).
            assert all(a.viewers_waited == 1 for a in acks[-5:]), [a.viewers_waited for a in acks]
            assert set(range(1, 20)) <= {check_frame(f) for f in fg}
            n_before = len(fs)
            stalled.set()  # the slow viewer reads again: it gets the newest step, not a backlog
            await asyncio.wait_for(s, 60)
            for f in fs:
                check_frame(f)
            assert fs[-1].time_step == 19
            assert len(fs) - n_before < 19, f"{len(fs) - n_before} frames after resuming: a backlog of old steps"

    asyncio.run(main())


def test_killed_scanner_keeps_the_previous_step_and_discards_the_partial_one(rec_server):
    async def main():
        async with AsyncClient(rec_server.address) as c:
            acks = await scan(c, "kill", 5)
            assert [a.step for a in acks] == list(range(5))
            acq = c.acquire("kill", (N, N, N), np.uint8, append=True)
            assert (await acq.start()).next_step == 5
            await acq.send_slab(5, 0, step_volume(5)[: N // 2])  # half of step 5 ...
            await asyncio.sleep(0.5)
            acq.abort()                                           # ... and the scanner dies
            await asyncio.sleep(0.5)
            info = await c.get_dataset("kill")
            assert list(info.recorded_steps) == list(range(5)) and info.live_step == 4
            f = await c.render("kill", side_camera(), N, N, mode="mip", transfer_function=TF, encoding="rgba8")
            assert check_frame(f) == 4
            # A restarted scanner resumes at step 5 (once the server has seen the old stream end).
            for _ in range(100):
                try:
                    acks = await scan(c, "kill", 2, start=5)
                    break
                except grpc.RpcError as exc:
                    assert exc.code() == grpc.StatusCode.FAILED_PRECONDITION, exc.details()
                    await asyncio.sleep(0.1)
            assert [a.step for a in acks] == [5, 6]

    asyncio.run(main())


def test_restart_and_replay_the_recording(tmp_path):
    rec = tmp_path / "rec"
    srv = ServerProcess("--record-dir", str(rec))
    try:
        with Client(srv.address) as c:
            with c.acquire("replay", (N, N, N), np.uint8, scalar_range=(0, 255)) as acq:
                for s in range(6):
                    acq.send_step(s, step_volume(s), slabs=3)
                acks = acq.finish()
            assert [a.step for a in acks] == list(range(6))
    finally:
        srv.stop(signal.SIGKILL)  # no goodbye: only what was acknowledged counts
    assert (rec / "replay.ome.zarr" / "zarr.json").is_file()
    srv = ServerProcess("--record-dir", str(rec))
    try:
        with Client(srv.address) as c:
            info = c.get_dataset("replay")
            assert list(info.recorded_steps) == list(range(6)) and info.live_step == 5 and info.time_series
            for s in (0, 3):
                f = c.render("replay", side_camera(), N, N, time_step=s, mode="mip", transfer_function=TF,
                             encoding="rgba8")
                assert check_frame(f) == s
            with c.stream("replay", side_camera(), N, N, mode="mip", transfer_function=TF, encoding="rgba8") as st:
                assert check_frame(st.next(30)) == 5  # live: the last recorded step
                gen = st.play(0, steps_per_second=10)
                shown = []
                while not shown or shown[-1] != 5:
                    f = st.next(30)
                    if f.params_generation >= gen:  # not a frame that was in flight before PLAY
                        shown.append(check_frame(f))
                # The play clock moves on while a frame renders, so a loaded machine may skip steps.
                assert shown == sorted(shown) and len(set(shown)) >= 2, shown
                gen = st.seek(2)
                while (f := st.next(30)).params_generation < gen:
                    pass
                assert check_frame(f) == 2
    finally:
        srv.stop()


def test_acquire_bad_requests_get_status_codes(rec_server):
    with grpc.insecure_channel(rec_server.address) as ch, Client(rec_server.address) as c:
        stub = acquisition_pb2_grpc.AcquisitionServiceStub(ch)
        sid = c.session_id

        def run(start, *slabs):
            reqs = [apb.AcquireRequest(start=start)] + [apb.AcquireRequest(slab=s) for s in slabs]
            with pytest.raises(grpc.RpcError) as err:
                list(stub.Acquire(iter(reqs), timeout=20))
            return err.value.code(), err.value.details()

        good = dict(session_id=sid, dataset="badacq", dims=[N, N, N], dtype=1)
        code, msg = run(apb.AcquireStart(**{**good, "session_id": "nope"}))
        assert code == grpc.StatusCode.NOT_FOUND
        code, msg = run(apb.AcquireStart(**good, back_pressure=7))
        assert code == grpc.StatusCode.INVALID_ARGUMENT and "back_pressure = 7" in msg
        code, msg = run(apb.AcquireStart(**good), apb.StepSlab(step=0, z0=0, z1=2, data=bytes(10)))
        assert code == grpc.StatusCode.INVALID_ARGUMENT and "expected" in msg
        code, msg = run(apb.AcquireStart(**good), apb.StepSlab(step=0, z0=4, z1=2, data=b""))
        assert code == grpc.StatusCode.INVALID_ARGUMENT
        code, msg = run(apb.AcquireStart(**{**good, "dims": [N, N]}))
        assert code == grpc.StatusCode.INVALID_ARGUMENT and "start.dims" in msg
        # The server keeps serving.
        f = c.render("shell", cube3.Camera.framing((0, 63, 0, 63, 0, 63)), 16, 16)
        assert f.width == 16

