"""Projected tetrahedra against the float64 mesh reference (exact integration of the
piecewise-linear field along every ray, cube3.mesh_reference). Fresh random meshes,
views and transfer functions each run; the bound is stated in each test."""
import subprocess
import sys

import numpy as np
import pytest

import mesh_cases as mc
from cube3 import Camera, Device, TransferFunction
from cube3.mesh_reference import centroid_order, render_mesh_reference
from cube3.reference import psnr

W, H = 48, 40


@pytest.fixture(scope="module")
def dev():
    return Device()


def linear_tf(rng, scale):
    """Constant opacity and a two-point colour ramp: the renderer's model is then exact
    (constant tau, colour linear along every segment) up to its tables."""
    a = float(rng.uniform(0.2, 0.9)) ** (1 / scale)
    return TransferFunction(color=[(0, *rng.uniform(0, 1, 3)), (1, *rng.uniform(0, 1, 3))],
                            opacity=[(0, a), (1, a)])


def general_tf(rng, scale):
    """Varying opacity and a three-point colour map: tau varies along the rays."""
    xs = [0.0, float(rng.uniform(0.3, 0.7)), 1.0]
    return TransferFunction(color=[(x, *rng.uniform(0, 1, 3)) for x in xs],
                            opacity=[(0, float(rng.uniform(0, 0.3)) ** (1 / scale)),
                                     (1, float(rng.uniform(0.5, 0.95)) ** (1 / scale))])


@pytest.mark.parametrize("parallel", [False, True])
def test_constant_tau_matches_the_reference(dev, parallel):
    """Bound: max |error| <= 2e-4 per channel (tables of 1 - e^-x and of the
    Williams-Max weight, float accumulation); measured about 1e-5."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 300))
    cam = mc.random_camera(rng, mesh.bounds, parallel)
    tf = linear_tf(rng, 1.0)
    img = dev.render_mesh(mesh, cam, W, H, transfer_function=tf)
    ref = render_mesh_reference(mesh, cam, W, H, tf)
    assert img.shape == (H, W, 4) and img.dtype == np.float32
    err = float(np.abs(img - ref).max())
    assert ref[..., 3].max() > 0.3, "the view missed the mesh"
    assert err <= 2e-4, f"max error {err} (seed {seed}, camera {cam}, tf {tf.color.tolist()} {tf.opacity.tolist()})"
    assert dev.mesh_stats()["render"]["constant_tau"]


@pytest.mark.parametrize("parallel", [False, True])
def test_varying_tau_matches_the_reference(dev, parallel):
    """Bound: PSNR >= 45 dB and max |error| <= 0.03: tau and colour are taken linear
    between each segment's ends, and the colour weight uses the mean tau; measured
    about 65 dB."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 300))
    cam = mc.random_camera(rng, mesh.bounds, parallel)
    tf = general_tf(rng, 1.0)
    img = dev.render_mesh(mesh, cam, W, H, transfer_function=tf)
    ref = render_mesh_reference(mesh, cam, W, H, tf)
    p, err = psnr(img, ref), float(np.abs(img - ref).max())
    info = f"seed {seed}, camera {cam}, tf {tf.color.tolist()} {tf.opacity.tolist()}"
    assert p >= 45 and err <= 0.03, f"PSNR {p:.1f} dB, max error {err} ({info})"
    assert not dev.mesh_stats()["render"]["constant_tau"]


def test_mixed_cells_and_a_non_convex_mesh_match_the_reference(dev):
    """Same bound as constant tau (2e-4): the split into tetrahedra is the field's definition."""
    rng, seed = mc.new_rng()
    for grid in (mc.mixed_cells(rng, 3), mc.piston_in_cylinder(rng, res=16, maxvolume=0.02)):
        mesh = dev.load_mesh(grid)
        cam = mc.random_camera(rng, mesh.bounds)
        tf = linear_tf(rng, 1.0)
        img = dev.render_mesh(mesh, cam, W, H, transfer_function=tf)
        ref = render_mesh_reference(mesh, cam, W, H, tf)
        err = float(np.abs(img - ref).max())
        assert err <= 2e-4, f"max error {err} on {mesh} (seed {seed}, camera {cam})"


def test_the_order_matters_and_a_centroid_order_shows_it(dev):
    """On the centroid trap the exact order matches the reference and the centroid order does not."""
    from cube3 import Camera

    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.centroid_trap(rng))
    # Off the pixel grid: box edges exactly on pixel centres would test the tie rule, not the order.
    cam = Camera(position=(5.013, 5.029, 30), focal_point=(5.013, 5.029, 0), parallel_projection=True,
                 parallel_scale=8)
    tf = TransferFunction(color=[(0, 1, 0, 0), (1, 0, 0, 1)], opacity=[(0, 0.8), (1, 0.8)])
    ref = render_mesh_reference(mesh, cam, W, H, tf)
    good = dev.render_mesh(mesh, cam, W, H, transfer_function=tf)
    bad = dev.render_mesh(mesh, cam, W, H, transfer_function=tf, order=centroid_order(mesh, cam))
    assert np.abs(good - ref).max() <= 2e-4, f"seed {seed}"
    assert np.abs(bad - ref).max() > 0.01, f"seed {seed}"


def test_cube3_render_a_vtu_file(tmp_path):
    from cube3.image_io import read_image

    rng, _ = mc.new_rng()
    path = tmp_path / "mesh.vtu"
    mc.delaunay(rng, 200).save(path)
    out = tmp_path / "mesh.png"
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", str(path), "-o", str(out), "--size", "64x48"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    img = read_image(out)
    assert img.shape == (48, 64, 4)
    assert img[24, 32, 3] > 0.2 and img[0, 0, 3] < 0.05


def test_cube3_render_a_mesh_orbit(tmp_path):
    """--orbit N for a mesh: N frames, each sorted for its camera, to a movie or a sequence."""
    from cube3.image_io import read_image

    rng, _ = mc.new_rng()
    path = tmp_path / "mesh.vtu"
    mc.delaunay(rng, 200).save(path)

    def render(out, *extra):
        return subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", str(path), "-o", str(out),
                               "--size", "48x32", "--orbit", "4", *extra], capture_output=True, text=True, timeout=120)
    r = render(tmp_path / "seq" / "f_%02d.png", "--background", "black")
    assert r.returncode == 0 and "4 frames" in r.stdout, r.stdout + r.stderr
    frames = [read_image(tmp_path / "seq" / f"f_{k:02d}.png") for k in range(4)]
    assert all(f.shape == (32, 48, 4) for f in frames)
    assert max(float(abs(f[..., :3].astype(float) - frames[0][..., :3]).max()) for f in frames[1:]) > 0.05
    r = render(tmp_path / "orbit.mp4")
    assert r.returncode == 0 and (tmp_path / "orbit.mp4").stat().st_size > 0, r.stderr


@pytest.mark.parametrize("split", [False, True])
def test_rays_inside_shared_faces_count_once(dev, split):
    """An axis-aligned grid of hexahedra (or their tetrahedra) seen face on in parallel
    projection: many pixel rays run inside faces seen edge-on (the hexahedra's split
    around their centres has them on every diagonal), which both cells of the face
    would count. Exact: alpha = 1 - (1 - a)^depth on every pixel inside, <= 2e-4 (the
    tables); the float64 reference (its own tie rule for rays in a face's plane) to 1e-9."""
    import pyvista as pv

    rng, seed = mc.new_rng()
    m = int(rng.integers(2, 5))
    grid = pv.ImageData(dimensions=(m + 1,) * 3, spacing=(1 / m,) * 3).cast_to_unstructured_grid()
    grid.point_data["s"] = np.asarray(grid.points) @ rng.uniform(-1, 1, 3)
    if split:
        grid = grid.triangulate()
    mesh = dev.load_mesh(grid, "s")
    a = float(rng.uniform(0.3, 0.9))
    tf = TransferFunction(color=[(0, 1, 1, 1), (1, 1, 1, 1)], opacity=[(0, a), (1, a)])
    n = int(rng.integers(24, 60))
    cam = Camera(position=(0.5, 0.5, 4), focal_point=(0.5, 0.5, 0.5), parallel_projection=True, parallel_scale=0.6)
    img = dev.render_mesh(mesh, cam, n, n, transfer_function=tf)
    # Pixel centres strictly inside the unit square (one pixel from its edges).
    c = (np.arange(n) + 0.5 - n / 2) / (n / 2) * 0.6 + 0.5
    px = 1.2 / n
    inside = (c > px) & (c < 1 - px)
    alpha = img[..., 3][np.ix_(inside[::-1], inside)]
    err = float(np.abs(alpha - a).max())
    assert err <= 2e-4, f"alpha off by {err} (m {m}, split {split}, {n}^2, seed {seed})"
    ref = render_mesh_reference(mesh, cam, n, n, transfer_function=tf)[..., 3][np.ix_(inside[::-1], inside)]
    ref_err = float(np.abs(ref - a).max())
    assert ref_err <= 1e-9, f"reference alpha off by {ref_err} (m {m}, split {split}, {n}^2, seed {seed})"


def test_reused_records_give_a_fresh_frames_image(dev, monkeypatch):
    """A mesh keeps a frame's tetrahedron records between frames (docs/mesh.md, "Renderer"):
    a run of frames of one mesh (sizes, projections, the eye inside so that cells are behind
    it, then outside again) gives, frame by frame, the image and counts of a frame with new
    records (CUBE3_RENDER_SCRATCH=fresh)."""
    rng, seed = mc.new_rng()
    grid = mc.piston_in_cylinder(rng, res=12)
    mesh = dev.load_mesh(grid)
    b = np.asarray(mesh.bounds).reshape(3, 2)
    inside = Camera(position=tuple(b.mean(axis=1)), focal_point=tuple(b[:, 1]))
    views = [(mc.random_camera(rng, mesh.bounds, False), 64, 48), (inside, 40, 40),
             (mc.random_camera(rng, mesh.bounds, True), 32, 24), (mc.random_camera(rng, mesh.bounds, False), 72, 60)]
    tf = general_tf(rng, 1.0)
    kept = []
    for cam, w, h in views:
        kept.append((dev.render_mesh(mesh, cam, w, h, transfer_function=tf), dict(dev.mesh_stats()["render"])))
    assert kept[1][1]["tets_behind_camera"] > 0, f"no tetrahedron behind the camera inside the mesh (seed {seed})"
    monkeypatch.setenv("CUBE3_RENDER_SCRATCH", "fresh")
    for (cam, w, h), (img, st) in zip(views, kept, strict=True):
        fresh = dev.render_mesh(mesh, cam, w, h, transfer_function=tf)
        assert fresh[..., 3].max() > 0
        np.testing.assert_array_equal(img, fresh, err_msg=f"seed {seed}")
        fst = dev.mesh_stats()["render"]
        for k in ("tet_tile_draws", "tets_behind_camera", "fragments", "class1", "class2"):
            assert fst[k] == st[k], (k, seed)
