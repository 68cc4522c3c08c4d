"""Oriented volumes over the wire, against a real `cube3 serve`: an upload with a direction and
a patient frame, a data-root NIfTI, and a 4D series, each described back in DatasetInfo and
rendered as the embedded device renders them; a sheared upload too, a degenerate one refused
naming the field; the built-in head in RAS."""
from types import SimpleNamespace

import grpc
import nibabel as nib
import numpy as np
import pytest

import cube3
from conftest import ServerProcess
from cube3 import io
from cube3.camera import default_view
from cube3.reference import psnr
from cube3_app.options import orbit_camera
from cube3_client import Client
from cube3_wire.decode import dataset_bounds
from test_orientation import anatomy, oblique, ras_image, stored_as

SIZE = (48, 40)


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    nib.save(oblique(stored_as(ras_image(), "LPI")), str(root / "oblique.nii.gz"))
    s = ServerProcess("--data-root", str(root))
    s.root = root
    yield s
    s.stop()


@pytest.fixture(scope="module")
def client(srv):
    with Client(srv.address) as c:
        c.wait_ready()
        yield c


def local_render(vf, camera, mode="mip"):
    dev = cube3.Device()
    vol = dev.load_volume(vf.data, spacing=vf.spacing, origin=vf.origin, direction=vf.direction)
    tf = cube3.TransferFunction.grey_ramp(range=vol.scalar_range)
    return dev.render(vol, camera, *SIZE, mode=mode, transfer_function=tf)


def remote_render(client, name, camera, scalar_range, mode="mip", **kw):
    tf = cube3.TransferFunction.grey_ramp(range=scalar_range)
    f = client.render(name, camera, *SIZE, mode=mode, transfer_function=tf, encoding="exr_float", **kw)
    return f.image().astype(np.float32)


def test_an_upload_keeps_its_direction_and_renders_as_the_device(client, srv):
    vf = io.load(srv.root / "oblique.nii.gz")
    info = client.upload_volume("oblique-up", vf.data, spacing=vf.spacing, origin=vf.origin,
                                direction=vf.direction, patient_frame=vf.patient_frame)
    np.testing.assert_allclose(info.direction, vf.direction, atol=1e-12)
    assert info.patient_frame == "RAS"
    np.testing.assert_allclose(dataset_bounds(info), vf.bounds, atol=1e-9)
    cam = orbit_camera(dataset_bounds(info), 30, 10, view=default_view(info.patient_frame))
    got = remote_render(client, "oblique-up", cam, (info.scalar_min, info.scalar_max))
    want = local_render(vf, cam)
    assert want[..., 3].max() > 0.3
    assert psnr(got, want) >= 60.0


def test_a_data_root_file_keeps_its_orientation(client, srv):
    info = client.load_volume("oblique-file", "oblique.nii.gz")
    vf = io.load(srv.root / "oblique.nii.gz")
    np.testing.assert_allclose(info.direction, vf.direction, atol=1e-12)
    assert info.patient_frame == "RAS"
    cam = orbit_camera(dataset_bounds(info), -40, 20, view="left")
    assert psnr(remote_render(client, "oblique-file", cam, (info.scalar_min, info.scalar_max)),
                local_render(vf, cam)) >= 60.0


def test_a_series_keeps_its_direction(client, srv):
    vf = io.load(srv.root / "oblique.nii.gz")
    with client.acquire("oblique-series", vf.data.shape, vf.data.dtype, spacing=vf.spacing, origin=vf.origin,
                        direction=vf.direction, patient_frame="RAS", scalar_range=(0.0, 60000.0)) as acq:
        acq.send_step(acq.ready.next_step, vf.data)
        acq.next_ack()
    info = client.get_dataset("oblique-series")
    np.testing.assert_allclose(info.direction, vf.direction, atol=1e-12)
    assert info.patient_frame == "RAS" and info.time_series
    cam = orbit_camera(dataset_bounds(info), 10, 10, view="anterior")
    dev = cube3.Device()
    vol = dev.load_volume(vf.data, spacing=vf.spacing, origin=vf.origin, direction=vf.direction)
    want = dev.render(vol, cam, *SIZE, mode="mip", transfer_function=cube3.TransferFunction.grey_ramp(range=(0, 60000)))
    for step in (None, info.recorded_steps[-1]):  # live, and read back from the recording
        got = remote_render(client, "oblique-series", cam, (0.0, 60000.0), time_step=step)
        assert psnr(got, want) >= 60.0, step


def test_a_sheared_upload_renders_as_the_device_and_a_degenerate_one_is_refused(client):
    d = np.eye(3)
    d[:, 2] = [0.0, np.sin(np.radians(12)), np.cos(np.radians(12))]  # z tilted 12 degrees towards y: a gantry tilt
    vf = SimpleNamespace(data=np.ascontiguousarray(anatomy().transpose(2, 1, 0)), spacing=(0.9, 1.1, 1.4),
                         origin=(-12.0, -8.0, 4.0), direction=d)
    info = client.upload_volume("sheared", vf.data, spacing=vf.spacing, origin=vf.origin, direction=d)
    np.testing.assert_allclose(np.reshape(info.direction, (3, 3)), d, atol=1e-12)
    cam = orbit_camera(dataset_bounds(info), 30, 10, view="anterior")
    got = remote_render(client, "sheared", cam, (info.scalar_min, info.scalar_max))
    want = local_render(vf, cam)
    assert want[..., 3].max() > 0.3
    assert psnr(got, want) >= 60.0
    d[:, 2] = [0.0, np.sin(np.radians(80)), np.cos(np.radians(80))]
    with pytest.raises(grpc.RpcError) as e:
        client.upload_volume("degenerate", np.zeros((4, 4, 4), np.uint8), direction=d)
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert "header.direction: axes y and z meet at 10.000 degrees" in e.value.details()
    with pytest.raises(grpc.RpcError) as e:
        client.upload_volume("lps", np.zeros((4, 4, 4), np.uint8), patient_frame="LPS")
    assert e.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "header.patient_frame" in e.value.details()
    with pytest.raises(grpc.RpcError):
        client.get_dataset("degenerate")  # nothing was kept


def test_the_built_in_head_is_in_a_patient_frame(client):
    info = client.get_dataset("head")
    assert info.patient_frame == "RAS" and list(info.dims) == [128, 128, 128]
    cam = orbit_camera(dataset_bounds(info), view=default_view(info.patient_frame))
    np.testing.assert_allclose(cam.view_up, (0, 0, 1), atol=1e-12)  # superior up, seen from the front
    front = remote_render(client, "head", cam, (0.0, 1.0))
    side = remote_render(client, "head", cam.orbit(azimuth=90), (0.0, 1.0))
    assert front[..., 3].max() > 0.5 and psnr(front, side) < 30.0, "turning the head shows"
