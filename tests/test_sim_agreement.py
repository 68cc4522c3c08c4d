"""The sim engine against the float64 reference on smooth volumes, every mode.

White noise (tests/test_reference_agreement.py) is the worst case for the Cube-3 picture,
which is resampled twice (TRILIN's 7-bit weights, and the 2D transformation of the PRP
lattice rays onto the image). On band-limited data -- what scanners deliver -- the
agreement is much closer; the bounds here are stated per mode and shading, with about
4 dB of headroom below the minima measured on fresh draws, and hold for the median of 5
fresh draws, no draw more than 15 dB under (tests/draws.py: single draws still fell under
them now and then).
"""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.reference import psnr, render_reference
from draws import assert_draws

MODES = ["composite", "mip", "minip", "xray", "depth_cue", "first_opaque"]
# (without shading, with shading), dB. Measured on 520 fresh cases (40 x 32): minima
# composite 39.5 / 33.2, mip 53.6, minip 51.2, xray 37.1, depth_cue 29.2, first_opaque
# 30.9 / 29.5; medians 55 / 46, 67, 67, 49, 51, 39 / 42. The low tails are views where a
# box face is seen nearly edge-on (the 2D transformation interpolates lattice rays whose
# path through the box differs) and, for first_opaque, pixels on the iso-surface's
# silhouette, which the reference paints 0 or 1 and the warp blends.
BOUND_DB = {"composite": (35.0, 29.0), "mip": (48.0, 48.0), "minip": (47.0, 47.0), "xray": (33.0, 33.0),
            "depth_cue": (25.0, 25.0), "first_opaque": (26.0, 25.0)}


# Oblique slab slice (below): label bands give colour edges inside the slice.
SLAB_BOUND_DB = 30.0  # measured 34.8 .. 42.6 dB on 16 draws
# 2D transfer function over (value, |grad|) (below): the gradient estimators differ from the
# reference's central differences, and the opacity depends on them.
TF2D_BOUND_DB = 22.0  # measured 27.4 .. 55.4 dB on 15 draws (median 37)


def smooth_case(rng, dtype):
    shape = tuple(int(v) for v in rng.integers(10, 24, size=3))
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.linspace(0, 1, nz), np.linspace(0, 1, ny), np.linspace(0, 1, nx), indexing="ij")
    f = np.zeros(shape)
    for _ in range(4):
        c = rng.uniform(0.2, 0.8, 3)
        s = rng.uniform(0.12, 0.3)
        f += rng.uniform(0.3, 1) * np.exp(-((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * s * s))
    f /= f.max()
    hi = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0}[dtype]
    data = (f * hi).astype(dtype)
    spacing = tuple(float(v) for v in rng.uniform(0.6, 1.6, size=3))
    origin = tuple(float(v) for v in rng.uniform(-5, 5, size=3))
    return data, spacing, origin


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("parallel", [True, False])
def test_sim_matches_reference_on_smooth_volumes(mode, dtype, parallel):
    dev = Device(engine="sim")

    def draw(rng):
        data, spacing, origin = smooth_case(rng, dtype)
        vol = dev.load_volume(data, spacing=spacing, origin=origin)
        cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-80, 80)),
                             parallel=parallel, zoom=float(rng.uniform(0.8, 1.5)))
        tf = TransferFunction(color=[(0, 0.1, 0.2, 0.9), (0.4, 0.9, 0.4, 0.1), (1, 1, 1, 0.8)],
                              opacity=[(0, 0), (0.3, float(rng.uniform(0.05, 0.3))),
                                       (1, float(rng.uniform(0.4, 0.9)))])
        shading = mode in ("composite", "first_opaque") and bool(rng.integers(2))
        gradient = str(rng.choice(["6", "10", "26"]))
        kw = dict(mode=mode, transfer_function=tf, shading=shading, sample_distance=float(min(spacing) * 0.6))
        img = dev.render(vol, cam, 40, 32, gradient=gradient, **kw)
        ref = render_reference(data, cam, 40, 32, spacing=spacing, origin=origin, **kw)
        # Each draw against its own bound (it depends on the shading drawn).
        return (psnr(img, ref) - BOUND_DB[mode][int(shading)],
                f"shading={shading} gradient={gradient} shape {data.shape} spacing {spacing} camera {cam}")

    assert_draws(draw, 0.0, f"sim {mode} on smooth volumes (PSNR minus its bound)")


@pytest.mark.parametrize("parallel", [True, False])
def test_oblique_slice_by_a_thin_slab_of_two_clip_planes(parallel):
    """Sectioning [§3.6]: two clip planes one voxel apart discard samples at the cone's
    leaves, leaving an oblique slice; label colours come through the colour LUT."""
    dev = Device(engine="sim")

    def draw(rng):
        data, spacing, origin = smooth_case(rng, np.uint16)
        vol = dev.load_volume(data, spacing=spacing, origin=origin)
        b = np.array(vol.bounds).reshape(3, 2)
        centre = b.mean(axis=1)
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        half = 0.5 * min(spacing)
        planes = [(tuple(centre - half * normal), tuple(normal)), (tuple(centre + half * normal), tuple(-normal))]
        # Three label colours by value band, opaque enough to see the slice.
        tf = TransferFunction(color=[(0, 1, 0, 0), (0.33, 1, 0, 0), (0.34, 0, 1, 0), (0.66, 0, 1, 0), (0.67, 0, 0, 1),
                                     (1, 0, 0, 1)], opacity=[(0, 0.8), (1, 0.8)])
        cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                             parallel=parallel)
        cam = Camera(position=tuple(centre + 4 * np.ptp(b, axis=1).max() * normal), focal_point=tuple(centre),
                     view_up=cam.view_up if abs(np.dot(cam.view_up, normal)) < 0.9 else (1, 0, 0), view_angle=30,
                     parallel_projection=parallel, parallel_scale=0.6 * np.ptp(b, axis=1).max())
        kw = dict(mode="composite", transfer_function=tf, clip_planes=planes, sample_distance=0.25 * min(spacing))
        img = dev.render(vol, cam, 40, 32, **kw)
        ref = render_reference(data, cam, 40, 32, spacing=spacing, origin=origin, **kw)
        assert ref[..., 3].max() > 0.2  # the slice is there
        return psnr(img, ref), f"normal {normal} camera {cam}"

    assert_draws(draw, SLAB_BOUND_DB, "oblique slab slice")


@pytest.mark.parametrize("gradient", ["6", "10", "26"])
def test_2d_transfer_function_over_value_and_gradient(gradient):
    """The ABC shader's 2D LUT over (value, |grad|): opacity from both, every estimator."""
    dev = Device(engine="sim")

    def draw(rng):
        data, spacing, origin = smooth_case(rng, np.uint16)
        vol = dev.load_volume(data, spacing=spacing, origin=origin)
        v, g = np.meshgrid(np.linspace(0, 1, 16), np.linspace(0, 1, 8))
        table = np.stack([v, 1 - v, g, np.clip(0.2 + 0.8 * g, 0, 1) * (v > 0.2)], axis=-1)
        tf = TransferFunction(table2d=table, gradient_max=float(rng.uniform(0.05, 0.15)))
        cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)))
        kw = dict(mode="composite", transfer_function=tf, sample_distance=0.6 * min(spacing))
        img = dev.render(vol, cam, 40, 32, gradient=gradient, **kw)
        ref = render_reference(data, cam, 40, 32, spacing=spacing, origin=origin, **kw)
        return psnr(img, ref), f"camera {cam}"

    assert_draws(draw, TF2D_BOUND_DB, f"2D TF gradient={gradient}")


# Perspective fans that diverge beyond two voxels [§3.2]: big pixels and an eye close to
# the volume, so the fan's front is sampled one unit apart and its back is averaged
# 2^L beams into one (Device.stats()["max_averaging_factor"] >= 2). Measured on 16 fresh
# draws (6-8 px images of 36-52 voxel volumes): minima composite 26.0, mip 40.2, minip
# 48.0, xray 22.0, depth_cue 22.3, first_opaque 23.4 dB; medians 37, 48, 60, 34, 33, 66.
# The same views with the averaging switched off gave the same figures to 0.1 dB: what
# costs against the point-sampling reference is the sparser fan (rays up to 2-4 voxels
# apart at the back, 4 per pixel), which the 2D transformation interpolates.
FAN_BOUND_DB = {"composite": 22.0, "mip": 35.0, "minip": 43.0, "xray": 18.0, "depth_cue": 18.0,
                "first_opaque": 19.0}


def diverging_fan_case(rng):
    shape = tuple(int(v) for v in rng.integers(36, 52, size=3))
    z, y, x = np.meshgrid(*[np.linspace(0, 1, s) for s in shape], indexing="ij")
    f = np.zeros(shape)
    for _ in range(4):
        c = rng.uniform(0.2, 0.8, 3)
        s = rng.uniform(0.12, 0.3)
        f += rng.uniform(0.3, 1) * np.exp(-((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * s * s))
    data = (f / f.max() * 65535).astype(np.uint16)
    spacing = tuple(float(v) for v in rng.uniform(0.7, 1.4, size=3))
    ext = np.array(shape[::-1]) * np.array(spacing)
    centre = 0.5 * (ext - np.array(spacing))
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    cam = Camera(position=tuple(centre + float(rng.uniform(0.6, 0.75)) * np.linalg.norm(ext) * d),
                 focal_point=tuple(centre), view_up=(0, 0, 1) if abs(d[2]) < 0.9 else (1, 0, 0),
                 view_angle=float(rng.uniform(70, 80)))
    return data, spacing, cam


@pytest.mark.parametrize("mode", MODES)
def test_diverging_perspective_fan_averages_beams(mode):
    def draw(rng):
        for _ in range(20):  # a draw whose fan reaches two voxels (15 of 16 do)
            data, spacing, cam = diverging_fan_case(rng)
            dev = Device(engine="sim")
            vol = dev.load_volume(data, spacing=spacing)
            tf = TransferFunction(color=[(0, 0.1, 0.2, 0.9), (0.4, 0.9, 0.4, 0.1), (1, 1, 1, 0.8)],
                                  opacity=[(0, 0), (0.3, float(rng.uniform(0.05, 0.3))),
                                           (1, float(rng.uniform(0.4, 0.9)))])
            kw = dict(mode=mode, transfer_function=tf, sample_distance=0.7 * min(spacing))
            W, H = int(rng.integers(6, 9)), int(rng.integers(6, 9))
            img = dev.render(vol, cam, W, H, **kw)
            st = dev.stats()
            if st["max_averaging_factor"] >= 2:
                break
        assert st["max_averaging_factor"] >= 2, "no draw diverged beyond two voxels"
        # Counters: every averaged beam is made of 1 .. k CFB beams, each of which was fetched
        # and carried by the Fast Bus like any other beam.
        assert 0 < st["averaged_beams"] <= st["beams_averaged"] <= st["averaged_beams"] * st["max_averaging_factor"]
        assert st["beams_averaged"] <= st["beams_fetched"]
        assert st["bus_transfers"] == st["voxels_fetched"]
        ref = render_reference(data, cam, W, H, spacing=spacing, **kw)
        return psnr(img, ref), f"shape {data.shape} {cam}"

    assert_draws(draw, FAN_BOUND_DB[mode], f"fan {mode}")
