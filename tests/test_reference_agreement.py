"""Engines against the float64 reference (cube3.reference) on fresh random inputs.

Bounds per mode are stated here.
The sim engine renders through the Cube-3 pipeline (16-bit words, 7-bit TRILIN weights,
PRP lattice rays and the 2D transformation onto the image, ABC-shader gradients from
neighbouring rays), so on these white-noise volumes -- the worst case for a resampled
image -- its bounds are lower; tests/test_sim_agreement.py states the bounds on smooth data.
"""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.reference import psnr, render_reference
from draws import assert_draws

MODES = ["composite", "mip", "minip", "xray", "depth_cue", "first_opaque"]
# PSNR bound (dB) per engine and mode: (without shading, with shading).
BOUND_DB = {
    # The fast engine computes in float with LUT classification and early ray termination
    # at opacity 0.995 (it alone changes a channel by <= 0.005: >= 46 dB); 45 dB is its bound.
    # One draw in about 8,000 lost it (38.6 dB once, in CI, minip, a 7x16x6 volume in
    # perspective; 28.6 dB once, fast depth_cue float32, parallel): a ray passing within the face
    # tolerance outside a box edge, which cube3::intersect_box lets graze the edge (one sample in
    # every engine) and the reference missed (none), one pixel (two, point-symmetric, in a parallel
    # view). The reference now takes intersect_box's rule (cube3.reference.box_interval;
    # test_ray_grazing_an_edge_has_the_engines_sample): 0 of 60,000 depth_cue float32 draws lose it.
    # The median of 5 draws stays.
    "fast": dict.fromkeys(MODES, (45.0, 45.0)),
    # On 600 random cases (40 x 32 images) the measured minima were composite 34.0 / 22.4
    # (shaded), mip 31.3, minip 25.5, xray 27.6, depth_cue 28.8, first_opaque 17.6 dB
    # (5th percentiles 35.0 / 23.5, 32.6, 32.0, 29.0, 31.0, 20.3); the bounds leave about
    # 4 dB below the minima for fresh draws; since one fresh draw still fell under them now
    # and then, they hold for the median of 5 draws (tests/draws.py). The outliers are silhouettes seen nearly
    # edge-on: the 2D transformation interpolates lattice rays whose path length through
    # the box changes steeply there. Shading differs most because the ABC gradient stencil
    # (neighbouring rays) is not the reference's axis-aligned central difference, and
    # first_opaque is a threshold, so one 7-bit weight can flip a pixel.
    "sim": {"composite": (30.0, 18.0), "mip": (27.0, 27.0), "minip": (21.0, 21.0), "xray": (23.0, 23.0),
            "depth_cue": (24.0, 24.0), "first_opaque": (13.0, 13.0)},
}


def random_case(rng, dtype):
    shape = tuple(int(v) for v in rng.integers(6, 20, size=3))
    hi = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0}[dtype]
    data = (rng.random(shape) * hi).astype(dtype)
    spacing = tuple(float(v) for v in rng.uniform(0.5, 2.0, size=3))
    origin = tuple(float(v) for v in rng.uniform(-5, 5, size=3))
    return data, spacing, origin


def random_camera(rng, bounds, parallel):
    return Camera.framing(bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-80, 80)),
                          parallel=parallel, zoom=float(rng.uniform(0.8, 1.5)))


def random_tf(rng):
    xs = np.sort(rng.choice(np.linspace(0.05, 0.95, 19), size=3, replace=False))
    color = [(0, *rng.random(3))] + [(x, *rng.random(3)) for x in xs] + [(1, *rng.random(3))]
    opacity = [(0, 0.0), (float(xs[1]), float(rng.uniform(0.2, 0.9))), (1, float(rng.uniform(0.5, 1.0)))]
    return TransferFunction(color=color, opacity=opacity)


@pytest.mark.parametrize("engine", ["fast", "sim"])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("parallel", [True, False])
def test_engine_matches_reference(engine, mode, dtype, parallel):
    """The bound holds for the median of draws.DRAWS fresh draws and no draw is more than
    draws.FLOOR_DB under it (tests/draws.py)."""
    dev = Device(engine=engine)

    def draw(rng):
        data, spacing, origin = random_case(rng, dtype)
        vol = dev.load_volume(data, spacing=spacing, origin=origin)
        cam = random_camera(rng, vol.bounds, parallel)
        tf = random_tf(rng)
        shading = mode in ("composite", "first_opaque") and bool(rng.integers(2))
        kw = dict(mode=mode, transfer_function=tf, shading=shading, sample_distance=float(min(spacing) * 0.7))
        img = dev.render(vol, cam, 40, 32, **kw)
        ref = render_reference(data, cam, 40, 32, spacing=spacing, origin=origin, **kw)
        assert img.shape == (32, 40, 4) and img.dtype == np.float32
        # The bound depends on the shading drawn: each draw against its own bound.
        return (psnr(img, ref) - BOUND_DB[engine][mode][int(shading)],
                f"shading={shading} shape {data.shape} spacing {spacing} camera {cam}")

    assert_draws(draw, 0.0, f"{engine} {mode} (PSNR minus its bound)")


@pytest.mark.parametrize("engine", ["fast", "sim"])
def test_clip_plane_halves_the_image(engine):
    rng = np.random.default_rng()
    data = (rng.random((10, 10, 10)) * 255).astype(np.uint8)
    dev = Device(engine=engine)
    vol = dev.load_volume(data)
    cam = Camera(position=(4.5, 4.5, 40), focal_point=(4.5, 4.5, 4.5), parallel_projection=True, parallel_scale=5)
    tf = TransferFunction.grey_ramp(range=(0, 255))
    clip = [((4.5, 0, 0), (1, 0, 0))]  # keep x >= 4.5
    img = dev.render(vol, cam, 10, 10, mode="mip", transfer_function=tf, clip_planes=clip)
    ref = render_reference(data, cam, 10, 10, mode="mip", transfer_function=tf, clip_planes=clip)
    assert np.all(img[:, :5, 3] == 0) and np.all(img[:, 5:, 3] > 0)
    # sim: pixel centres on voxel centres, so only the 16-bit words differ (uint8 * 257 is exact).
    np.testing.assert_allclose(img, ref, atol=1e-6)


@pytest.mark.parametrize("engine", ["fast", "sim"])
def test_partial_update_equals_full_reload(engine):
    rng = np.random.default_rng()
    a = (rng.random((16, 12, 10)) * 65535).astype(np.uint16)
    b = a.copy()
    b[4:8] = (rng.random((4, 12, 10)) * 65535).astype(np.uint16)
    dev = Device(engine=engine)
    vol = dev.load_volume(a, scalar_range=(0, 65535))
    cam = Camera.framing(vol.bounds, azimuth=40, elevation=25)
    before = dev.render(vol, cam, 24, 24)
    vol.write_slab(4, b[4:8])
    np.testing.assert_array_equal(dev.render(vol, cam, 24, 24), before)  # not committed yet
    vol.commit()
    fresh = dev.load_volume(b, scalar_range=(0, 65535))
    np.testing.assert_array_equal(dev.render(vol, cam, 24, 24), dev.render(fresh, cam, 24, 24))


@pytest.mark.parametrize("kernel", ["scalar", "auto", "exact"])
@pytest.mark.parametrize("eps", [2e-7, 1e-6, 1e-3])
def test_ray_grazing_an_edge_has_the_engines_sample(monkeypatch, kernel, eps):
    """A ray passing eps / sqrt(2) outside the box's edge x = y = 3 (not parallel to any face):
    within the face tolerance (1e-6 voxel) cube3::intersect_box (camera.cpp, every C++ caster)
    lets it graze the edge, one sample at the entry, and the reference must do the same: it gave
    none, a pixel of alpha up to 1 against 0 (44 of 360,000 fast depth_cue float32 draws lost
    0.6-11.2 dB under the bound so, most likely also the one 16.4 dB under in CI; some replayed
    in tests/test_fast_kernels.py::test_recorded_draws). 1e-3 misses in both. scalar / auto: the
    fast engine's kernels (the SIMD ones set up such a ray in scalar); exact: the exact caster (a
    2D table sends the fast engine there)."""
    data = np.ones((4, 4, 4), np.float32)  # the box [0, 3]^3
    color = [(0, 1, 0, 1), (1, 1, 0, 1)]  # exact in the SIMD kernels' 10-bit colours too
    tf = TransferFunction(color=color, opacity=[(0, 0.8), (1, 0.8)], range=(0, 1))
    if kernel == "exact":
        tf = TransferFunction(color=color, opacity=tf.opacity, range=(0, 1),
                              table2d=np.tile([1, 0, 1, 0.8], (2, 8, 1)), gradient_max=1.0)
    monkeypatch.setenv("CUBE3_FAST_KERNEL", "scalar" if kernel == "scalar" else "auto")
    d = np.array([-1.0, 1.0, 0.5]) / 1.5
    p = np.array([3 + eps / 2, 3 + eps / 2, 1.5])
    cam = Camera(position=tuple(p - 20 * d), focal_point=tuple(p), view_up=(0, 0, 1), parallel_projection=True,
                 parallel_scale=1)  # the one pixel of a 1 x 1 image: the ray through p along d
    dev = Device(engine="fast")
    vol = dev.load_volume(data)
    want = 0.8 if eps < 1e-5 else 0.0
    for mode in MODES:
        img = dev.render(vol, cam, 1, 1, mode=mode, transfer_function=tf)
        assert bool(dev.stats().get("exact_path")) == (kernel == "exact")
        ref = render_reference(data, cam, 1, 1, mode=mode, transfer_function=tf)
        a = 1.0 if mode == "first_opaque" and want else want
        np.testing.assert_allclose(img[0, 0, 3], a, atol=1e-6, err_msg=f"{kernel} {mode}: engine")
        np.testing.assert_allclose(ref[0, 0], img[0, 0], atol=1e-6, err_msg=f"{kernel} {mode}: reference")
