"""The fault table of issue 9, each fault against a real `cube3 serve` subprocess.

| fault                                   | test                                                        |
|-----------------------------------------|-------------------------------------------------------------|
| scanner killed mid-step                 | test_acquisition_live.py::test_killed_scanner_keeps_the_... |
|                                         | (reused, not duplicated) and test_scanner_process_sigkilled_mid_step |
| server SIGKILLed during acquisition     | test_server_sigkilled_during_acquisition_keeps_every_acked_step |
| viewer that stops reading               | test_stalled_viewers_keep_server_memory_bounded             |
| client that disconnects mid-upload      | test_upload_cut_off_keeps_nothing                           |
| read-only recording directory           | test_read_only_recording_directory                          |
| disk full                               | test_full_recording_disk (a 512 KiB tmpfs; needs mount rights) |

Steps are volumes whose voxels all equal value(step) (tests/test_acquisition_live.py), so a
frame of a recorded step shows whether it holds exactly that step.
"""
from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import sys
import textwrap
import time

import google_crc32c
import grpc
import numpy as np
import pytest

from conftest import ServerProcess
from cube3_bench.soak import rss_mib
from cube3_client import AsyncClient, Client
from cube3_wire.v1 import render_pb2 as pb, render_pb2_grpc
from test_acquisition_live import TF, N, check_frame, side_camera, step_volume

# errors.status_of: a recording directory that is read-only / full while storing
NOT_WRITABLE = grpc.StatusCode.FAILED_PRECONDITION
FULL = grpc.StatusCode.RESOURCE_EXHAUSTED


def check_recording(address: str, dataset: str, acked: list[int]) -> list[int]:
    """Every acknowledged step is recorded and renders as itself; returns the recorded steps."""
    with Client(address) as c:
        info = c.get_dataset(dataset)
        recorded = list(info.recorded_steps)
        assert set(acked) <= set(recorded), f"acknowledged {acked} but recorded only {recorded}"
        for s in recorded:
            f = c.render(dataset, side_camera(), N, N, time_step=s, mode="mip", transfer_function=TF,
                         encoding="rgba8")
            assert check_frame(f) == s
        return recorded


# ---------------------------------------------------------------- scanner / server killed

SCANNER = textwrap.dedent("""
    import asyncio, os, signal, sys
    import numpy as np
    from cube3_client import AsyncClient
    N = %d
    async def main(address, dataset, start, steps):
        async with AsyncClient(address) as c:
            acq = c.acquire(dataset, (N, N, N), np.uint8, scalar_range=(0, 255))
            await acq.start()
            for s in range(start, start + steps):
                await acq.send_step(s, np.full((N, N, N), 10 * (s + 1), np.uint8), slabs=2)
                ack = await acq.next_ack(60)
                print("ack", ack.step, flush=True)
            # half of the next step, then the scanner dies without a goodbye
            s = start + steps
            await acq.send_slab(s, 0, np.full((N // 2, N, N), 10 * (s + 1), np.uint8))
            await asyncio.sleep(0.5)
            print("dying", flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
    asyncio.run(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])))
""") % N


def test_scanner_process_sigkilled_mid_step(tmp_path):
    """A scanner process SIGKILLed inside a step (its TCP connection just drops): the acked
    steps stay, the partial step is discarded, a new scanner resumes after the last acked step."""
    srv = ServerProcess("--record-dir", str(tmp_path / "rec"))
    try:
        p = subprocess.run([sys.executable, "-c", SCANNER, srv.address, "killed", "0", "4"], capture_output=True,
                           text=True, timeout=300)
        assert p.returncode == -signal.SIGKILL, p.stderr
        assert "ack 3" in p.stdout and "dying" in p.stdout, p.stdout + p.stderr
        with Client(srv.address) as c:
            deadline = time.monotonic() + 60
            while True:  # the server notices the dropped connection
                info = c.get_dataset("killed")
                if list(info.recorded_steps) == [0, 1, 2, 3] and info.live_step == 3:
                    break
                assert time.monotonic() < deadline, info
                time.sleep(0.2)
            check_recording(srv.address, "killed", [0, 1, 2, 3])
            with c.acquire("killed", (N, N, N), np.uint8, append=True) as acq:
                assert acq.ready.next_step == 4
                acq.send_step(4, step_volume(4))
                assert [a.step for a in acq.finish()] == [4]
    finally:
        srv.stop()


def test_server_sigkilled_during_acquisition_keeps_every_acked_step(tmp_path):
    """Three rounds: a scanner streams steps; the server is SIGKILLed after a few acks, while
    later steps are queued and in flight; after the restart every acknowledged step is
    recorded and renders as itself, and the scanner resumes after the last recorded step."""
    rec = tmp_path / "rec"
    acked: list[int] = []
    recorded: list[int] = []
    for kill_after in (3, 1, 5):
        srv = ServerProcess("--record-dir", str(rec))

        async def scan_until_killed(srv, kill_after, recorded):
            async with AsyncClient(srv.address, timeout=10) as c:
                acq = c.acquire("crash", (N, N, N), np.uint8, scalar_range=(0, 255), append=bool(recorded))
                ready = await acq.start()
                assert ready.next_step == (recorded[-1] + 1 if recorded else 0)

                async def watch():
                    got = 0
                    while (ack := await acq.next_ack()) is not None:
                        acked.append(ack.step)
                        got += 1
                        if got == kill_after:
                            srv.proc.kill()  # SIGKILL: no goodbye, steps still queued and in flight

                async def send():
                    for s in range(ready.next_step, 25):  # value(24) = 250 is the last that fits uint8
                        await acq.send_step(s, step_volume(s), slabs=3)

                loop = asyncio.get_running_loop()
                watcher, sender = loop.create_task(watch()), loop.create_task(send())
                done, _ = await asyncio.wait({watcher}, timeout=120)
                if not done:  # fewer acks than kill_after: kill now
                    srv.proc.kill()
                    await asyncio.wait_for(watcher, 120)
                # After the kill nobody drains the request queue: a send may wait forever, so cancel it.
                sender.cancel()
                try:
                    await sender
                except (asyncio.CancelledError, grpc.RpcError):
                    pass

        asyncio.run(scan_until_killed(srv, kill_after, recorded))
        assert srv.proc.wait(60) == -signal.SIGKILL
        srv.stop()
        srv = ServerProcess("--record-dir", str(rec))
        try:
            recorded = check_recording(srv.address, "crash", acked)
            # At most the step stored just before the kill can be recorded without its ack arriving.
            assert len(set(recorded) - set(acked)) <= 1, (recorded, acked)
        finally:
            srv.stop()
    assert len(acked) >= 9, acked
    print(f"server SIGKILLed 3 times during acquisition: {len(acked)} acked steps, all recorded and rendered")


# ---------------------------------------------------------------- viewers that stop reading


def test_stalled_viewers_keep_server_memory_bounded(tmp_path):
    """Four viewers ask for 1024^2 raw frames (4 MiB each) and stop reading; a scanner sends 24
    steps and a reading viewer follows them. Latest-wins streaming holds at most one frame per
    stalled viewer, so the server's RSS grows by far less than the 24 x 4 x 4 MiB a queue would
    hold; the scanner gets every ack and the reading viewer reaches the last step.
    (test_acquisition_live.py::test_stalled_viewer_slows_neither_scanner_nor_other_viewer checks
    the BLOCK policy with one stalled viewer.)"""
    srv = ServerProcess("--record-dir", str(tmp_path / "rec"))
    rss: list[float] = []

    async def main():
        async with AsyncClient(srv.address, timeout=120) as scanner, AsyncClient(srv.address) as good:
            acq = scanner.acquire("mem", (N, N, N), np.uint8, scalar_range=(0, 255))
            await acq.start()
            await acq.send_step(0, step_volume(0))
            assert (await acq.next_ack(120)).step == 0
            stalled = []
            for _ in range(4):
                c = AsyncClient(srv.address)
                s = c.stream("mem", side_camera(), 1024, 1024, mode="mip", transfer_function=TF, encoding="rgba8")
                await s.start()
                await s.__anext__()  # one frame, then never read again
                stalled.append((c, s))
            await asyncio.sleep(1.0)
            rss.append(rss_mib(srv.proc.pid))
            frames = []

            async def follow():
                async with good.stream("mem", side_camera(), N, N, mode="mip", transfer_function=TF,
                                       encoding="rgba8") as st:
                    async for f in st:
                        frames.append(check_frame(f))
                        if f.time_step == 24:
                            return

            viewer = asyncio.get_running_loop().create_task(follow())
            for step in range(1, 25):
                await acq.send_step(step, step_volume(step), slabs=2)
                rss.append(rss_mib(srv.proc.pid))
            acks = await acq.finish()
            assert [a.step for a in acks] == list(range(1, 25))
            await asyncio.wait_for(viewer, 120)
            rss.append(rss_mib(srv.proc.pid))
            for c, s in stalled:
                await s.close()
                await c.close()
            return frames

    try:
        frames = asyncio.run(main())
        assert frames[-1] == 24
        growth = max(rss) - rss[0]
        print(f"server RSS with 4 stalled viewers: {rss[0]:.0f} MiB -> max {max(rss):.0f} MiB "
              f"(+{growth:.0f} MiB over 24 steps)")
        assert growth < 96, f"RSS grew by {growth:.0f} MiB: {[round(r) for r in rss]}"
        assert srv.proc.poll() is None
    finally:
        srv.stop()


# ---------------------------------------------------------------- uploads cut off

KILLED_UPLOADER = textwrap.dedent("""
    import os, signal, sys
    import google_crc32c, grpc
    from cube3_wire.v1 import render_pb2 as pb, render_pb2_grpc
    ch = grpc.insecure_channel(sys.argv[1])
    stub = render_pb2_grpc.RenderServiceStub(ch)
    sid = stub.OpenSession(pb.OpenSessionRequest(client_name="dies"), timeout=60).session_id
    data = bytes(range(256)) * 4096  # 1 MiB
    def msgs():
        yield pb.UploadVolumeRequest(header=pb.UploadHeader(session_id=sid, name="cut", dims=[128, 128, 64],
                                     dtype=pb.DTYPE_UINT8, total_bytes=len(data), crc32c=google_crc32c.value(data)))
        for i in range(0, len(data) // 2, 65536):
            yield pb.UploadVolumeRequest(chunk=data[i:i + 65536])
        print("half sent", flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
    stub.UploadVolume(msgs(), timeout=60)
""")


def test_upload_cut_off_keeps_nothing(tmp_path):
    """An upload cancelled after half its bytes (three times, in a session allowed 1 MiB) and an
    uploader process SIGKILLed mid-upload: no dataset appears, the session's byte budget is
    given back (a full 768 KiB upload still fits), and the name can be used again."""
    srv = ServerProcess("--max-session-mb", "1")
    try:
        p = subprocess.run([sys.executable, "-c", KILLED_UPLOADER, srv.address], capture_output=True, text=True,
                           timeout=300)
        assert p.returncode == -signal.SIGKILL and "half sent" in p.stdout, p.stdout + p.stderr
        vol = np.random.default_rng().integers(0, 256, (48, 128, 128), dtype=np.uint8)  # 768 KiB
        raw = vol.tobytes()
        with grpc.insecure_channel(srv.address) as ch:
            stub = render_pb2_grpc.RenderServiceStub(ch)
            sid = stub.OpenSession(pb.OpenSessionRequest(), timeout=60).session_id
            hdr = pb.UploadHeader(session_id=sid, name="cut", dims=[128, 128, 48], dtype=pb.DTYPE_UINT8,
                                  total_bytes=len(raw), crc32c=google_crc32c.value(raw))
            for _ in range(3):
                sent: list[int] = []

                def half(sent):
                    yield pb.UploadVolumeRequest(header=hdr)
                    for i in range(0, len(raw) // 2, 65536):
                        yield pb.UploadVolumeRequest(chunk=raw[i:i + 65536])
                        sent.append(i)
                    time.sleep(120)  # never finishes: the cancel below ends the call

                fut = stub.UploadVolume.future(half(sent), timeout=120)
                deadline = time.monotonic() + 60
                while len(sent) < len(raw) // 2 // 65536 and time.monotonic() < deadline:
                    time.sleep(0.05)
                time.sleep(0.3)
                fut.cancel()
                with pytest.raises(grpc.FutureCancelledError):
                    fut.result()
            time.sleep(0.5)
            names = [d.name for d in stub.ListDatasets(pb.ListDatasetsRequest(session_id=sid), timeout=60).datasets]
            assert "cut" not in names, names
            with pytest.raises(grpc.RpcError) as err:
                stub.GetDataset(pb.GetDatasetRequest(session_id=sid, name="cut"), timeout=60)
            assert err.value.code() == grpc.StatusCode.NOT_FOUND
            msgs = [pb.UploadVolumeRequest(header=hdr)] + [pb.UploadVolumeRequest(chunk=raw[i:i + 65536])
                                                           for i in range(0, len(raw), 65536)]
            info = stub.UploadVolume(iter(msgs), timeout=120)
            assert info.name == "cut" and list(info.dims) == [128, 128, 48]
    finally:
        srv.stop()


# ---------------------------------------------------------------- recording storage that fails


def _mount_tmpfs(path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return False
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)], capture_output=True)
    return r.returncode == 0


def _umount(path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True)


async def _scan_until_error(address: str, dataset: str, max_steps: int):
    """Send steps until the server refuses; returns (acked steps, the RpcError or None)."""
    acked = []
    async with AsyncClient(address, timeout=60) as c:
        acq = c.acquire(dataset, (N, N, N), np.uint8, scalar_range=(0, 255))
        try:
            await acq.start()
            for s in range(max_steps):
                await acq.send_step(s, step_volume(s))
                ack = await acq.next_ack(120)
                if ack is None:
                    break
                acked.append(ack.step)
            await acq.finish()
        except grpc.RpcError as exc:
            return acked, exc
        return acked, acq.error


def test_read_only_recording_directory(tmp_path):
    """A recording directory that is read-only from the start, and one made read-only during an
    acquisition (a remount, or chmod when not root): the producer gets a clear storage error, no
    step is acknowledged that is not on disk, and after a restart the acked steps render."""
    rec = tmp_path / "rec"
    mounted = _mount_tmpfs(rec, "16m")
    if not mounted and os.geteuid() == 0:
        pytest.skip("root ignores file modes and cannot mount here: no way to make a read-only directory")
    try:
        def make_read_only():
            if mounted:
                subprocess.run(["mount", "-o", "remount,ro", str(rec)], check=True)
            else:
                os.chmod(rec, 0o555)
                for p in rec.rglob("*"):
                    if p.is_dir():
                        os.chmod(p, 0o555)

        def make_writable():
            if mounted:
                subprocess.run(["mount", "-o", "remount,rw", str(rec)], check=True)
            else:
                for p in [rec, *rec.rglob("*")]:
                    if p.is_dir():
                        os.chmod(p, 0o755)

        # A session may hold one series of N^3 bytes, not two (see 4. below).
        srv = ServerProcess("--record-dir", str(rec), "--max-session-mb", f"{1.5 * N ** 3 / 2 ** 20:.6f}")
        try:
            # 1. writable: three steps recorded
            acked, err = asyncio.run(_scan_until_error(srv.address, "ro", 3))
            assert acked == [0, 1, 2] and err is None
            # 2. read-only during the series: the next step is refused with a storage error
            make_read_only()

            async def more():
                async with AsyncClient(srv.address, timeout=60) as c:
                    acq = c.acquire("ro", (N, N, N), np.uint8, append=True)
                    await acq.start()
                    await acq.send_step(3, step_volume(3))
                    with pytest.raises(grpc.RpcError) as e:
                        await acq.finish()
                    return e.value

            e = asyncio.run(more())
            assert e.code() == NOT_WRITABLE and "storage not writable" in e.details(), (e.code(), e.details())
            assert "Read-only" in e.details() or "Permission denied" in e.details(), e.details()
            # 3. a new series in the read-only directory: refused at its first step
            acked2, e2 = asyncio.run(_scan_until_error(srv.address, "ro2", 2))
            assert acked2 == [] and e2 is not None and e2.code() == NOT_WRITABLE, (acked2, e2)
            # 4. one session retrying new series: each refusal gives back the bytes it reserved, so
            #    the second attempt meets the storage error again, not RESOURCE_EXHAUSTED
            async def retry():
                codes = []
                async with AsyncClient(srv.address, timeout=60) as c:
                    for name in ("ro3", "ro4"):
                        acq = c.acquire(name, (N, N, N), np.uint8, scalar_range=(0, 255))
                        await acq.start()
                        await acq.send_step(0, step_volume(0))
                        with pytest.raises(grpc.RpcError) as e:
                            await acq.finish()
                        codes.append(e.value.code())
                return codes

            assert asyncio.run(retry()) == [NOT_WRITABLE, NOT_WRITABLE]
            with Client(srv.address) as c:
                info = c.get_dataset("ro")
                assert list(info.recorded_steps) == [0, 1, 2], info.recorded_steps
                names = [d.name for d in c.list_datasets()]
                assert "ro2" not in names
        finally:
            srv.stop()
        make_writable()
        srv = ServerProcess("--record-dir", str(rec))
        try:
            assert check_recording(srv.address, "ro", acked) == [0, 1, 2]
        finally:
            srv.stop()
    finally:
        if mounted:
            _umount(rec)


def test_full_recording_disk(tmp_path):
    """A 512 KiB tmpfs as the recording directory: 32 KiB steps until the disk is full. The
    producer gets a storage error naming ENOSPC; every acknowledged step is recorded (also
    after a restart) and nothing is listed as recorded that was not acknowledged."""
    rec = tmp_path / "rec"
    if not _mount_tmpfs(rec, "512k"):
        pytest.skip("mounting a size-limited tmpfs needs root (CAP_SYS_ADMIN); run under `make reliability` as root")
    try:
        # Stored raw: the simulated steps would shrink under compression and not fill the disk.
        srv = ServerProcess("--record-dir", str(rec), "--record-compression", "none")
        try:
            acked, err = asyncio.run(_scan_until_error(srv.address, "full", 25))
            assert err is not None, f"a 512 KiB disk took {len(acked)} steps of 32 KiB"
            assert err.code() == FULL and "storage full" in err.details() and "No space left" in err.details(), \
                (err.code(), err.details())
            assert acked == list(range(len(acked))) and len(acked) >= 5, acked
            with Client(srv.address) as c:
                live = list(c.get_dataset("full").recorded_steps)
            assert live == acked, f"listed as recorded {live}, acknowledged {acked}"
            with Client(srv.address) as c:
                assert c.render("shell", side_camera(), 8, 8).width == 8  # still serving
        finally:
            srv.stop()
        srv = ServerProcess("--record-dir", str(rec))
        try:
            recorded = check_recording(srv.address, "full", acked)
            assert recorded == acked, (recorded, acked)
            print(f"full disk: {len(acked)} steps acked before ENOSPC, all recorded and rendered after restart")
        finally:
            srv.stop()
    finally:
        _umount(rec)
