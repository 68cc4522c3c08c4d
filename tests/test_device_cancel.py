"""Render cancellation (cube3.CancelToken): a cancelled render raises cube3.RenderCancelled,
never returns a partial image, stops early (the fast engine skips the remaining tiles) and
leaves the device rendering normally. No wall-clock assertions: how early is read from the
device's tile counters."""
from __future__ import annotations

import threading

import numpy as np
import pytest

import cube3


def _volume(dev, seed=3, n=48):
    data = np.random.default_rng(seed).random((n, n, n), dtype=np.float32)
    return dev.load_volume(data, scalar_range=(0.0, 1.0))


def _tf():
    return cube3.TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (1, 0.05)])


@pytest.mark.parametrize("engine", ["fast", "sim"])
def test_cancel_before_start_raises_at_once(engine):
    dev = cube3.Device(engine, threads=2)
    vol = _volume(dev, n=16)
    cam = cube3.Camera.framing(vol.bounds, azimuth=20)
    tok = cube3.CancelToken()
    assert not tok.cancelled
    tok.cancel()
    tok.cancel()  # idempotent
    assert tok.cancelled and "True" in repr(tok)
    with pytest.raises(cube3.RenderCancelled):
        dev.render(vol, cam, 32, 24, transfer_function=_tf(), cancel=tok)
    # A fresh token (and none) renders as before.
    a = dev.render(vol, cam, 32, 24, transfer_function=_tf(), cancel=cube3.CancelToken())
    b = cube3.Device(engine, threads=2).render(vol, cam, 32, 24, transfer_function=_tf())
    np.testing.assert_array_equal(a, b)


def test_cancel_must_be_a_token():
    dev = cube3.Device("fast", threads=1)
    vol = _volume(dev, n=8)
    with pytest.raises(TypeError, match=r"cancel must be a cube3\.CancelToken"):
        dev.render(vol, cube3.Camera.framing(vol.bounds), 8, 8, cancel=True)


def test_cancel_from_another_thread_stops_a_big_render_between_tiles():
    dev = cube3.Device("fast", threads=2)
    vol = _volume(dev)
    cam = cube3.Camera.framing(vol.bounds, azimuth=35, elevation=15)
    tok = cube3.CancelToken()
    # 4096^2 rays at a quarter-voxel step: seconds of work; it is cancelled well before the end.
    canceller = threading.Timer(0.2, tok.cancel)
    canceller.start()
    try:
        with pytest.raises(cube3.RenderCancelled):
            dev.render(vol, cam, 4096, 4096, transfer_function=_tf(), sample_distance=0.25, cancel=tok)
    finally:
        canceller.cancel()
    st = dev.stats()
    assert st["cancelled"] == 1
    assert st["tiles"] == 256 * 256
    assert st["tiles_rendered"] < st["tiles"], st  # stopped early: the remaining tiles skipped
    # The device renders normally afterwards, exactly as a fresh one.
    a = dev.render(vol, cam, 96, 64, transfer_function=_tf())
    assert "cancelled" not in dev.stats() and dev.stats()["tiles_rendered"] == dev.stats()["tiles"]
    b = cube3.Device("fast", threads=2).render(vol, cam, 96, 64, transfer_function=_tf())
    np.testing.assert_array_equal(a, b)


def test_a_token_cancelled_after_the_render_does_not_affect_it():
    dev = cube3.Device("fast", threads=2)
    vol = _volume(dev, n=16)
    cam = cube3.Camera.framing(vol.bounds)
    tok = cube3.CancelToken()
    img = dev.render(vol, cam, 16, 16, transfer_function=_tf(), cancel=tok)
    tok.cancel()
    assert img.shape == (16, 16, 4) and np.isfinite(img).all()
