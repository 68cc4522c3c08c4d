"""Committed render parameters (ANARI-style): a frame with the same camera, transfer function
and options reuses the checked register block and the device's tables, and any change is
seen. Every image is compared with a fresh device's, which has nothing to reuse."""
import numpy as np
import pytest

import cube3


@pytest.fixture
def scene():
    rng = np.random.default_rng()
    data = (rng.random((24, 20, 16)) * 60000).astype(np.uint16)
    return data, cube3.Camera.framing((0, 15, 0, 19, 0, 23), azimuth=float(rng.uniform(0, 360)), elevation=25)


def fresh(data, camera, **kw):
    dev = cube3.Device(threads=1)
    return dev.render(dev.load_volume(data), camera, 32, 24, **kw)


def test_the_same_arguments_reuse_the_committed_request(scene):
    data, cam = scene
    dev = cube3.Device(threads=1)
    vol = dev.load_volume(data)
    tf = cube3.TransferFunction(opacity=[(0, 0), (1, 0.4)])
    first = dev.render(vol, cam, 32, 24, transfer_function=tf)
    committed = dev._committed[1]
    again = dev.render(vol, cam, 32, 24, transfer_function=tf)
    assert dev._committed[1] is committed, "the same arguments built a new request"
    assert np.array_equal(first, again)
    assert np.array_equal(first, fresh(data, cam, transfer_function=tf))


@pytest.mark.parametrize("mode", ["composite", "mip", "first_opaque"])
def test_every_change_is_seen(scene, mode):
    """Transfer functions, sample distances, shading, cameras and ranges alternate; each frame
    equals a fresh device's frame of the same arguments (the LUTs and skip tables follow)."""
    data, cam = scene
    dev = cube3.Device(threads=1)
    vol = dev.load_volume(data)
    a = cube3.TransferFunction(opacity=[(0, 0), (1, 0.4)])
    b = cube3.TransferFunction(color=[(0, 1, 0, 0), (1, 0, 0, 1)], opacity=[(0, 0.6), (0.5, 0), (1, 0.9)])
    turned = cam.orbit(azimuth=40)
    cases = [dict(transfer_function=a), dict(transfer_function=b), dict(transfer_function=a),
             dict(transfer_function=a, sample_distance=0.5), dict(transfer_function=a),
             dict(transfer_function=b, shading=cube3.Shading(specular=0.6, specular_power=40.0)),
             dict(transfer_function=b, shading=True), dict(transfer_function=b, camera=turned),
             dict(transfer_function=b)]
    for kw in cases:
        kw = dict(kw)
        camera = kw.pop("camera", cam)
        got = dev.render(vol, camera, 32, 24, mode=mode, **kw)
        assert np.array_equal(got, fresh(data, camera, mode=mode, **kw)), kw
    # the volume's range is read each frame: a new range is a new classification
    vol.scalar_range = (0.0, 30000.0)
    got = dev.render(vol, cam, 32, 24, mode=mode, transfer_function=a)
    ref = cube3.Device(threads=1)
    want = ref.render(ref.load_volume(data, scalar_range=(0.0, 30000.0)), cam, 32, 24, mode=mode,
                      transfer_function=a)
    assert np.array_equal(got, want)
