"""`cube3 render` as a scientist uses it: real files in, pictures and movies out, exit codes."""
import json
import subprocess
import sys

import numpy as np
import pytest

from cube3.image_io import read_image, read_movie
from io_common import NX, NY, NZ, blob


def cube3(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "cube3_app.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def head(tmp_path):
    import nibabel as nib

    vol = blob(np.int16)
    img = nib.Nifti1Image(np.transpose(vol, (2, 1, 0)), np.diag([1.0, 1.0, 1.5, 1.0]))
    nib.save(img, str(tmp_path / "head.nii.gz"))
    return tmp_path / "head.nii.gz"


def test_the_issue_example(head, tmp_path):
    out = tmp_path / "out.png"
    r = cube3("render", head, "-o", out, "--preset", "mr-brain", "--azimuth", 30, "--elevation", 10,
              "--mode", "composite", "--size", "64x48")
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "nifti" in r.stdout
    img = read_image(out)
    assert img.shape == (48, 64, 4) and img[..., 3].max() > 0.2 and img[0, 0, 3] < 0.01


def test_camera_override_and_framing(head, tmp_path):
    a, b = tmp_path / "a.exr", tmp_path / "b.exr"
    assert cube3("render", head, "-o", a, "--size", "32x32", "--preset", "mip-grey").returncode == 0
    # the framing camera, spelled out with VTK values, gives the same picture
    import cube3 as c3

    # (a NIfTI is patient data, RAS: its default view is from the front, anterior)
    cam = c3.Camera.framing((0, NX - 1, 0, NY - 1, 0, 1.5 * (NZ - 1)), view="anterior")
    spec = json.dumps({"position": cam.position, "focal_point": cam.focal_point, "view_up": cam.view_up})
    r = cube3("render", head, "-o", b, "--size", "32x32", "--preset", "mip-grey", "--camera", spec)
    assert r.returncode == 0, r.stderr
    np.testing.assert_allclose(read_image(a), read_image(b), atol=1e-6)
    c = tmp_path / "c.exr"
    r = cube3("render", head, "-o", c, "--size", "32x32", "--preset", "mip-grey",
              "--camera", "position=0,-200,7 focal_point=10,8,8 view_up=0,0,1 view_angle=20")
    assert r.returncode == 0, r.stderr
    assert np.abs(read_image(c) - read_image(a)).max() > 0.1
    r = cube3("render", head, "-o", c, "--camera", "position=1,2")
    assert r.returncode == 2 and "camera.position" in r.stderr


def test_raw_options(tmp_path):
    vol = blob(np.uint16)
    vol.astype("<u2").tofile(tmp_path / "scan.raw")
    out = tmp_path / "scan.tif"
    r = cube3("render", tmp_path / "scan.raw", "--dims", f"{NX}x{NY}x{NZ}", "--dtype", "uint16",
              "--spacing", "0.5,0.5,1", "-o", out, "--size", "96x64", "--preset", "mip-grey", "--colorbar")
    assert r.returncode == 0, r.stderr
    assert read_image(out)[..., 3].max() > 0.9
    r = cube3("render", tmp_path / "scan.raw", "--dims", f"{NX}x{NY}x{NZ}", "--dtype", "uint8", "-o", out)
    assert r.returncode == 3 and "scan.raw: holds 7680 bytes" in r.stderr and "--dtype uint16" in r.stderr


def test_orbit_movie_and_sequence(head, tmp_path):
    r = cube3("render", head, "-o", tmp_path / "orbit.gif", "--orbit", 6, "--size", "32x24", "--preset", "mip-grey")
    assert r.returncode == 0, r.stderr
    frames = read_movie(tmp_path / "orbit.gif")
    assert len(frames) == 6
    assert np.abs(frames[0].astype(int) - frames[2].astype(int)).max() > 30  # the view turns
    r = cube3("render", head, "-o", tmp_path / "seq" / "f_%03d.png", "--orbit", 3, "--size", "16x16", "-q")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "seq").iterdir()) == ["f_000.png", "f_001.png", "f_002.png"]
    r = cube3("render", head, "-o", tmp_path / "one.png", "--orbit", 3)
    assert r.returncode == 2 and "3 frames need a movie" in r.stderr


def test_4d_playback_mp4(tmp_path):
    import nibabel as nib

    steps = [np.roll(blob(np.uint8), 4 * t, axis=2) for t in range(5)]
    nib.save(nib.Nifti1Image(np.stack([np.transpose(s, (2, 1, 0)) for s in steps], -1), np.eye(4)),
             str(tmp_path / "beat.nii.gz"))
    r = cube3("render", tmp_path / "beat.nii.gz", "-o", tmp_path / "beat.mp4", "--time", "all",
              "--size", "48x32", "--preset", "mip-grey", "--fps", 5)
    assert r.returncode == 0, r.stderr
    assert "5 frames" in r.stdout and "5 time steps" in r.stdout
    frames = read_movie(tmp_path / "beat.mp4")
    assert len(frames) == 5 and np.abs(frames[0].astype(int) - frames[4].astype(int)).max() > 30
    r = cube3("render", tmp_path / "beat.nii.gz", "-o", tmp_path / "t.png", "--time", 9)
    assert r.returncode == 2 and "has 5 time step(s), 0..4" in r.stderr


def test_labels_preset_on_the_frog(tmp_path):
    from pyvista import examples

    out = tmp_path / "frog.png"
    r = cube3("render", examples.frogtissuesfile, "-o", out, "--size", "48x32", "--background", "black")
    assert r.returncode == 0, r.stderr
    assert "preset labels" in r.stdout  # recognised as a label volume
    img = read_image(out)
    assert img[..., 3].min() == 1.0 and img[..., :3].max() > 0.3


@pytest.mark.parametrize("args,code,text", [
    (["missing.vti"], 3, "missing.vti: no such file"),
    (["IN", "--size", "12"], 2, "--size '12' must be WIDTHxHEIGHT"),
    (["IN", "-o", "x.bmpx"], 2, "unknown output type .bmpx"),
    (["IN", "--preset", "labels"], 2, "--preset labels needs a label volume"),
    (["IN", "--dims", "2x2x2"], 2, "need both --dims"),
    (["IN", "--range", "5", "1"], 2, "--range 5 1 must be increasing"),
])
def test_exit_codes(head, tmp_path, args, code, text):
    args = [str(head) if a == "IN" else (str(tmp_path / a) if a.endswith(".vti") else a) for a in args]
    if "-o" not in args:
        args += ["-o", str(tmp_path / "x.png")]
    r = cube3("render", *args)
    assert r.returncode == code, (r.returncode, r.stderr)
    assert text in r.stderr


def test_unwritable_output_is_exit_4(head, tmp_path):
    (tmp_path / "file").write_text("")
    r = cube3("render", head, "-o", tmp_path / "file" / "x.png", "--size", "8x8")
    assert r.returncode == 4, (r.returncode, r.stderr)
    assert "x.png" in r.stderr


def test_help_lists_formats_presets_and_exit_codes():
    r = cube3("render", "--help")
    assert r.returncode == 0
    for word in ("examples:", "--preset mr-brain", "ct-bone", "labels", "--dims", "--orbit", ".mp4", "exit codes"):
        assert word in r.stdout, word
