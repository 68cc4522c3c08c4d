"""Fuzz every rpc of a real `cube3 serve` with messages built field by field (tests/fuzz_proto.py).

For each rpc, hypothesis draws requests: half are a valid request with some fields
overwritten by edge values (empty, huge, negative, NaN/inf, unknown enum numbers, long
repeated lists), half are messages made from nothing. Client streams (UploadVolume,
UploadMesh, StreamFrames, Acquire) get a fuzzed first message, fuzzed later messages, and
are ended early or cancelled mid-stream (truncated streams). A last test sends bytes that
are not protobuf at all to every method (garbled messages).

Every call must answer OK or a status a client can act on: never INTERNAL, UNKNOWN,
UNAVAILABLE or DATA_LOSS, and never hang (DEADLINE_EXCEEDED on a generous deadline). After
every call the server process is alive, and after each rpc's run health is SERVING and
the server still renders.

Examples per rpc: CUBE3_FUZZ_EXAMPLES (default 100; `make reliability` runs 1000).
With CUBE3_FUZZ_REPORT=path the counts (calls per rpc and status codes) are written as JSON.
Bounds that keep one example cheap (so a run stays within minutes), not limits on the fuzzing:
images larger than 64 x 64 pixels get height 1 (4096 x 1 still reaches the size limit), and
wait_s / block_timeout_s above 0.3 s become 0.3 s (the server honours waits of up to 60 s and
3600 s by design; the waiting itself is tested elsewhere).
"""
from __future__ import annotations

import collections
import json
import math
import os
import threading
from pathlib import Path

import google_crc32c
import grpc
import numpy as np
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc
from hypothesis import HealthCheck, given, settings, strategies as st

from conftest import ServerProcess
from cube3_wire.v1 import acquisition_pb2 as apb, acquisition_pb2_grpc, render_pb2 as pb, render_pb2_grpc
from fuzz_proto import HINTS, messages, requests

EXAMPLES = int(os.environ.get("CUBE3_FUZZ_EXAMPLES", "100"))
CALL_TIMEOUT = 120.0  # generous: the machine may be loaded; a call that takes longer counts as a hang
BAD = {grpc.StatusCode.INTERNAL, grpc.StatusCode.UNKNOWN, grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DATA_LOSS,
       grpc.StatusCode.DEADLINE_EXCEEDED, grpc.StatusCode.UNIMPLEMENTED}
COUNTS: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None, derandomize=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture,
                                       HealthCheck.data_too_large, HealthCheck.filter_too_much])
_unique = iter(range(10 ** 9))
_unique_lock = threading.Lock()


def unique_name() -> str:
    with _unique_lock:
        return f"fz{next(_unique)}"


def axis_camera(n: int) -> pb.Camera:
    c = (n - 1) / 2
    return pb.Camera(position=[c, c, 10 * n], focal_point=[c, c, c], view_up=[0, 1, 0], parallel_projection=True,
                     parallel_scale=n / 2)


def good_params(n: int = 64, side: int = 24) -> pb.RenderParams:
    return pb.RenderParams(camera=axis_camera(n), width=side, height=side, mode=pb.MODE_MIP,
                           transfer_function=pb.TransferFunction(preset="grey"),
                           encoding=pb.Encoding(format=pb.FORMAT_RGBA8))


TET = pb.MeshArrays(points=[0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1], cell_types=[10], offsets=[0, 4],
                    connectivity=[0, 1, 2, 3], scalars=[0, 1, 2, 3])


class Fuzzer:
    """The server under fuzz, a channel, a session and a few datasets to aim at."""

    def __init__(self, tmp):
        import pyvista as pv

        data_root = tmp / "data"
        data_root.mkdir()
        img = pv.ImageData(dimensions=(6, 5, 4))
        img.point_data["v"] = np.arange(6 * 5 * 4, dtype=np.float32)
        img.save(str(data_root / "ok.vti"))
        (data_root / "garbage.vti").write_bytes(b"<VTKFile type='ImageData'>\x00\xff" * 10)
        self.srv = ServerProcess("--record-dir", str(tmp / "rec"), "--data-root", str(data_root),
                                 "--max-sessions", "100000", "--max-session-mb", "512", "--chunk-mb", "1")
        self.ch = grpc.insecure_channel(self.srv.address, options=[("grpc.max_receive_message_length", 64 << 20)])
        grpc.channel_ready_future(self.ch).result(timeout=60)
        self.render = render_pb2_grpc.RenderServiceStub(self.ch)
        self.acq = acquisition_pb2_grpc.AcquisitionServiceStub(self.ch)
        self.health = health_pb2_grpc.HealthStub(self.ch)
        self.sid = self.render.OpenSession(pb.OpenSessionRequest(client_name="fuzz"), timeout=60).session_id
        self.upload_bytes = bytes(range(8))
        hdr = self.upload_header("vol8")
        self.render.UploadVolume(iter([pb.UploadVolumeRequest(header=hdr),
                                       pb.UploadVolumeRequest(chunk=self.upload_bytes)]), timeout=60)
        self.render.UploadMesh(iter([pb.UploadMeshRequest(header=pb.MeshHeader(
            session_id=self.sid, name="tet", format=pb.MESH_FORMAT_ARRAYS, arrays=TET))]), timeout=60)
        start = apb.AcquireStart(session_id=self.sid, dataset="series", dims=[2, 2, 2], dtype=pb.DTYPE_UINT8)
        acks = list(self.acq.Acquire(iter([apb.AcquireRequest(start=start)] + [
            apb.AcquireRequest(slab=apb.StepSlab(step=s, z0=0, z1=2, data=bytes([s]) * 8)) for s in range(3)]),
            timeout=60))
        assert [a.ack.step for a in acks[1:]] == [0, 1, 2]
        HINTS.strings.update(
            session_id=["@main", "@main", "@main", "@fresh"], dataset=["shell", "vol8", "series", "tet", "@unique"],
            name=["shell", "vol8", "@unique", "@unique"], path=["ok.vti", "garbage.vti", "missing.vti", "../ok.vti"],
            client_name=["fuzz"], preset=["grey", "hot", "ramp"], scalars=["scalars"])

    def upload_header(self, name: str, data: bytes | None = None) -> pb.UploadHeader:
        data = self.upload_bytes if data is None else data
        return pb.UploadHeader(session_id=self.sid, name=name, dims=[2, 2, 2], dtype=pb.DTYPE_UINT8,
                               total_bytes=len(data), crc32c=google_crc32c.value(data))

    # ------------------------------------------------------------ placeholders and bounds
    def resolve(self, msg, rpc: str):
        """Replace the placeholders (@main, @fresh, @unique) and apply the cost bounds, in place."""
        for field, value in msg.ListFields():
            if field.type == field.TYPE_MESSAGE:
                for sub in (value if field.is_repeated else [value]):
                    self.resolve(sub, rpc)
            elif field.type == field.TYPE_STRING and not field.is_repeated:
                if value == "@main" and rpc == "CloseSession":
                    value = "@fresh"  # closing the session everything else uses would end the run
                if value == "@main":
                    setattr(msg, field.name, self.sid)
                elif value == "@fresh":
                    setattr(msg, field.name, self.render.OpenSession(pb.OpenSessionRequest(), timeout=60).session_id)
                elif value == "@unique":
                    setattr(msg, field.name, unique_name())
        d = msg.DESCRIPTOR
        if ("width" in d.fields_by_name and "height" in d.fields_by_name
                and msg.width <= 4096 and msg.height <= 4096 and msg.width * msg.height > 64 * 64):
            msg.height = 1
        for name in ("wait_s", "block_timeout_s"):
            if name in d.fields_by_name:
                v = getattr(msg, name)
                if math.isfinite(v) and v > 0.3:
                    setattr(msg, name, 0.3)
        return msg

    # ------------------------------------------------------------ checks
    def outcome(self, rpc: str, call) -> None:
        """Run call(); record its status; fail on a bad status or a dead server."""
        try:
            call()
            code = grpc.StatusCode.OK
            details = ""
        except grpc.RpcError as err:
            code, details = err.code(), err.details()
        COUNTS[rpc][code.name] += 1
        assert self.srv.proc.poll() is None, f"{rpc}: the server died (exit {self.srv.proc.returncode})"
        assert code not in BAD, f"{rpc} answered {code.name}: {details}"
        assert "Stream removed" not in (details or ""), f"{rpc}: the transport failed: {details}"

    def still_serving(self) -> None:
        assert self.srv.proc.poll() is None
        r = self.health.Check(health_pb2.HealthCheckRequest(service=""), timeout=60)
        assert r.status == health_pb2.HealthCheckResponse.SERVING
        f = self.render.Render(pb.RenderRequest(session_id=self.sid, dataset="shell", params=good_params()),
                               timeout=CALL_TIMEOUT)
        assert f.width == 24 and len(f.data) == 24 * 24 * 4

    def stream_call(self, method, msgs, cancel_after: float | None, max_replies: int):
        """A client or bidirectional stream: send msgs, read up to max_replies answers.
        cancel_after: keep the request stream open and cancel the call after that many
        seconds (a client that goes away mid-stream); None: half-close after msgs, and the
        call must end by itself."""
        done = threading.Event()

        def gen():
            yield from msgs
            if cancel_after is not None:
                done.wait(CALL_TIMEOUT)  # keep the stream open; the cancel ends it

        timer = None
        try:
            if max_replies == 0:  # stream -> unary
                fut = method.future(gen(), timeout=CALL_TIMEOUT)
                if cancel_after is not None:
                    timer = threading.Timer(cancel_after, fut.cancel)
                    timer.start()
                try:
                    fut.result()
                except grpc.FutureCancelledError:
                    pass
                return
            call = method(gen(), timeout=CALL_TIMEOUT)
            if cancel_after is not None:
                timer = threading.Timer(cancel_after, call.cancel)
                timer.start()
            for i, _ in enumerate(call):
                if i + 1 >= max_replies:
                    call.cancel()
                    break
        except grpc.RpcError as err:
            if err.code() != grpc.StatusCode.CANCELLED:
                raise
        finally:
            done.set()
            if timer is not None:
                timer.cancel()


@pytest.fixture(scope="module")
def fz(tmp_path_factory):
    f = Fuzzer(tmp_path_factory.mktemp("fuzz"))
    yield f
    f.ch.close()
    rc = f.srv.stop()
    total = sum(sum(c.values()) for c in COUNTS.values())
    table = "\n".join(f"  {rpc:14s} {sum(c.values()):6d}  {dict(c)}" for rpc, c in sorted(COUNTS.items()))
    print(f"\nfuzzed calls: {total}\n{table}")
    report = os.environ.get("CUBE3_FUZZ_REPORT")
    if report:
        with open(report, "w") as fh:
            json.dump({"examples_per_rpc": EXAMPLES, "total_calls": total,
                       "per_rpc": {k: dict(v) for k, v in COUNTS.items()}, "server_exit": rc}, fh, indent=2)


# ---------------------------------------------------------------- unary rpcs

UNARY = {
    "OpenSession": pb.OpenSessionRequest(client_name="fuzz"),
    "CloseSession": pb.CloseSessionRequest(session_id="@fresh"),
    "LoadVolume": pb.LoadVolumeRequest(session_id="@main", name="@unique", path="ok.vti"),
    "GetDataset": pb.GetDatasetRequest(session_id="@main", name="series"),
    "ListDatasets": pb.ListDatasetsRequest(session_id="@main"),
    "SortCells": pb.SortCellsRequest(session_id="@main", dataset="tet",
                                     camera=pb.Camera(position=[3, 2, 5], focal_point=[0.2, 0.2, 0.2],
                                                      view_up=[0, 1, 0])),
    "Render": pb.RenderRequest(session_id="@main", dataset="shell", params=good_params()),
}


@pytest.mark.parametrize("rpc", sorted(UNARY))
def test_fuzz_unary_rpc(fz, rpc):
    method = getattr(fz.render, rpc)

    @FUZZ
    @given(req=requests(UNARY[rpc]))
    def run(req):
        fz.resolve(req, rpc)
        fz.outcome(rpc, lambda: method(req, timeout=CALL_TIMEOUT))

    run()
    fz.still_serving()


def test_fuzz_render_of_recorded_steps_and_meshes(fz):
    """Render with time_step set and on the mesh and the time series (other code paths)."""
    base = pb.RenderRequest(session_id="@main", dataset="series", params=good_params(2, 8), time_step=1)

    @FUZZ
    @given(req=requests(base), dataset=st.sampled_from(["series", "tet", "vol8"]),
           step=st.one_of(st.none(), st.sampled_from([-1, 0, 2, 3, 2 ** 63 - 1, -(2 ** 63)])))
    def run(req, dataset, step):
        fz.resolve(req, "Render")
        if req.dataset == "series":
            req.dataset = dataset
        if step is None:
            req.ClearField("time_step")
        else:
            req.time_step = step
        fz.outcome("Render", lambda: fz.render.Render(req, timeout=CALL_TIMEOUT))

    run()
    fz.still_serving()


# ---------------------------------------------------------------- client streams


def _chunks(data: bytes, parts: int) -> list[bytes]:
    if not parts:
        return []
    k = max(1, math.ceil(len(data) / parts))
    return [data[i:i + k] for i in range(0, len(data), k)]


def upload(fz, rpc: str, request_type, first, chunks: list[bytes], later: list, cancel: bool) -> None:
    """A fuzzed header, the (possibly truncated or corrupted) data chunks, fuzzed extra
    messages; half-closed, or cancelled mid-stream."""
    fz.resolve(first, rpc)
    for m in later:
        fz.resolve(m, rpc)
    msgs = [first] + [request_type(chunk=c) for c in chunks] + later
    fz.outcome(rpc, lambda: fz.stream_call(getattr(fz.render, rpc), msgs, 0.3 if cancel else None, 0))


def test_fuzz_upload_volume(fz):
    good = pb.UploadVolumeRequest(header=fz.upload_header("@unique"))

    @FUZZ
    @given(first=requests(good), later=st.lists(messages(pb.UploadVolumeRequest.DESCRIPTOR), max_size=3),
           parts=st.integers(0, 4), truncate=st.booleans(), cancel=st.booleans())
    def run(first, later, parts, truncate, cancel):
        data = _chunks(fz.upload_bytes, parts)
        upload(fz, "UploadVolume", pb.UploadVolumeRequest, first, data[:-1] if truncate else data, later, cancel)

    run()
    fz.still_serving()


def test_fuzz_upload_mesh(fz):
    import tempfile

    import pyvista as pv

    with tempfile.TemporaryDirectory() as d:
        grid = pv.UnstructuredGrid(np.array([4, 0, 1, 2, 3]), np.array([10], np.uint8),
                                   np.array(TET.points, float).reshape(-1, 3))
        grid.point_data["scalars"] = np.arange(4.0)
        grid.save(os.path.join(d, "t.vtu"))
        vtu = Path(d, "t.vtu").read_bytes()
    bases = [pb.UploadMeshRequest(header=pb.MeshHeader(session_id="@main", name="@unique",
                                                       format=pb.MESH_FORMAT_ARRAYS, arrays=TET)),
             pb.UploadMeshRequest(header=pb.MeshHeader(session_id="@main", name="@unique", format=pb.MESH_FORMAT_VTU,
                                                       total_bytes=len(vtu), crc32c=google_crc32c.value(vtu)))]

    @FUZZ
    @given(first=st.one_of(*(requests(b) for b in bases)),
           later=st.lists(messages(pb.UploadMeshRequest.DESCRIPTOR), max_size=2),
           parts=st.integers(0, 3), flip=st.integers(-1, len(vtu) - 1), cancel=st.booleans())
    def run(first, later, parts, flip, cancel):
        body = bytearray(vtu)
        if flip >= 0:
            body[flip] ^= 0xFF  # a corrupted file (the crc then fails, unless the header's crc is fuzzed too)
        upload(fz, "UploadMesh", pb.UploadMeshRequest, first, _chunks(bytes(body), parts), later, cancel)

    run()
    fz.still_serving()


def test_fuzz_stream_frames(fz):
    start = pb.StreamRequest(start=pb.StreamStart(session_id="@main", dataset="shell", params=good_params()))
    updates = [pb.StreamRequest(camera=axis_camera(64)), pb.StreamRequest(params=good_params(64, 16)),
               pb.StreamRequest(time=pb.TimeControl(action=pb.TimeControl.SEEK, step=1)),
               pb.StreamRequest(time=pb.TimeControl(action=pb.TimeControl.PLAY, steps_per_second=50, loop=True))]

    @FUZZ
    @given(first=requests(start), dataset=st.sampled_from(["shell", "series", "tet"]),
           later=st.lists(st.one_of(*(requests(u) for u in updates)), max_size=4),
           replies=st.integers(0, 3), cancel=st.booleans())
    def run(first, dataset, later, replies, cancel):
        fz.resolve(first, "StreamFrames")
        if first.WhichOneof("msg") == "start" and first.start.dataset == "shell":
            first.start.dataset = dataset
        for m in later:
            fz.resolve(m, "StreamFrames")
        # Frames flow until the viewer goes: read a few, or cancel after a moment (a still
        # view sends one full-quality frame and then waits for a change).
        fz.outcome("StreamFrames", lambda: fz.stream_call(fz.render.StreamFrames, [first] + later,
                                                          0.2 if cancel else 0.6, max(1, replies)))

    run()
    fz.still_serving()


def test_fuzz_acquire(fz):
    start = apb.AcquireRequest(start=apb.AcquireStart(session_id="@main", dataset="@unique", dims=[2, 2, 2],
                                                      dtype=pb.DTYPE_UINT8))
    slab = apb.AcquireRequest(slab=apb.StepSlab(step=0, z0=0, z1=2, data=bytes(8)))
    half = apb.AcquireRequest(slab=apb.StepSlab(step=1, z0=0, z1=1, data=bytes(4),
                                                crc32c=google_crc32c.value(bytes(4))))

    @FUZZ
    @given(first=requests(start), later=st.lists(st.one_of(requests(slab), requests(half)), max_size=5),
           cancel=st.booleans())
    def run(first, later, cancel):
        fz.resolve(first, "Acquire")
        for m in later:
            fz.resolve(m, "Acquire")
        fz.outcome("Acquire", lambda: fz.stream_call(fz.acq.Acquire, [first] + later, 0.3 if cancel else None,
                                                     10 ** 6))

    run()
    fz.still_serving()


# ---------------------------------------------------------------- bytes that are not protobuf

METHODS = [("/cube3.v1.RenderService/" + m, kind) for m, kind in
           [("OpenSession", "uu"), ("CloseSession", "uu"), ("LoadVolume", "uu"), ("GetDataset", "uu"),
            ("ListDatasets", "uu"), ("SortCells", "uu"), ("Render", "uu"), ("UploadVolume", "su"),
            ("UploadMesh", "su"), ("StreamFrames", "ss")]] + [("/cube3.v1.AcquisitionService/Acquire", "ss")]


def test_fuzz_garbled_bytes_on_every_method(fz):
    """Undecodable request bytes (truncated varints, bad wire types, invalid UTF-8 in strings,
    cut-off valid messages) on every method."""
    valid = {
        "Render": UNARY["Render"], "OpenSession": UNARY["OpenSession"],
        "StreamFrames": pb.StreamRequest(start=pb.StreamStart(session_id=fz.sid, dataset="shell",
                                                              params=good_params())),
        "UploadVolume": pb.UploadVolumeRequest(header=fz.upload_header("g")),
    }
    cut = [m.SerializeToString()[:k] for m in valid.values() for k in (1, 3, 7, 11)]

    @settings(FUZZ, max_examples=max(EXAMPLES, 20))
    @given(method=st.sampled_from(METHODS),
           blobs=st.lists(st.one_of(st.binary(min_size=1, max_size=64), st.sampled_from(cut),
                                    st.sampled_from([b"\x0a\x05\xff\xfe\xfd\xfc\xfb", b"\x08", b"\x0f", b"\xff" * 11,
                                                     b"\x12\x80\x80\x80\x80\x10"])),
                          min_size=1, max_size=3))
    def run(method, blobs):
        name, kind = method
        rpc = "garbled:" + name.rsplit("/", 1)[1]
        if kind == "uu":
            m = fz.ch.unary_unary(name)
            fz.outcome(rpc, lambda: m(blobs[0], timeout=CALL_TIMEOUT))
        elif kind == "su":
            m = fz.ch.stream_unary(name)
            fz.outcome(rpc, lambda: fz.stream_call(m, blobs, None, 0))
        else:
            m = fz.ch.stream_stream(name)
            fz.outcome(rpc, lambda: fz.stream_call(m, blobs, 0.6, 2))

    run()
    fz.still_serving()


def test_found_by_fuzzing_tiny_sample_distance_and_all_zero_steps(fz):
    """Two bugs the fuzzer found, pinned: sample_distance = 1e-9 used to hold the render worker
    for hours (now INVALID_ARGUMENT naming the bound), and an all-zero step used to fail its
    recording (zarr skipped the chunk the recorder then fsynced)."""
    p = good_params()
    p.sample_distance = 1e-9
    with pytest.raises(grpc.RpcError) as err:
        fz.render.Render(pb.RenderRequest(session_id=fz.sid, dataset="shell", params=p), timeout=CALL_TIMEOUT)
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "sample_distance = 1e-09" in err.value.details()
    info = fz.render.GetDataset(pb.GetDatasetRequest(session_id=fz.sid, name="series"), timeout=60)
    assert list(info.recorded_steps)[:3] == [0, 1, 2]
    f = fz.render.Render(pb.RenderRequest(session_id=fz.sid, dataset="series", params=good_params(2, 4), time_step=0),
                         timeout=CALL_TIMEOUT)
    assert f.time_step == 0
