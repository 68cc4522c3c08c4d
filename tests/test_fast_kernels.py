"""The fast engine's kernels (portable scalar; AVX2, AVX-512, NEON: one source) against the float64 reference.

CUBE3_FAST_KERNEL picks the kernel per render. Fresh random inputs each run; the bound is
the one the engine states (BOUND_DB["fast"] in test_reference_agreement.py, 45 dB).
"""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.reference import psnr, render_reference
from draws import assert_draws
from test_reference_agreement import BOUND_DB, MODES, random_camera, random_case, random_tf

KERNELS = ["scalar", "avx2", "avx512", "neon"]


def bound(mode, shading):
    return BOUND_DB["fast"][mode][int(shading)]


def use_kernel(monkeypatch, kernel):
    monkeypatch.setenv("CUBE3_FAST_KERNEL", kernel)


def cpu_has(kernel):
    try:
        with open("/proc/cpuinfo") as f:
            flags = f.read()
    except OSError:
        return kernel == "scalar"
    return {"avx512": " avx512f" in flags and " avx512bw" in flags, "avx2": " avx2" in flags and " fma" in flags,
            "neon": " asimd" in flags, "scalar": True}[kernel]


def check_used(dev, kernel, mode):
    """The requested kernel rendered, where the CPU has it and the kernel covers the mode."""
    if cpu_has(kernel) and (kernel == "scalar" or mode not in ("depth_cue", "first_opaque")):
        assert kernel_used(dev) == kernel, (kernel, mode, dev.stats().get("simd_lanes"))


def kernel_used(dev):
    return {16: "avx512", 8: "avx2", 4: "neon"}.get(dev.stats().get("simd_lanes"), "scalar")


def blobs(rng, n):
    """Sparse uint16 volume: a few spheres in zeros (so bricks are skipped)."""
    data = np.zeros((n, n + 3, n + 5), np.uint16)
    zz, yy, xx = np.indices(data.shape)
    for _ in range(4):
        c = rng.uniform(0.2, 0.8, 3) * np.array(data.shape)
        r = rng.uniform(0.08, 0.2) * n
        d = np.sqrt((zz - c[0]) ** 2 + (yy - c[1]) ** 2 + (xx - c[2]) ** 2) / r
        data = np.maximum(data, np.where(d < 1, (1 - d) * rng.uniform(20000, 65535), 0).astype(np.uint16))
    return data


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_kernel_matches_reference(monkeypatch, kernel, mode, dtype):
    """The bound on the median of 5 fresh draws, none more than 15 dB under (tests/draws.py;
    see BOUND_DB for the rare grazing-ray draw that loses it)."""
    use_kernel(monkeypatch, kernel)
    dev = Device(engine="fast")
    assert_draws(lambda rng: kernel_draw(dev, rng, kernel, mode, dtype), 0.0,
                 f"{kernel} {mode} {dtype.__name__} (PSNR minus its bound)")


def kernel_draw(dev, rng, kernel, mode, dtype):
    """One draw of test_kernel_matches_reference: (PSNR minus its bound, the case)."""
    data, spacing, origin = random_case(rng, dtype)
    vol = dev.load_volume(data, spacing=spacing, origin=origin)
    cam = random_camera(rng, vol.bounds, bool(rng.integers(2)))
    tf = random_tf(rng)
    shading = mode in ("composite", "first_opaque") and bool(rng.integers(2))
    kw = dict(mode=mode, transfer_function=tf, shading=shading,
              sample_distance=float(min(spacing) * rng.uniform(0.4, 1.2)))
    img = dev.render(vol, cam, 36, 28, **kw)
    ref = render_reference(data, cam, 36, 28, spacing=spacing, origin=origin, **kw)
    check_used(dev, kernel, mode)
    return psnr(img, ref) - bound(mode, shading), f"shading={shading} shape {data.shape} camera {cam}"


# Draws of test_kernel_matches_reference that lost the bound, replayed (np.random.default_rng(seed)):
# each had a ray passing within the face tolerance outside a box edge, one sample in the engine
# and none in the reference before the reference took intersect_box's grazing rule (PSNR minus
# the bound then: 2377 -10.1 dB, two pixels (1, 8) and (26, 27) of alpha 0.56 and 0.51, a parallel
# view; 45555 -11.2, 46744 -9.3 parallel, 8506 -1.4 perspective: four of the 44 draws of depth_cue
# float32 seeds 0-359999 that lost it; test_reference_agreement.py::test_ray_grazing_an_edge_has_the_engines_sample).
RECORDED_DRAWS = [("depth_cue", np.float32, 2377), ("depth_cue", np.float32, 45555), ("depth_cue", np.float32, 46744),
                  ("depth_cue", np.float32, 8506)]


@pytest.mark.parametrize("kernel", ["scalar", "avx2"])
@pytest.mark.parametrize(("mode", "dtype", "seed"), RECORDED_DRAWS)
def test_recorded_draws(monkeypatch, kernel, mode, dtype, seed):
    use_kernel(monkeypatch, kernel)
    margin, case = kernel_draw(Device(engine="fast"), np.random.default_rng(seed), kernel, mode, dtype)
    assert margin >= 0.0, f"{kernel} {mode} {dtype.__name__} seed {seed}: PSNR {margin:.1f} dB off the bound: {case}"


def render_sparse(rng, data, mode):
    """A sparse uint16 volume through the fast engine and the reference, a random orbit view,
    a transfer function that is transparent below 5 %; mode 'shaded' is shaded composite.
    Returns (device, PSNR, render keywords)."""
    dev = Device(engine="fast")
    vol = dev.load_volume(data, scalar_range=(0, 65535))
    cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                         parallel=bool(rng.integers(2)))
    tf = TransferFunction(color=[(0, 0, 0, 0), (0.4, 0.9, 0.4, 0.1), (1, 1, 1, 0.6)],
                          opacity=[(0, 0), (0.05, 0), (0.5, 0.3), (1, 0.9)], range=(0, 65535))
    kw = dict(mode="composite" if mode == "shaded" else mode, transfer_function=tf, shading=mode == "shaded")
    img = dev.render(vol, cam, 40, 36, **kw)
    ref = render_reference(data, cam, 40, 36, **kw)
    return dev, psnr(img, ref), kw


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("mode", ["composite", "shaded", "mip", "minip", "xray", "first_opaque"])
def test_empty_space_skipping_matches_reference(monkeypatch, kernel, mode):
    use_kernel(monkeypatch, kernel)
    rng = np.random.default_rng()
    dev, p, kw = render_sparse(rng, blobs(rng, 28), mode)
    assert p >= bound(kw["mode"], kw["shading"]), f"{kernel_used(dev)} {mode}: PSNR {p:.1f} dB"
    # The reference takes every sample; the engine must have skipped some.
    assert dev.stats()["samples"] < dev.stats()["rays"] * 28, dev.stats()


def test_axis_aligned_mip_is_exact_on_both_kernels(monkeypatch):
    rng = np.random.default_rng()
    data = (rng.random((9, 10, 11)) * 60000).astype(np.uint16)
    c = np.array([5.0, 4.5, 4.0])
    cam = Camera(position=tuple(c + [0, 0, 40]), focal_point=tuple(c), parallel_projection=True, parallel_scale=5)
    tf = TransferFunction.grey_ramp(range=(0, 65535))
    want = data.max(axis=0)[::-1, :] / 65535.0
    for kernel in KERNELS:
        use_kernel(monkeypatch, kernel)
        dev = Device()
        img = dev.render(dev.load_volume(data), cam, 11, 10, mode="mip", transfer_function=tf)
        np.testing.assert_allclose(img[..., 0], want, atol=1e-6, err_msg=kernel_used(dev))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("mode", ["mip", "minip"])
def test_extremum_premarch_gives_the_same_image(monkeypatch, kernel, mode):
    """MIP / MinIP with the pre-march (every 32nd sample first, then all of them from that
    extremum on, skipping the bricks that cannot beat it), a single march with skipping, and
    one that skips no brick (CUBE3_FAST_SKIP=off): bit-identical,
    on fresh random volumes (smooth + noise, so bricks differ; with and without empty space),
    views, sample distances and dtypes."""
    use_kernel(monkeypatch, kernel)
    rng = np.random.default_rng()
    dtype = [np.uint8, np.uint16, np.float32][int(rng.integers(3))]
    shape = tuple(int(v) for v in rng.integers(40, 72, size=3))
    zz, yy, xx = np.indices(shape, dtype=np.float64)
    w = rng.uniform(0.05, 0.3, size=3)
    field = 0.5 + 0.25 * np.sin(w[0] * xx + rng.uniform(0, 6)) * np.cos(w[1] * yy) + 0.2 * np.sin(w[2] * zz)
    field = np.clip(field + rng.normal(0, 0.05, shape), 0, 1)
    if rng.integers(2):  # empty space around a box of content
        lo = rng.integers(0, np.array(shape) // 3)
        hi = lo + rng.integers(np.array(shape) // 3, 2 * np.array(shape) // 3)
        keep = np.zeros(shape, bool)
        keep[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
        field = np.where(keep, field, 0.0 if mode == "mip" else 1.0)
    hi_v = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0}[dtype]
    data = (field * hi_v).astype(dtype)
    spacing = tuple(float(v) for v in rng.uniform(0.5, 2.0, size=3))
    dev = Device(engine="fast")
    vol = dev.load_volume(data, spacing=spacing)
    kw = dict(mode=mode, transfer_function=random_tf(rng), sample_distance=float(min(spacing) * rng.uniform(0.4, 1.2)))
    for _ in range(2):
        cam = random_camera(rng, vol.bounds, bool(rng.integers(2)))
        imgs = {}
        for how in ("off", "on"):
            monkeypatch.setenv("CUBE3_FAST_PREMARCH", how)
            imgs[how] = dev.render(vol, cam, 48, 40, **kw)
            check_used(dev, kernel, mode)
        monkeypatch.setenv("CUBE3_FAST_SKIP", "off")  # no brick skipped at all
        monkeypatch.setenv("CUBE3_FAST_PREMARCH", "off")
        imgs["all"] = dev.render(vol, cam, 48, 40, **kw)
        monkeypatch.delenv("CUBE3_FAST_SKIP")
        assert np.array_equal(imgs["on"], imgs["off"]), (kernel_used(dev), dtype.__name__, shape, cam)
        assert np.array_equal(imgs["off"], imgs["all"]), (kernel_used(dev), dtype.__name__, shape, cam)
    monkeypatch.setenv("CUBE3_FAST_PREMARCH", "sometimes")
    with pytest.raises(ValueError, match="CUBE3_FAST_PREMARCH"):
        dev.render(vol, cam, 8, 8, **kw)


def test_brick_tables_kept_between_frames_are_never_stale():
    """The brick classification is kept while volume state, mode and opacity function stay the
    same: one device renders a sequence in which each frame changes one of them (or nothing but
    the view) and gives what a fresh device gives, bit for bit (random volume, views, functions)."""
    rng = np.random.default_rng()
    shape = tuple(int(v) for v in rng.integers(28, 40, size=3))
    ramp = np.linspace(0, 1, shape[2])[None, None, :] + rng.uniform(0, 0.05, size=shape)  # bricks by x
    data = (np.clip(ramp, 0, 1) * 65535).astype(np.uint16)
    dev = Device(engine="fast")
    vol = dev.load_volume(data, scalar_range=(0, 65535))
    cut = float(rng.uniform(0.3, 0.6))  # opacity 0 below: bricks under it are skipped
    wide = TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (0.01, 0.2), (1, 0.8)],
                            range=(0, 65535))
    narrow = TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (cut, 0), (1, 0.8)],
                              range=(0, 65535))
    shifted = TransferFunction(color=[(0, 0, 0, 0), (1, 1, 1, 1)], opacity=[(0, 0), (cut, 0), (1, 0.8)],
                               range=(0, 65535 * (1 - cut)))
    steps = [("composite", narrow, 0.5, False), ("composite", narrow, 0.5, False), ("composite", wide, 0.5, False),
             ("composite", narrow, 0.5, False), ("composite", shifted, 0.5, False), ("composite", shifted, 0.5, True),
             ("first_opaque", shifted, 0.2, False),
             ("first_opaque", shifted, 0.7, False), ("mip", shifted, 0.7, False), ("mip", shifted, 0.7, True),
             ("minip", shifted, 0.7, False), ("xray", shifted, 0.7, False), ("xray", wide, 0.7, False)]
    for i, (mode, tf, thr, update) in enumerate(steps):
        if update:  # a 4D update: a slab of new content
            z0 = int(rng.integers(0, data.shape[0] - 4))
            slab = rng.integers(30000, 65535, size=(4,) + data.shape[1:], dtype=np.uint16)
            vol.write_slab(z0, slab)
            vol.commit()
            data = data.copy()
            data[z0:z0 + 4] = slab
        kw = dict(mode=mode, transfer_function=tf, opaque_threshold=thr)
        cam = random_camera(rng, vol.bounds, bool(rng.integers(2)))
        img = dev.render(vol, cam, 32, 28, **kw)
        fresh = Device(engine="fast")
        want = fresh.render(fresh.load_volume(data, scalar_range=(0, 65535)), cam, 32, 28, **kw)
        assert np.array_equal(img, want), (i, mode)


def test_bad_kernel_name_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("CUBE3_FAST_KERNEL", "gpu")
    dev = Device()
    vol = dev.load_volume(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(ValueError, match="CUBE3_FAST_KERNEL"):
        dev.render(vol, Camera.framing(vol.bounds), 8, 8)



@pytest.mark.parametrize("nx", [3, 4, 5, 23])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_shaded_kernels_agree_with_each_other_and_the_reference(monkeypatch, nx, dtype):
    """Shaded composite on thin and wide x extents: the SIMD kernels read uint16 x-rows
    whole (x - 1 .. x + 2 in one read, clamped at the faces x = 0 and x = nx - 2; nx < 4 takes
    the per-neighbour reads), the scalar kernel reads neighbour by neighbour."""
    rng = np.random.default_rng()
    hi = {np.uint8: 255, np.uint16: 65535, np.float32: 1.0}[dtype]
    data = (rng.random((int(rng.integers(5, 15)), int(rng.integers(5, 15)), nx)) * hi).astype(dtype)
    spacing = tuple(float(v) for v in rng.uniform(0.5, 2.0, size=3))
    dev = Device(engine="fast")
    vol = dev.load_volume(data, spacing=spacing)
    cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-80, 80)),
                         parallel=bool(rng.integers(2)))
    kw = dict(mode="composite", transfer_function=random_tf(rng), shading=True)
    ref = render_reference(data, cam, 40, 34, spacing=spacing, **kw)
    imgs = {}
    for kernel in KERNELS:
        use_kernel(monkeypatch, kernel)
        imgs[kernel] = dev.render(vol, cam, 40, 34, **kw)
        check_used(dev, kernel, "composite")
        p = psnr(imgs[kernel], ref)
        assert p >= bound("composite", True), f"{kernel_used(dev)} nx={nx} {dtype.__name__}: PSNR {p:.1f} dB"
    for kernel in KERNELS[1:]:
        p = psnr(imgs["scalar"], imgs[kernel])
        assert p >= bound("composite", True), f"scalar vs {kernel} nx={nx} {dtype.__name__}: PSNR {p:.1f} dB"


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("mode", ["composite", "shaded", "mip", "minip", "xray"])
def test_coarse_brick_skipping_matches_reference(monkeypatch, kernel, mode):
    """A volume large enough for coarse bricks (32^3 cells): about a third of the 32^3 blocks
    hold a small box of noise, the others are empty, so rays jump whole coarse bricks and land
    right before content."""
    use_kernel(monkeypatch, kernel)
    rng = np.random.default_rng()
    shape = tuple(int(v) for v in rng.integers(70, 100, size=3))
    data = np.zeros(shape, np.uint16)
    for z0 in range(0, shape[0], 32):
        for y0 in range(0, shape[1], 32):
            for x0 in range(0, shape[2], 32):
                if rng.random() < 0.35:
                    lo = np.minimum(np.array([z0, y0, x0]) + rng.integers(0, 24, 3), np.array(shape) - 1)
                    hi = np.minimum(lo + rng.integers(3, 9, 3), shape)
                    box = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
                    data[box] = rng.integers(0, 65535, size=tuple(hi - lo), dtype=np.uint16)
    dev, p, kw = render_sparse(rng, data, mode)
    check_used(dev, kernel, kw["mode"])
    assert p >= bound(kw["mode"], kw["shading"]), f"{kernel_used(dev)} {mode}: PSNR {p:.1f} dB"
