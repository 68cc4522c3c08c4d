"""Acquire over localhost gRPC on fresh random steps: what the device shows and what the
recording holds are exactly what was sent. Once a series exists its steps are assembled in
the device volume's own memory (Volume.take_buffer, reused once no render or recording reads
it) and shown without a copy (commit_buffer); renders run all the while, so memory they still
read must never be handed out for a new step."""
import threading

import numpy as np
import pytest

import cube3
from conftest import ServerProcess
from cube3_client import Client
from cube3_server.recorder import Recorder, recording_path

SHAPE = (24, 20, 18)  # (nz, ny, nx)
TF = cube3.TransferFunction.grey_ramp(range=(0, 65535))


def camera() -> cube3.Camera:
    nz, ny, nx = SHAPE
    return cube3.Camera.framing((0, nx - 1, 0, ny - 1, 0, nz - 1), azimuth=25, elevation=15)


def frame(c: Client, step=None) -> bytes:
    return c.render("rnd", camera(), 40, 40, mode="mip", transfer_function=TF, encoding="rgba8",
                    time_step=step).data


def test_random_steps_are_shown_and_recorded_exactly(tmp_path):
    rec_dir = tmp_path / "rec"
    srv = ServerProcess("--record-dir", str(rec_dir))
    r = np.random.default_rng()
    sent: dict[int, np.ndarray] = {}
    try:
        with Client(srv.address) as c:
            stop = threading.Event()
            renders = []

            def viewer():  # renders hold snapshots of the live step while steps arrive
                with Client(srv.address) as v:
                    info = v.get_dataset("rnd", wait=60)
                    assert info.name == "rnd"
                    while not stop.is_set():
                        renders.append(frame(v))

            t = threading.Thread(target=viewer)
            t.start()
            try:
                with c.acquire("rnd", SHAPE, np.uint16, scalar_range=(0, 65535)) as acq:
                    for s in range(14):
                        data = r.integers(0, 65536, SHAPE, dtype=np.uint16)
                        if s == 6:  # half a step, then the next one starts: step 6 is discarded
                            acq.send_slab(s, 0, data[: SHAPE[0] // 2])
                            continue
                        acq.send_step(s, data, slabs=int(r.integers(1, 6)))
                        sent[s] = data
                    acks = acq.finish()
            finally:
                stop.set()
                t.join(60)
            assert renders, "the viewer rendered nothing"
            last = max(sent)
            assert frame(c) == frame(c, last)  # the live device state is the last step, exactly
            assert frame(c, last) != frame(c, last - 1)
    finally:
        srv.stop()
    assert acks[-1].step == last and acks[-1].discarded == 1
    rec = Recorder.open(recording_path(rec_dir, "rnd"))
    assert rec.steps() == sorted(sent)
    for s, data in sent.items():
        assert np.array_equal(rec.read(s), data), f"step {s} recorded wrongly"


def test_a_slab_with_a_wrong_checksum_fails_the_stream_and_nothing_of_its_step_shows(tmp_path):
    """The checksum is computed while the slab is copied into the step buffer (the device's
    memory, once the series exists): a mismatch answers INVALID_ARGUMENT and the step it was
    copied into is never shown nor recorded."""
    import google_crc32c
    import grpc

    from cube3_wire.names import DTYPE_ENUM
    from cube3_wire.v1 import acquisition_pb2 as apb, acquisition_pb2_grpc

    srv = ServerProcess("--record-dir", str(tmp_path / "rec"))
    r = np.random.default_rng()
    nz, ny, nx = SHAPE
    steps = [r.integers(0, 65536, SHAPE, dtype=np.uint16) for _ in range(2)]
    acked = threading.Event()

    def slab(step, z0, z1, corrupt=False):
        data = steps[step][z0:z1].tobytes()
        crc = google_crc32c.value(data) ^ (1 if corrupt else 0)
        return apb.AcquireRequest(slab=apb.StepSlab(step=step, z0=z0, z1=z1, data=data, crc32c=crc))

    try:
        with Client(srv.address) as c, grpc.insecure_channel(srv.address) as ch:
            start = apb.AcquireStart(session_id=c.session_id, dataset="rnd", dims=[nx, ny, nz],
                                     dtype=DTYPE_ENUM[np.dtype("<u2")], scalar_min=0, scalar_max=65535)

            def requests():
                yield apb.AcquireRequest(start=start)
                yield slab(0, 0, nz)
                assert acked.wait(60)  # step 1 goes to the device's own buffer
                yield slab(1, 0, nz // 2)
                yield slab(1, nz // 2, nz, corrupt=True)

            replies = acquisition_pb2_grpc.AcquisitionServiceStub(ch).Acquire(requests(), timeout=60)
            assert next(replies).HasField("ready")
            assert next(replies).ack.step == 0
            acked.set()
            with pytest.raises(grpc.RpcError) as err:
                next(replies)
            assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
            assert "crc32c mismatch" in err.value.details()
            info = c.get_dataset("rnd")
            assert list(info.recorded_steps) == [0] and info.live_step == 0
            assert frame(c) == frame(c, 0)
    finally:
        srv.stop()
