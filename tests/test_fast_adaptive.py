"""The fast engine's adaptive step (CUBE3_FAST_ADAPTIVE = on | off; docs/fast_engine.md, "Fewer
samples: adaptive step (issue 16)") against the float64 reference, on and off.

Fresh random inputs each run: a smooth volume with a transfer function nearly constant over part
of its range, a label volume (constant regions, the frog's kind) and white noise. On and off both
keep the fast engine's bound (45 dB, median of 5 draws); on the label and (unshaded) smooth
volumes `on` takes fewer samples; on white noise no brick qualifies and `on` is `off` bit for bit.
Shaded label volumes are compared with `off` (60 dB) instead of the reference: in a one-value
region the reference's float64 central difference is rounding noise (about 1e-17, of random
direction), so its diffuse term there is noise too (`off` itself: 19-33 dB on 8 draws); the
C++ exact caster's gradient is 0 there, and raycast_test.cpp's RaycastAdaptive holds them to it.
"""
import numpy as np
import pytest

from cube3 import Device, TransferFunction
from cube3.reference import psnr, render_reference
from draws import assert_draws
from test_reference_agreement import BOUND_DB, random_camera, random_tf

W, H = 48, 40


def case(rng, kind):
    """(uint16 data, transfer function) of one kind."""
    shape = tuple(int(v) for v in rng.integers(40, 60, size=3))
    zz, yy, xx = np.indices(shape, dtype=np.float64)
    if kind == "smooth":
        w = rng.uniform(0.03, 0.1, size=3)
        field = 0.5 + 0.25 * np.sin(w[0] * xx + rng.uniform(0, 6)) * np.cos(w[1] * yy) + 0.2 * np.sin(w[2] * zz)
        u1, a = float(rng.uniform(0.25, 0.45)), float(rng.uniform(0.05, 0.5))
        tf = TransferFunction(color=[(0, *rng.random(3)), (u1, 0.2, 0.6, 0.9), (1, 0.2, 0.6, 0.9)],
                              opacity=[(0, 0), (u1 - 0.2, a / 2), (u1, a), (1, a * 1.0005)])
    elif kind == "labels":
        c = rng.uniform(0.2, 0.8, 3) * np.array(shape)
        levels = rng.integers(0, 17, size=5) / 16
        field = levels[(xx >= c[2]).astype(int) + 2 * (zz >= c[0]).astype(int)]
        r = rng.uniform(4, 12)
        field = np.where((zz - c[0]) ** 2 + (yy - c[1]) ** 2 + (xx - c[2]) ** 2 < r * r, levels[4], field)
        tf = random_tf(rng)
    else:
        field = rng.random(shape)
        tf = random_tf(rng)
    return (field * 65535).astype(np.uint16), tf


def render_on_off(monkeypatch, dev, vol, cam, kw):
    out = {}
    for how in ("on", "off"):
        monkeypatch.setenv("CUBE3_FAST_ADAPTIVE", how)
        out[how] = (dev.render(vol, cam, W, H, **kw), dev.stats()["samples"])
    return out


@pytest.mark.parametrize("shading", [False, True])
@pytest.mark.parametrize("kind", ["smooth", "labels", "noise"])
def test_adaptive_on_and_off_match_the_reference(monkeypatch, kind, shading):
    fewer = kind == "labels" or (kind == "smooth" and not shading)  # shading takes one-value bricks only
    ratios = []

    def draw(rng):
        data, tf = case(rng, kind)
        spacing = tuple(float(v) for v in rng.uniform(0.5, 2.0, size=3))
        dev = Device(engine="fast")
        vol = dev.load_volume(data, spacing=spacing)
        kw = dict(mode="composite", transfer_function=tf, shading=shading,
                  sample_distance=float(min(spacing) * rng.uniform(0.4, 1.2)))
        cam = random_camera(rng, vol.bounds, bool(rng.integers(2)))
        got = render_on_off(monkeypatch, dev, vol, cam, kw)
        (on, s_on), (off, s_off) = got["on"], got["off"]
        ref = off if kind == "labels" and shading else render_reference(data, cam, W, H, spacing=spacing, **kw)
        p_on, p_off = psnr(on, ref), psnr(off, ref)
        what = f"{kind} {data.shape} shading={shading} on {p_on:.1f} dB off {p_off:.1f} dB samples {s_on}/{s_off}"
        assert p_off >= BOUND_DB["fast"]["composite"][int(shading)] - 15, what
        if fewer:
            assert s_on <= s_off, what
            ratios.append(s_on / s_off)
        else:
            assert np.array_equal(on, off) and s_on == s_off, what
        return p_on, what

    bound = 60.0 if kind == "labels" and shading else BOUND_DB["fast"]["composite"][int(shading)]
    assert_draws(draw, bound, f"fast adaptive on, {kind}, shading={shading}")
    if fewer:
        assert min(ratios) < 1, ratios  # some draw took double steps


def test_a_bad_switch_value_is_rejected(monkeypatch):
    dev = Device(engine="fast")
    data, tf = case(np.random.default_rng(), "labels")
    vol = dev.load_volume(data)
    monkeypatch.setenv("CUBE3_FAST_ADAPTIVE", "sometimes")
    with pytest.raises(ValueError, match="CUBE3_FAST_ADAPTIVE"):
        dev.render(vol, random_camera(np.random.default_rng(), vol.bounds, False), 8, 8, transfer_function=tf)


def test_kept_tables_follow_colour_sample_distance_and_switch(monkeypatch):
    """Frame::smooth depends on the colours and the sample distance too: one device rendering a
    sequence that changes only the colours, only the sample distance or only the switch gives
    what a fresh device gives, bit for bit (a smooth volume whose bricks qualify or not by colour)."""
    rng = np.random.default_rng()
    shape = tuple(int(v) for v in rng.integers(40, 60, size=3))
    zz, yy, xx = np.indices(shape, dtype=np.float64)
    # A ramp along x with a ripple: u above 0.4 over about two thirds of the volume, in one piece.
    field = 0.15 + 0.8 * xx / shape[2] + 0.03 * np.sin(0.2 * yy + rng.uniform(0, 6)) * np.cos(0.15 * zz)
    data = (field * 65535).astype(np.uint16)
    opacity = [(0, 0), (0.2, 0.1), (0.4, 0.3), (1, 0.3)]
    flat = TransferFunction(color=[(0, 1, 0, 0), (0.4, 0.2, 0.6, 0.9), (1, 0.2, 0.6, 0.9)], opacity=opacity)
    saw = [(0.4, 0.2, 0.6, 0.9), (0.6, 0.9, 0.1, 0.2), (0.8, 0.2, 0.6, 0.9), (1, 0.9, 0.1, 0.2)]
    ramp = TransferFunction(color=[(0, 1, 0, 0), *saw], opacity=opacity)
    dev = Device(engine="fast")
    vol = dev.load_volume(data)
    steps = [(flat, 1.0, "on"), (ramp, 1.0, "on"), (flat, 1.0, "on"), (flat, 0.7, "on"), (flat, 0.7, "off"),
             (flat, 0.7, "on")]
    cam = random_camera(rng, vol.bounds, False)  # one view: the sample counts compare
    samples = []
    for i, (tf, dt, how) in enumerate(steps):
        monkeypatch.setenv("CUBE3_FAST_ADAPTIVE", how)
        kw = dict(transfer_function=tf, sample_distance=dt)
        img = dev.render(vol, cam, 32, 28, **kw)
        samples.append(dev.stats()["samples"])
        fresh = Device(engine="fast")
        assert np.array_equal(img, fresh.render(fresh.load_volume(data), cam, 32, 28, **kw)), (i, how, samples)
    # The flat colours let bricks above u = 0.4 qualify, the saw-tooth ramp does not; off takes
    # every sample.
    assert samples[1] > samples[0] and samples[4] > samples[5], samples
