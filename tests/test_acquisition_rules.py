"""The Acquire rules the proto states: consecutive steps, slabs in any order that neither overlap
nor leave a gap, an existing series appended to only on request, and AcquireReady describing
the series from the start. Over a real server."""
import subprocess
import sys

import grpc
import numpy as np
import pytest

from cube3_client import Client

N = 8


def vol(t: int) -> np.ndarray:
    return np.full((N, N, N), t + 1, np.uint8)


def refused(call, code, text):
    with pytest.raises(grpc.RpcError) as e:
        call()
    assert e.value.code() == code and text in e.value.details(), (e.value.code(), e.value.details())


def test_a_new_series_is_described_by_ready(server):
    with Client(server.address) as c, c.acquire("fresh", (N, 6, 4), np.uint16, spacing=(1, 2, 3),
                                                scalar_range=(0, 100)) as acq:
        d = acq.ready.dataset
        assert acq.ready.next_step == 0 and d.name == "fresh" and list(d.dims) == [4, 6, N]
        assert d.time_series and list(d.spacing) == [1, 2, 3] and list(d.recorded_steps) == [] and d.live_step == -1
        assert (d.scalar_min, d.scalar_max) == (0, 100)
        acq.send_step(0, np.zeros((N, 6, 4), np.uint16))
        assert [a.step for a in acq.finish()] == [0]


def test_slabs_in_any_order_make_a_step(server):
    with Client(server.address) as c, c.acquire("order", (N, N, N), np.uint8) as acq:
        v = vol(0)
        for z0 in (4, 0, 6, 2):
            acq.send_slab(0, z0, v[z0:z0 + 2])
        assert [a.step for a in acq.finish()] == [0]
        info = c.get_dataset("order")
        assert list(info.recorded_steps) == [0]


def test_a_step_out_of_sequence_is_refused(server):
    with Client(server.address) as c:
        acq = c.acquire("gap", (N, N, N), np.uint8)
        acq.start()
        acq.send_step(0, vol(0))
        acq.send_step(2, vol(2))
        refused(acq.finish, grpc.StatusCode.INVALID_ARGUMENT, "slab.step = 2: the next step of 'gap' is 1")
        assert list(c.get_dataset("gap").recorded_steps) == [0]  # what was accepted stays


def test_overlapping_slabs_are_refused(server):
    with Client(server.address) as c:
        acq = c.acquire("overlap", (N, N, N), np.uint8)
        acq.start()
        acq.send_slab(0, 0, vol(0)[:5])
        acq.send_slab(0, 3, vol(0)[3:])
        refused(acq.finish, grpc.StatusCode.INVALID_ARGUMENT, "overlaps cross-section 3")


def test_an_existing_series_is_appended_to_only_on_request(server):
    with Client(server.address) as c:
        with c.acquire("series", (N, N, N), np.uint8) as acq:
            for t in range(3):
                acq.send_step(t, vol(t))
            acq.finish()
        again = c.acquire("series", (N, N, N), np.uint8)
        refused(again.start, grpc.StatusCode.ALREADY_EXISTS, "time series 'series' exists (last step 2)")
        wrong = c.acquire("series", (N, N, 4), np.uint8, append=True)
        refused(wrong.start, grpc.StatusCode.FAILED_PRECONDITION, f"dims (nx, ny, nz) = ({N}, {N}, {N}) uint8; this "
                                                            f"series is (4, {N}, {N})")
        with c.acquire("series", (N, N, N), np.uint8, append=True) as acq:
            assert acq.ready.next_step == 3 and list(acq.ready.dataset.recorded_steps) == [0, 1, 2]
            acq.send_step(3, vol(3))
            assert [a.step for a in acq.finish()] == [3]


def test_cube3_scan_appends_only_with_append(server):
    def scan(*extra):
        return subprocess.run([sys.executable, "-m", "cube3_app.cli", "scan", "--server", server.address,
                               "--dataset", "scanned", "--simulate", "blobs", "--dims", "8", "--steps", "2",
                               "--rate", "0", "--quiet", *extra], capture_output=True, text=True, timeout=120)
    assert scan().returncode == 0
    r = scan()
    assert r.returncode == 5 and "ALREADY_EXISTS" in r.stderr and "last step 1" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    r = scan("--append")
    assert r.returncode == 0, r.stderr
    with Client(server.address) as c:
        assert list(c.get_dataset("scanned").recorded_steps) == [0, 1, 2, 3]
