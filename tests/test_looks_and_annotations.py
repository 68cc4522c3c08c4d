"""The default look of a mesh (cube3.presets.bands: viridis with translucent iso-bands, the inside
visible), the same from `cube3 render` and from a server; and `--annotate`: the file name, the
time step and a scale bar of the right length in the data's units."""
import subprocess
import sys

import nibabel as nib
import numpy as np
import pytest

import cube3
from conftest import ServerProcess
from cube3 import presets
from cube3.annotate import annotate, nice_length, world_per_pixel
from cube3.image_io import read_image
from cube3.reference import psnr
from cube3_app.options import orbit_camera
from cube3_client import Client
from mesh_cases import new_rng, piston_in_cylinder


def cube3_cli(*args):
    return subprocess.run([sys.executable, "-m", "cube3_app.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def piston(tmp_path_factory):
    rng, seed = new_rng()
    print("seed", seed)
    grid = piston_in_cylinder(rng, res=20, maxvolume=0.01)
    grid.point_data["s"] = np.hypot(grid.points[:, 0], grid.points[:, 1]) + 0.5 * grid.points[:, 2]
    path = tmp_path_factory.mktemp("mesh") / "piston.vtu"
    grid.save(path)
    return path, grid


def test_the_default_mesh_look_shows_the_inside_and_every_front_end_uses_it(piston, tmp_path):
    path, grid = piston
    out = tmp_path / "m.exr"
    r = cube3_cli("render", path, "-o", out, "--size", "64x64", "--elevation", "20")
    assert r.returncode == 0, r.stderr
    assert f"preset {presets.DEFAULT_MESH_PRESET}" in r.stdout
    img = read_image(out)
    dev = cube3.Device()
    mesh = dev.load_mesh(grid, scalars="s")
    cam = orbit_camera(mesh.bounds, 0, 20)
    assert np.abs(img - dev.render_mesh(mesh, cam, 64, 64,
                                        transfer_function=presets.PresetRef("bands").resolve(
                                            mesh.scalars, extent=_diagonal(mesh.bounds)))).max() < 1e-5
    # the inner piston shows through the cylinder wall: take it away and the picture changes
    inner = np.linalg.norm(grid.cell_centers().points[:, :2], axis=1) < 0.75
    wall = dev.load_mesh(grid.extract_cells(np.flatnonzero(~inner)), scalars="s")
    tf = presets.with_range(presets.PresetRef("bands").resolve(mesh.scalars, extent=_diagonal(mesh.bounds)),
                            mesh.scalar_range)
    full, only_wall = (dev.render_mesh(m, cam, 64, 64, transfer_function=tf) for m in (mesh, wall))
    assert 0.2 < full[..., 3].max() < 0.995, "translucent, not an opaque shell"
    assert psnr(full, only_wall) < 30.0, "the inside is visible"
    # a server draws a mesh with no transfer function the same way
    srv = ServerProcess()
    try:
        with Client(srv.address) as c:
            c.wait_ready()
            c.upload_mesh("piston", grid, scalars="s")
            f = c.render("piston", cam, 64, 64, encoding="exr_float")
            assert np.abs(f.image() - img).max() < 1e-5
    finally:
        srv.stop()


def _diagonal(b):
    return float(np.linalg.norm([b[1] - b[0], b[3] - b[2], b[5] - b[4]]))


def test_the_scale_bar_has_the_length_it_says():
    cam = cube3.Camera(position=(0, 0, 10), focal_point=(0, 0, 0), parallel_projection=True, parallel_scale=50.0)
    frame = np.zeros((200, 300, 4), np.float32)
    per_px = world_per_pixel(cam, 200)
    assert per_px == 0.5
    length = nice_length(0.2 * 300 * per_px)
    assert length == 20.0  # 30 units would fit; the bar takes the nice length below it
    out = annotate(frame, ["head.nii.gz", "step 1 of 2"], cam, "mm")
    bar = np.flatnonzero(np.all(out[..., :4] == 1.0, axis=-1).sum(axis=1) >= 30)  # rows of the white bar
    assert bar.size, "no scale bar"
    assert int(np.all(out[bar[0]] == 1.0, axis=-1).sum()) == round(length / per_px)  # 40 px
    assert out[:20, :60, 3].max() > 0.5, "text at the top left"
    persp = cube3.Camera(position=(0, 0, 10), focal_point=(0, 0, 0), view_angle=90.0)
    assert world_per_pixel(persp, 200) == pytest.approx(2 * 10 * np.tan(np.radians(45)) / 200)


def test_render_annotate_marks_a_series_frame_in_its_corners(tmp_path):
    data = np.zeros((12, 12, 12, 2), np.uint16)
    data[3:9, 3:9, 3:9, :] = 1000
    img = nib.Nifti1Image(data, np.diag([2.0, 2.0, 2.0, 1.0]))
    img.header.set_xyzt_units("mm", "sec")
    nib.save(img, tmp_path / "run.nii.gz")
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    for out, extra in ((a, ["--annotate"]), (b, [])):
        r = cube3_cli("render", tmp_path / "run.nii.gz", "-o", out, "--time", "1", "--size", "160x120", *extra)
        assert r.returncode == 0, r.stderr
    diff = np.abs(read_image(a) - read_image(b)).max(axis=-1) > 1e-3
    rows, cols = np.nonzero(diff)
    assert rows.size, "--annotate drew nothing"
    assert np.all(cols < 160 // 2), "the text and the bar are at the left"
    assert rows.min() < 20 and rows.max() > 120 - 20, "text at the top, the scale bar at the bottom"
