"""`cube3 --help` and every subcommand's --help print examples; `cube3 render` makes a real picture."""
import subprocess
import sys

import numpy as np
import pytest


def cube3(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "cube3_app.cli", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize("cmd", [[], ["serve"], ["render"], ["scan"], ["view"], ["bench"]])
def test_help_has_examples(cmd):
    r = cube3(*cmd, "--help")
    assert r.returncode == 0, r.stderr
    assert "examples:" in r.stdout and "cube3 " in r.stdout


def test_render_a_vti_file(tmp_path):
    import pyvista as pv

    from cube3.image_io import read_image

    n = 24
    z, y, x = np.mgrid[:n, :n, :n]
    vol = (np.exp(-((x - 12) ** 2 + (y - 12) ** 2 + (z - 12) ** 2) / 40.0) * 1000).astype(np.uint16)
    grid = pv.ImageData(dimensions=(n, n, n), spacing=(1, 1, 1))
    grid.point_data["density"] = vol.reshape(-1)
    path = tmp_path / "blob.vti"
    grid.save(path)
    out = tmp_path / "blob.png"
    r = cube3("render", str(path), "-o", str(out), "--size", "64x48", "--mode", "mip")
    assert r.returncode == 0, r.stderr
    img = read_image(out)
    assert img.shape == (48, 64, 4)
    assert img[24, 32, 0] > 0.9 and img[0, 0, 3] < 0.05  # bright centre, empty corner


def test_render_missing_file_is_a_clear_error(tmp_path):
    r = cube3("render", str(tmp_path / "nope.vti"), "-o", str(tmp_path / "x.png"))
    assert r.returncode == 3 and "nope.vti" in r.stderr  # 3: the input cannot be read
