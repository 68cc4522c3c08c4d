"""Cube-3 units of the sim engine through cube3._core.units, against float64 oracles:
TRILIN with its derived error bound, the RPC cone against sequential front-to-back
compositing, the Fast Bus channel maps (Table 1 layout, conflict-free), the discrete
rays; and the sim engine's counters and bad-input errors."""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3._core import units


def test_trilin_is_within_the_derived_bound_of_float64():
    rng = np.random.default_rng()
    n = 20000
    spread = rng.integers(0, 65536, size=n)
    base = (rng.random(n) * (65535 - spread)).astype(np.int64)
    cubes = (base[:, None] + (rng.random((n, 8)) * (spread[:, None] + 1)).astype(np.int64)).clip(0, 65535)
    cubes = cubes.reshape(n, 2, 2, 2).astype(np.uint16)  # [c][b][a]
    pos = rng.random((n, 3)) * (127 / 128)
    frac = np.floor(pos * 128 + 0.5).astype(np.int32)
    keep = (frac < 128).all(axis=1)
    cubes, pos, frac = cubes[keep], pos[keep], frac[keep]
    got = units.trilin(cubes, frac).astype(np.float64)
    a, b, c = pos[:, 0, None, None, None], pos[:, 1, None, None, None], pos[:, 2, None, None, None]
    wa = np.stack([1 - a, a], axis=3)[..., 0]  # (n, 1, 1, 2) over da
    wb = np.stack([1 - b, b], axis=2)[..., 0, :]  # (n, 1, 2, 1)
    wc = np.stack([1 - c, c], axis=1)[:, :, 0]  # (n, 2, 1, 1)
    exact = (cubes * wa * wb * wc).sum(axis=(1, 2, 3))
    R = cubes.reshape(len(cubes), 8).max(1).astype(np.float64) - cubes.reshape(len(cubes), 8).min(1)
    bound = R * 7 / 256 + 2  # derived in core_cpp/src/pipeline/trilin.hpp
    err = np.abs(got - exact)
    assert np.all(err <= bound), f"worst excess {np.max(err - bound)} at {np.argmax(err - bound)}"
    assert units.TRILIN_LUT_BYTES == 64 * 1024


@pytest.mark.parametrize("leaves", [1, 7, 16, 33])
def test_cone_equals_sequential_front_to_back(leaves):
    rng = np.random.default_rng()
    k = int(rng.integers(1, 90))
    a = rng.random(k).astype(np.float32) * 0.4
    rgb = rng.random((k, 3)).astype(np.float32) * a[:, None]
    rgba = np.concatenate([rgb, a[:, None]], axis=1)
    valid = rng.random(k) > 0.2
    start = int(rng.integers(leaves))
    C, A = np.zeros(3), 0.0
    for i in range(k):
        if valid[i]:
            C += (1 - A) * rgb[i]
            A += (1 - A) * a[i]
    (r, g, b, alpha), _, _, _ = units.cone_project("composite", rgba, np.zeros(k, np.int32), valid,
                                                   np.zeros(k, bool), leaves, start)
    np.testing.assert_allclose([r, g, b, alpha], [*C, A], atol=1e-5)
    w = 0.97
    wk = w ** np.arange(k) * valid
    (r, g, b, alpha), *_ = units.cone_project("weighted_sum", rgba, np.zeros(k, np.int32), valid,
                                              np.zeros(k, bool), leaves, start, w)
    np.testing.assert_allclose([r, g, b, alpha], [*(wk[:, None] * rgb).sum(0), (wk * a).sum()], rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="op"):
        units.cone_project("blend", rgba, np.zeros(k, np.int32), valid, np.zeros(k, bool), leaves, start)


def test_bus_channel_map_is_table_1_and_conflict_free():
    src, _, ok = units.bus_channel_map(512, 16, 512, 0, 0)
    assert src.shape == (16, 32) and ok
    assert src[0, 0] == 0 and src[15, 0] == 15 and src[0, 31] == 496 and src[15, 31] == 511  # Table 1
    rng = np.random.default_rng()
    for _ in range(50):
        _, _, ok = units.bus_channel_map(256, 16, int(rng.integers(1, 257)), int(rng.integers(0, 999)),
                                         int(rng.integers(0, 999)))
        assert ok
    with pytest.raises(ValueError, match="multiple of m"):
        units.bus_channel_map(100, 16, 10, 0, 0)


def test_discrete_ray_is_26_connected():
    rng = np.random.default_rng()
    p0, p1 = tuple(rng.uniform(-3, 12, 3)), tuple(rng.uniform(-3, 12, 3))
    r = np.array(units.discrete_ray(p0, p1))
    if len(r) > 1:
        assert np.abs(np.diff(r, axis=0)).max() <= 1
        c = int(np.argmax(np.abs(np.subtract(p1, p0))))
        assert np.all(np.abs(np.diff(r[:, c])) == 1)


def test_sim_counters_in_stats():
    rng = np.random.default_rng()
    data = (rng.random((12, 10, 14)) * 255).astype(np.uint8)
    dev = Device(engine="sim")
    vol = dev.load_volume(data)
    cam = Camera.framing(vol.bounds, azimuth=30, elevation=20)
    dev.render(vol, cam, 24, 20, transfer_function=TransferFunction(opacity=[(0, 0), (1, 0.5)]))
    s = dev.stats()
    for key in ("voxels_fetched", "beams_fetched", "bus_transfers", "bus_time_slices", "samples", "rays", "prps",
                "trilin_samples", "vcu_operations", "bus_clock_hz_for_30fps"):
        assert s[key] > 0, key
    assert s["bus_transfers"] == s["voxels_fetched"]  # every fetched voxel crosses the Fast Bus once
    # n = 16 modules, m = 16: one channel, so a beam of L voxels takes L time slices
    assert s["bus_channels"] == 1 and s["bus_time_slices"] == s["bus_transfers"]
    assert s["bus_clock_hz_for_30fps"] == 30 * s["bus_time_slices"]


@pytest.mark.parametrize("kw,match", [
    (dict(mode="blend"), "mode"),
    (dict(clip_planes=[((0, 0, 0), (0, 0, 0))]), "zero normal"),
    (dict(gradient="8"), "gradient"),
    (dict(transfer_function="grey"), "transfer_function"),
])
def test_sim_bad_input_names_the_argument(kw, match):
    dev = Device(engine="sim")
    vol = dev.load_volume(np.zeros((4, 4, 4), np.uint8))
    cam = Camera.framing(vol.bounds)
    with pytest.raises((ValueError, TypeError), match=match):
        dev.render(vol, cam, 8, 8, **kw)


@pytest.mark.parametrize("w,h", [(0, 8), (8, 0), (16385, 8)])
def test_sim_bad_image_size(w, h):
    dev = Device(engine="sim")
    vol = dev.load_volume(np.zeros((4, 4, 4), np.uint8))
    with pytest.raises(ValueError, match=r"width|height"):
        dev.render(vol, Camera.framing(vol.bounds), w, h)


def test_tf_points_out_of_order():
    with pytest.raises(ValueError, match="transfer_function"):
        TransferFunction(opacity=[(0.5, 0), (0.2, 1)])


def test_cli_render_through_the_sim_engine(tmp_path):
    """`cube3 render FILE.vti -o out.png --engine sim` gives the fast engine's picture."""
    import subprocess
    import sys

    pv = pytest.importorskip("pyvista")
    from cube3.image_io import read_image
    from cube3.reference import psnr

    n = 20
    z, y, x = np.meshgrid(*[np.linspace(-1, 1, n)] * 3, indexing="ij")
    f = np.exp(-((x - 0.2) ** 2 + y ** 2 + (z + 0.1) ** 2) * 6)
    grid = pv.ImageData(dimensions=(n, n, n))
    grid.point_data["v"] = (f / f.max() * 255).astype(np.uint8).ravel()
    src = tmp_path / "blob.vti"
    grid.save(src)
    imgs = {}
    for engine in ("sim", "fast"):
        out = tmp_path / f"{engine}.png"
        r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", str(src), "-o", str(out),
                            "--engine", engine, "--size", "48x40", "--azimuth", "30", "--elevation", "20"],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        imgs[engine] = np.asarray(read_image(out), np.float64)
    assert imgs["sim"].shape[:2] == (40, 48)
    assert imgs["sim"].std() > 0.01  # a picture, not a blank frame
    assert psnr(imgs["sim"], imgs["fast"]) >= 40.0


def test_sim_degenerate_volumes_and_eye_inside():
    """One-voxel-thick and single-voxel volumes, repeated frames on one device (counter
    resets), an eye inside the volume (several x/y/z-major ray sets) and a view that
    misses the volume: no errors, and the reference's picture where it is well defined."""
    from cube3.reference import psnr, render_reference

    rng = np.random.default_rng()
    dev = Device(engine="sim")
    for shape in [(1, 6, 7), (5, 1, 6), (6, 5, 1), (1, 1, 4), (1, 1, 1)]:
        data = (rng.random(shape) * 255).astype(np.uint8)
        vol = dev.load_volume(data)
        for mode in ("composite", "mip", "first_opaque"):
            img = dev.render(vol, Camera.framing(vol.bounds, azimuth=33, elevation=21), 9, 7, mode=mode, shading=True)
            assert np.all(np.isfinite(img)) and img.shape == (7, 9, 4)
    data = (rng.random((12, 12, 12)) * 255).astype(np.uint8)
    vol = dev.load_volume(data)
    inside = Camera(position=(5.5, 5.5, 5.5), focal_point=(20, 6, 5), view_angle=100)
    img = dev.render(vol, inside, 20, 16)
    assert dev.stats()["ray_sets"] >= 3
    assert psnr(img, render_reference(data, inside, 20, 16)) >= 40.0  # measured about 68 dB
    away = Camera(position=(40, 40, 40), focal_point=(80, 80, 80))
    assert not dev.render(vol, away, 8, 8).any() and dev.stats()["rays"] == 0


@pytest.mark.parametrize("case", ["parallel", "perspective", "fan", "shaded26"])
def test_sim_threads_give_the_same_image_and_counters(case):
    """The PRPs of a frame run in spans on the device's threads (each span its own CFB port,
    Fast Bus, averager, 2DSB and cone; the gradient stencil's neighbour PRPs fetched again
    but counted once): 1, 2 and 3 threads give the same image, bit for bit, and the same
    counters."""
    rng = np.random.default_rng()
    if case == "fan":  # diverging fan: averaged beams
        shape = tuple(int(v) for v in rng.integers(36, 48, size=3))
    else:
        shape = tuple(int(v) for v in rng.integers(8, 20, size=3))
    data = (rng.random(shape) * 65535).astype(np.uint16)
    tf = TransferFunction(color=[(0, 0.1, 0.2, 0.9), (0.5, 0.9, 0.4, 0.1), (1, 1, 1, 0.8)],
                          opacity=[(0, 0), (0.4, 0.2), (1, 0.7)])
    kw = dict(mode=str(rng.choice(["composite", "mip", "xray", "first_opaque"])), transfer_function=tf)
    if case == "shaded26":
        kw.update(mode="composite", shading=True, gradient="26")
    out = []
    for threads in (1, 2, 3):
        dev = Device(engine="sim", threads=threads)
        vol = dev.load_volume(data, scalar_range=(0, 65535))
        if threads > 1:
            pass  # the camera drawn with 1 thread, for every thread count
        elif case == "fan":  # a view direction whose fan reaches two voxels (most do)
            ext = np.array(shape[::-1], float)
            w, h = 7, 6
            for _ in range(20):
                d = rng.normal(size=3)
                d /= np.linalg.norm(d)
                cam = Camera(position=tuple(0.5 * ext + 0.65 * np.linalg.norm(ext) * d), focal_point=tuple(0.5 * ext),
                             view_up=(0, 0, 1) if abs(d[2]) < 0.9 else (1, 0, 0), view_angle=75)
                dev.render(vol, cam, w, h, **kw)
                if dev.stats()["max_averaging_factor"] >= 2:
                    break
        else:
            cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-80, 80)),
                                 parallel=case == "parallel")
            w, h = 40, 32
        img = dev.render(vol, cam, w, h, **kw)
        out.append((img, dev.stats()))
    for img, st in out[1:]:
        np.testing.assert_array_equal(img, out[0][0])
        assert st == out[0][1]
    if case == "fan":
        assert out[0][1]["max_averaging_factor"] >= 2
    assert out[0][0][..., 3].max() > 0


def test_sim_device_renders_each_new_volume_not_a_cached_one():
    """The sim engine keeps its CFB between frames of one volume state. A new volume of the
    same shape, loaded after the previous one was freed, gets the same version and usually
    the same memory: it must still be loaded into the CFB (and one of another shape must not
    be read through the old CFB, which wrote out of bounds)."""
    import gc

    rng = np.random.default_rng()
    dev = Device(engine="sim")
    tf = TransferFunction(color=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, 0.2), (1, 0.9)])
    for shape in [(12, 10, 9)] * 4 + [(7, 15, 11), (12, 10, 9), (5, 6, 20)]:
        data = (rng.random(shape) * 65535).astype(np.uint16)
        vol = dev.load_volume(data)
        cam = Camera.framing(vol.bounds, azimuth=30, elevation=20)
        img = dev.render(vol, cam, 24, 20, mode="mip", transfer_function=tf)
        fresh = Device(engine="sim")
        want = fresh.render(fresh.load_volume(data), cam, 24, 20, mode="mip", transfer_function=tf)
        np.testing.assert_array_equal(img, want)
        del vol, fresh
        gc.collect()
