"""Sort-last rendering: bricks composited in visibility order equal the single-process image.

Bounds: mip and minip are bit-exact; composite within 1e-6 (float rounding of the over
operator), i.e. far above the PSNR >= 50 dB the issue asks.
"""
import shutil
import subprocess
import sys

import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.parallel.mpi_render import device_renderer, render_local
from cube3.reference import psnr, render_reference
from test_fast_kernels import check_used, cpu_has

MPIRUN = shutil.which("mpirun")


def case(rng):
    shape = tuple(int(v) for v in rng.integers(10, 22, size=3))
    data = (rng.random(shape) * 65535).astype(np.uint16)
    spacing = tuple(float(v) for v in rng.uniform(0.6, 1.6, 3))
    origin = tuple(float(v) for v in rng.uniform(-3, 3, 3))
    tf = TransferFunction(color=[(0, 0.9, 0.1, 0.1), (0.5, 0.1, 0.9, 0.2), (1, 0.2, 0.3, 1)],
                          opacity=[(0, 0.0), (0.4, 0.5), (1, 0.9)])
    return data, spacing, origin, tf


@pytest.mark.parametrize("mode", ["composite", "mip", "minip"])
@pytest.mark.parametrize("parallel", [True, False])
@pytest.mark.parametrize("nranks", [2, 3, 4])
def test_bricks_equal_one_brick_on_the_device(mode, parallel, nranks):
    rng = np.random.default_rng()
    data, spacing, origin, tf = case(rng)
    dev = Device()
    vol = dev.load_volume(data, spacing=spacing, origin=origin)
    cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-70, 70)),
                         parallel=parallel)
    kw = dict(spacing=spacing, origin=origin, mode=mode, transfer_function=tf, renderer=device_renderer(dev),
              shading=mode == "composite")
    one = render_local(data, 1, cam, 40, 32, **kw)
    many = render_local(data, nranks, cam, 40, 32, **kw)
    if mode == "composite":
        np.testing.assert_allclose(many, one, atol=1e-6)
        assert psnr(many, one) >= 50
    else:
        np.testing.assert_array_equal(many, one)


def test_bricks_of_the_reference_equal_the_reference():
    rng = np.random.default_rng()
    data, spacing, origin, tf = case(rng)
    cam = Camera.framing((origin[0], origin[0] + 10, origin[1], origin[1] + 10, origin[2], origin[2] + 10),
                         azimuth=float(rng.uniform(0, 360)), elevation=20)
    full = render_reference(data, cam, 32, 24, spacing=spacing, origin=origin, transfer_function=tf, shading=True)
    many = render_local(data, 4, cam, 32, 24, spacing=spacing, origin=origin, transfer_function=tf, shading=True)
    np.testing.assert_allclose(many, full, atol=1e-6)


def test_brick_registers_are_validated():
    dev = Device()
    vol = dev.load_volume(np.zeros((4, 4, 4), np.uint8))
    cam = Camera(position=(1.5, 1.5, 10), focal_point=(1.5, 1.5, 1.5))
    with pytest.raises(ValueError, match="extremum"):
        dev.render(vol, cam, 8, 8, mode="composite", output="extremum")
    with pytest.raises(ValueError, match="region"):
        dev.render(vol, cam, 8, 8, region=((0, 0, 0), (0, 1, 1)))
    with pytest.raises(ValueError, match="sample_box"):
        dev.render(vol, cam, 8, 8, sample_box=((0, 0, 0), (1, float("nan"), 1)))


@pytest.mark.skipif(MPIRUN is None, reason="OpenMPI (mpirun) not installed: apt-get install openmpi-bin")
@pytest.mark.parametrize("mode", ["composite", "mip", "minip"])
def test_mpirun_four_ranks_equal_single_process(tmp_path, mode):
    pytest.importorskip("mpi4py")
    rng = np.random.default_rng()
    data = (rng.random((18, 21, 24)) * 65535).astype(np.uint16)
    src = tmp_path / "vol.npy"
    np.save(src, data)
    outs = {}
    for n in (1, 4):
        out = tmp_path / f"out{n}.npy"
        cmd = [MPIRUN, "-n", str(n), "--oversubscribe", "--allow-run-as-root", sys.executable, "-m",
               "cube3.parallel.mpi_render", str(src), "-o", str(out), "--mode", mode, "--size", "48x40",
               "--azimuth", str(float(rng.uniform(0, 360))) if n == 1 else outs["az"], "--elevation", "25"]
        if n == 1:
            outs["az"] = cmd[cmd.index("--azimuth") + 1]
        if mode == "composite":
            cmd.append("--shading")
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        outs[n] = np.load(out)
    assert outs[4].shape == (40, 48, 4) and outs[4][..., 3].max() > 0
    if mode == "composite":
        assert psnr(outs[4], outs[1]) >= 50
        np.testing.assert_allclose(outs[4], outs[1], atol=1e-6)
    else:
        np.testing.assert_array_equal(outs[4], outs[1])


@pytest.mark.skipif(MPIRUN is None, reason="OpenMPI (mpirun) not installed")
def test_cli_render_mpi_gives_the_same_picture(tmp_path):
    """`cube3 render FILE --mpi 4`: the ranks read their bricks straight from the raw file."""
    pytest.importorskip("mpi4py")
    from cube3.image_io import read_image

    n = 36
    z, y, x = np.mgrid[:n, :n, :n] / (n - 1) - 0.5
    vol = (np.exp(-((np.sqrt(x * x + y * y + z * z) - 0.3) ** 2) / 0.005) * 60000).astype(np.uint16)
    raw = tmp_path / "shell.raw"
    vol.tofile(raw)
    imgs = {}
    for ranks in (0, 4):
        out = tmp_path / f"o{ranks}.exr"
        r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", str(raw), "--dims", f"{n}x{n}x{n}",
                            "--dtype", "uint16", "-o", str(out), "--size", "64x48", "--azimuth", "30",
                            "--elevation", "20", "--shading", "--mpi", str(ranks)],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        imgs[ranks] = read_image(out)
    assert imgs[4][..., 3].max() > 0.5
    # against the fast engine (float, LUT classification) in one process
    assert psnr(imgs[4], imgs[0]) >= 50


@pytest.mark.skipif(MPIRUN is None, reason="OpenMPI (mpirun) not installed")
def test_cli_render_mpi_of_a_sheared_nifti_gives_the_same_picture(tmp_path):
    """A gantry-tilted, turned, mirrored grid (a sheared NIfTI sform): the ranks hold their bricks
    in its grid frame with its shear, the camera moved by its rigid part."""
    pytest.importorskip("mpi4py")
    from cube3.image_io import read_image
    from test_sheared_volumes import sheared_nifti, tilt

    vf = sheared_nifti(tmp_path, "tilted", tilt(15.0, rotate=25.0, mirror=True))
    imgs = {}
    for ranks in (0, 3):
        out = tmp_path / f"o{ranks}.exr"
        r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", vf.path, "-o", str(out), "--size",
                            "64x48", "--azimuth", "30", "--elevation", "20", "--shading", "--mpi", str(ranks)],
                           capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stdout + r.stderr
        imgs[ranks] = read_image(out)
    assert imgs[3][..., 3].max() > 0.3
    assert psnr(imgs[3], imgs[0]) >= 50


# The fast engine renders brick requests on the kernel CUBE3_FAST_KERNEL picks, as whole frames:
# the SIMD march (composite, MIP, MinIP; AVX-512 falls back to AVX2 where the CPU lacks it) or
# the scalar kernel (asked for, or first opaque, which only it renders).
@pytest.mark.parametrize("kernel", ["scalar", "avx2", "avx512"])
@pytest.mark.parametrize("mode", ["composite", "first_opaque", "mip", "minip"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_fast_bricks_equal_one_fast_brick_and_agree_with_the_exact_path(monkeypatch, kernel, mode, dtype):
    monkeypatch.setenv("CUBE3_FAST_KERNEL", kernel)
    rng = np.random.default_rng()
    data, spacing, origin, tf = case(rng)
    data = (data / 65535.0).astype(np.float32) if dtype == np.float32 else data.astype(dtype) if dtype == np.uint16 \
        else (data >> 8).astype(np.uint8)
    fast, exact = Device(engine="fast"), Device(engine="sim")  # sim runs bricks on the exact caster
    vol = fast.load_volume(data, spacing=spacing, origin=origin)
    cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-70, 70)),
                         parallel=bool(rng.integers(2)), zoom=float(rng.uniform(0.9, 1.4)))
    kw = dict(spacing=spacing, origin=origin, mode=mode, transfer_function=tf,
              shading=mode in ("composite", "first_opaque") and bool(rng.integers(2)),
              sample_distance=float(min(spacing) * rng.uniform(0.4, 1.2)))
    if rng.integers(2):  # a clip plane through the middle, random normal
        c = np.array(origin) + np.array(spacing) * (np.array(data.shape[::-1]) - 1) / 2
        kw["clip_planes"] = [(tuple(c), tuple(rng.normal(size=3)))]
    if rng.integers(2):  # nearly opaque: brick rays stop early (at opacity 1 - 2^-23)
        kw["transfer_function"] = TransferFunction(color=[(0, 0.9, 0.1, 0.1), (1, 0.2, 0.3, 1)],
                                                   opacity=[(0, 0.9), (1, 1.0)])
    nranks = int(rng.integers(2, 6))
    one = render_local(data, 1, cam, 40, 32, renderer=device_renderer(fast), **kw)
    st = fast.stats()
    assert st.get("brick_path") == 1 and "exact_path" not in st, st
    if kernel == "scalar" or mode == "first_opaque" or not cpu_has("avx2"):
        assert st["simd_lanes"] == 1, st
    else:
        assert st["simd_lanes"] > 1, st
        check_used(fast, kernel, mode)
    many = render_local(data, nranks, cam, 40, 32, renderer=device_renderer(fast), **kw)
    if mode in ("mip", "minip"):
        np.testing.assert_array_equal(many, one)
    else:
        np.testing.assert_allclose(many, one, atol=1e-6)
    ref = render_local(data, nranks, cam, 40, 32, renderer=device_renderer(exact), **kw)
    assert exact.stats().get("brick_path") == 1
    p = psnr(many, ref)
    assert p >= 45, f"{mode} {dtype.__name__} {nranks} bricks: fast vs exact brick path PSNR {p:.1f} dB"
    assert many[..., 3].max() > 0


def test_fast_brick_of_a_larger_volume_samples_only_its_share():
    """A brick's rays are cut to its own box: far fewer samples than the whole lattice."""
    rng = np.random.default_rng()
    data = (rng.random((40, 40, 40)) * 65535).astype(np.uint16)
    dev = Device(engine="fast")
    cam = Camera.framing((0, 39, 0, 39, 0, 39), azimuth=30, elevation=20)
    kw = dict(mode="mip", transfer_function=TransferFunction(), renderer=device_renderer(dev))
    render_local(data, 1, cam, 32, 32, **kw)
    whole = dev.stats()["samples"]
    render_local(data, 8, cam, 32, 32, **kw)  # the last brick rendered holds 1/8 of the volume
    assert 0 < dev.stats()["samples"] < 0.3 * whole, (dev.stats()["samples"], whole)
