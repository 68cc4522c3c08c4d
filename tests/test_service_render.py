"""The render service over localhost: sessions, upload, Render, and bad requests with their status codes.

One real `cube3 serve` subprocess serves the whole module; after every bad request the
server must still render.
"""
import functools
import json
import subprocess

import grpc
import numpy as np
import pytest

import cube3
from conftest import ServerProcess, find_tool
from cube3_client import Client
from cube3_wire.encode import render_params
from cube3_wire.v1 import render_pb2 as pb, render_pb2_grpc

GRPCURL = find_tool("grpcurl")


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    data_root = tmp_path_factory.mktemp("data")
    np.save(data_root / "not_a_volume.npy", np.zeros(3))
    s = ServerProcess("--max-session-mb", "1", "--data-root", str(data_root))
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(srv):
    with Client(srv.address) as c:
        c.wait_ready()
        yield c


@pytest.fixture(scope="module")
def stub(srv):
    with grpc.insecure_channel(srv.address) as ch:
        yield render_pb2_grpc.RenderServiceStub(ch)


def axis_camera(n: int) -> cube3.Camera:
    """Parallel view down -z whose pixel centres fall on voxel centres of an n^2 x-y grid."""
    c = (n - 1) / 2
    return cube3.Camera(position=(c, c, 10 * n), focal_point=(c, c, c), view_up=(0, 1, 0),
                        parallel_projection=True, parallel_scale=n / 2)


def test_render_of_an_upload_matches_numpy_max(client):
    """MIP with a grey ramp over [0, 255] of an axis-aligned view is numpy's max along z."""
    rng = np.random.default_rng()
    n = 32
    vol = rng.integers(0, 256, size=(n, n, n), dtype=np.uint8)
    client.upload_volume("mip32", vol, scalar_range=(0, 255), chunk_bytes=3000)
    frame = client.render("mip32", axis_camera(n), n, n, mode="mip",
                          transfer_function=cube3.TransferFunction.grey_ramp(range=(0, 255)), encoding="rgba8")
    img = frame.image()
    expect = np.flipud(vol.max(axis=0))  # row 0 at the top is y = n - 1
    err = np.abs(img[..., 0].astype(int) - expect.astype(int)).max()
    assert err <= 1, f"max error {err} of 255 (bound: 1 LSB of rounding)"
    assert frame.time_step == -1 and frame.sequence == 1 and frame.render_ms > 0


def test_the_default_transfer_function_shows_something_in_every_mode(client):
    """No transfer function on the wire: the mode's default preset, as every front end draws it
    (mr-brain for composite: the shell with a clear background, never an opaque box)."""
    from cube3 import vocabulary as voc

    rng = np.random.default_rng()
    z, y, x = np.mgrid[:24, :24, :24] / 23 - 0.5
    noisy = (np.exp(-((np.sqrt(x * x + y * y + z * z) - 0.3) ** 2) / 0.003) * 50000
             + rng.integers(3000, 4000, (24, 24, 24))).astype(np.uint16)  # the background is not the minimum
    client.upload_volume("default-tf", noisy)
    cam = cube3.Camera.framing((0, 23, 0, 23, 0, 23), azimuth=30, elevation=20)
    for mode in voc.MODES:
        got = client.render("default-tf", cam, 48, 48, mode=mode, encoding="rgba8").image()
        named = client.render("default-tf", cam, 48, 48, mode=mode, encoding="rgba8",
                              transfer_function=voc.default_preset(mode)).image()
        assert np.array_equal(got, named), mode
        if mode in ("composite", "first_opaque"):
            assert got[..., 3].max() > 50, f"{mode}: nothing drawn"
            assert (got[..., 3] < 5).mean() > 0.25, f"{mode}: the background is not clear"


@pytest.mark.parametrize("encoding", ["rgba8", "png", "jpeg", "exr_float", "exr_half"])
def test_every_encoding_decodes(client, encoding):
    cam = cube3.Camera.framing((0, 63, 0, 63, 0, 63), azimuth=20, elevation=10)
    f = client.render("shell", cam, 48, 40, encoding=encoding, quality=70, transfer_function="ramp")
    img = f.image()
    assert img.shape[:2] == (40, 48) and f.format == encoding
    assert f.quality == (70 if encoding == "jpeg" else 0)
    assert float(np.asarray(img, dtype=np.float32).max()) > 0


def bad(call, code):
    with pytest.raises(grpc.RpcError) as err:
        call()
    assert err.value.code() == code, err.value.details()
    return err.value.details()


def still_serving(client):
    f = client.render("shell", cube3.Camera.framing((0, 63, 0, 63, 0, 63)), 16, 16)
    assert f.width == 16


def test_dims_not_matching_bytes(stub, client):
    vol = np.zeros((8, 8, 8), np.uint8)
    msg = bad(lambda: client.upload_volume("d1", vol, total_bytes=500), grpc.StatusCode.INVALID_ARGUMENT)
    assert "total_bytes" in msg
    # A consistent header, but the stream carries fewer bytes than it promised.
    hdr = pb.UploadHeader(session_id=client.session_id, name="d1", dims=[8, 8, 8], dtype=pb.DTYPE_UINT8,
                          total_bytes=512)
    reqs = iter([pb.UploadVolumeRequest(header=hdr), pb.UploadVolumeRequest(chunk=bytes(256))])
    msg = bad(lambda: stub.UploadVolume(reqs, timeout=10), grpc.StatusCode.INVALID_ARGUMENT)
    assert "256 of header.total_bytes = 512" in msg
    bad_checksum = bad(lambda: client.upload_volume("d1", vol, crc32c=1), grpc.StatusCode.INVALID_ARGUMENT)
    assert "crc32c" in bad_checksum
    bad(lambda: client.get_dataset("d1"), grpc.StatusCode.NOT_FOUND)  # nothing partial was kept
    still_serving(client)


def test_unknown_session(stub, client):
    req = pb.RenderRequest(session_id="no-such-session", dataset="shell",
                           params=render_params(cube3.Camera(), 8, 8))
    msg = bad(lambda: stub.Render(req, timeout=10), grpc.StatusCode.NOT_FOUND)
    assert "no-such-session" in msg
    bad(lambda: stub.CloseSession(pb.CloseSessionRequest(session_id="x"), timeout=10), grpc.StatusCode.NOT_FOUND)
    still_serving(client)


def test_unknown_dataset(client):
    bad(lambda: client.render("nothing-here", cube3.Camera(), 8, 8), grpc.StatusCode.NOT_FOUND)


def test_oversize_upload(client):
    # Above the session's byte limit (--max-session-mb 1).
    big = np.zeros((128, 128, 128), np.uint8)  # 2 MiB
    msg = bad(lambda: client.upload_volume("big", big), grpc.StatusCode.RESOURCE_EXHAUSTED)
    assert "max_session_bytes" in msg
    # A single message above the receive limit (one chunk + 64 KiB).
    small = np.zeros((64, 64, 64), np.uint8)  # 256 KiB: within the session limit
    limit = client.aio.limits.max_chunk_bytes
    with grpc.insecure_channel(client.aio.address, options=[("grpc.max_send_message_length", 64 << 20)]) as ch:
        s = render_pb2_grpc.RenderServiceStub(ch)
        sid = s.OpenSession(pb.OpenSessionRequest(), timeout=10).session_id
        hdr = pb.UploadHeader(session_id=sid, name="huge", dims=[64, 64, 1280], dtype=pb.DTYPE_UINT8,
                              total_bytes=64 * 64 * 1280)
        chunk = bytes(limit + 128 * 1024)
        reqs = iter([pb.UploadVolumeRequest(header=hdr), pb.UploadVolumeRequest(chunk=chunk)])
        bad(lambda: s.UploadVolume(reqs, timeout=20), grpc.StatusCode.RESOURCE_EXHAUSTED)
    client.upload_volume("small", small)
    still_serving(client)


def test_enum_out_of_range(stub, client):
    sid = client.session_id
    for field, value in (("mode", 42), ("gradient", 9)):
        params = render_params(cube3.Camera(), 8, 8)
        setattr(params, field, value)
        render = functools.partial(stub.Render, pb.RenderRequest(session_id=sid, dataset="shell", params=params),
                                   timeout=10)
        msg = bad(render, grpc.StatusCode.INVALID_ARGUMENT)
        assert f"params.{field} = {value}" in msg
    params = render_params(cube3.Camera(), 8, 8)
    params.encoding.format = 99
    bad(lambda: stub.Render(pb.RenderRequest(session_id=sid, dataset="shell", params=params), timeout=10),
        grpc.StatusCode.INVALID_ARGUMENT)
    still_serving(client)


def test_nan_camera(stub, client):
    params = render_params(cube3.Camera(), 8, 8)
    params.camera.position[1] = float("nan")
    msg = bad(lambda: stub.Render(pb.RenderRequest(session_id=client.session_id, dataset="shell", params=params),
                                  timeout=10), grpc.StatusCode.INVALID_ARGUMENT)
    assert "camera.position" in msg and "not finite" in msg
    params = render_params(cube3.Camera(), 8, 8)
    params.camera.view_angle = float("inf")
    bad(lambda: stub.Render(pb.RenderRequest(session_id=client.session_id, dataset="shell", params=params),
                            timeout=10), grpc.StatusCode.INVALID_ARGUMENT)
    still_serving(client)


def test_non_increasing_transfer_function(stub, client):
    params = render_params(cube3.Camera(), 8, 8)
    params.transfer_function.opacity.add(x=0.5, a=0.1)
    params.transfer_function.opacity.add(x=0.5, a=0.9)
    msg = bad(lambda: stub.Render(pb.RenderRequest(session_id=client.session_id, dataset="shell", params=params),
                                  timeout=10), grpc.StatusCode.INVALID_ARGUMENT)
    assert "transfer_function" in msg and "increase" in msg
    still_serving(client)


def test_bad_image_size_and_missing_camera(stub, client):
    sid = client.session_id
    params = render_params(cube3.Camera(), 0, 8)
    bad(lambda: stub.Render(pb.RenderRequest(session_id=sid, dataset="shell", params=params), timeout=10),
        grpc.StatusCode.INVALID_ARGUMENT)
    bad(lambda: stub.Render(pb.RenderRequest(session_id=sid, dataset="shell"), timeout=10),
        grpc.StatusCode.INVALID_ARGUMENT)
    still_serving(client)


def test_load_path_is_confined_to_the_data_root(client):
    bad(lambda: client.load_volume("escape", "../../etc/passwd"), grpc.StatusCode.PERMISSION_DENIED)
    bad(lambda: client.load_volume("abs", "/etc/passwd"), grpc.StatusCode.PERMISSION_DENIED)
    bad(lambda: client.load_volume("missing", "nope.vti"), grpc.StatusCode.NOT_FOUND)
    bad(lambda: client.load_volume("junk", "not_a_volume.npy"), grpc.StatusCode.INVALID_ARGUMENT)
    still_serving(client)


def test_session_limit_and_idle_timeout():
    srv = ServerProcess("--max-sessions", "2", "--idle-timeout", "0.5")
    try:
        with grpc.insecure_channel(srv.address) as ch:
            s = render_pb2_grpc.RenderServiceStub(ch)
            a = s.OpenSession(pb.OpenSessionRequest(), timeout=10).session_id
            s.OpenSession(pb.OpenSessionRequest(), timeout=10)
            bad(lambda: s.OpenSession(pb.OpenSessionRequest(), timeout=10), grpc.StatusCode.RESOURCE_EXHAUSTED)
            import time

            time.sleep(1.5)  # both sessions idle out
            msg = bad(lambda: s.GetDataset(pb.GetDatasetRequest(session_id=a, name="shell"), timeout=10),
                      grpc.StatusCode.RESOURCE_EXHAUSTED)
            assert "idle" in msg
            s.OpenSession(pb.OpenSessionRequest(), timeout=10)  # room again
    finally:
        srv.stop()


@pytest.mark.skipif(GRPCURL is None, reason="grpcurl not installed (make tools)")
def test_grpcurl_renders_a_frame_through_reflection(srv):
    def call(method, body):
        r = subprocess.run([GRPCURL, "-plaintext", "-d", json.dumps(body), srv.address, method],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        return json.loads(r.stdout)

    sid = call("cube3.v1.RenderService/OpenSession", {"client_name": "grpcurl"})["sessionId"]  # proto3 JSON names
    frame = call("cube3.v1.RenderService/Render", {
        "session_id": sid, "dataset": "shell",
        "params": {"camera": {"position": [31.5, 31.5, 250], "focal_point": [31.5, 31.5, 31.5], "view_up": [0, 1, 0]},
                   "width": 32, "height": 24, "mode": "MODE_MIP", "encoding": {"format": "FORMAT_RGBA8"}}})
    import base64

    pixels = np.frombuffer(base64.b64decode(frame["data"]), np.uint8).reshape(24, 32, 4)
    assert frame["width"] == 32 and frame["format"] == "FORMAT_RGBA8"
    assert pixels[12, 16, 0] > 100  # the shell's bright centre


def test_checksum_fields_are_optional_and_zero_is_a_value(stub, client):
    """Absent: not checked; present, 0 included: checked (one rule for every checksum field)."""
    vol = np.full((4, 4, 4), 7, np.uint8)
    client.list_datasets()  # the client's session is open
    sid = client._async.session_id

    def upload(name, **crc):
        hdr = pb.UploadHeader(session_id=sid, name=name, dims=[4, 4, 4], dtype=pb.DTYPE_UINT8, total_bytes=64, **crc)
        parts = [pb.UploadVolumeRequest(header=hdr), pb.UploadVolumeRequest(chunk=vol.tobytes())]
        return stub.UploadVolume(iter(parts))

    assert list(upload("no-crc").dims) == [4, 4, 4]
    with pytest.raises(grpc.RpcError) as e:
        upload("zero-crc", crc32c=0)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "header.crc32c = 0x00000000" in e.value.details()
