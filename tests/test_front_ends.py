"""Every front end draws the same picture: one dataset, one preset, one camera, through
`cube3 render FILE` (the embedded device), `cube3 render --server`, `cube3 view` and the browser
viewer (Debian's Chromium, the page's "screenshot" button), all lossless at the same size; every
pair agrees to PSNR >= 45 dB. The presets are resolved from the data on each side (mr-brain:
percentiles; labels: the 2D label table the wire does not carry), so this checks that the
server resolves a named preset exactly as the command does."""
from __future__ import annotations

import itertools
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import ServerProcess

W, H = 160, 120
CAMERA = ["--azimuth", "35", "--elevation", "25", "--zoom", "1.3"]


def volume() -> np.ndarray:
    """An MR-like volume: a shell with two inner blobs of different brightness, on noise."""
    rng = np.random.default_rng(7)
    z, y, x = np.mgrid[:36, :44, :52].astype(np.float32)
    r = np.sqrt(((x - 26) / 22) ** 2 + ((y - 22) / 18) ** 2 + ((z - 18) / 15) ** 2)
    v = 900 * np.exp(-((r - 0.85) / 0.08) ** 2)
    v += 1500 * np.exp(-((x - 18) ** 2 + (y - 20) ** 2 + (z - 16) ** 2) / 30.0)
    v += 700 * np.exp(-((x - 34) ** 2 + (y - 26) ** 2 + (z - 20) ** 2) / 50.0)
    v += rng.normal(0, 20, v.shape)
    return np.clip(v, 0, 65535).astype(np.uint16)


def labels() -> np.ndarray:
    z, y, x = np.mgrid[:30, :34, :40]
    lab = np.zeros((30, 34, 40), np.uint8)
    lab[((x - 14) ** 2 + (y - 17) ** 2 + (z - 15) ** 2) < 64] = 1
    lab[((x - 27) ** 2 + (y - 17) ** 2 + (z - 15) ** 2) < 49] = 3
    lab[4:8, 6:28, 8:32] = 2
    return lab


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return float("inf") if mse == 0 else 10 * np.log10(1.0 / mse)


def read(path) -> np.ndarray:
    from cube3.image_io import read_image

    return read_image(path)


def cube3_cmd(*args: str) -> str:
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", *args], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, f"cube3 {' '.join(args)}\n{r.stdout}\n{r.stderr}"
    return r.stdout


def browser_frame(web_url: str, dataset: str, preset: str, out_dir) -> np.ndarray:
    """The still frame of the page's view, saved by its "screenshot" button (the full-size PNG still)."""
    from test_web_viewer import CHROMIUM, STILL, browser_page, wait_for

    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (scripts/setup_system.sh installs it)")
    url = (f"{web_url}?dataset={dataset}&width={W}&height={H}&azimuth=35&elevation=25&zoom=1.3"
           f"&preset={preset}&mode=composite&encoding=png")
    with browser_page(url, out_dir / "profile") as (page, _errors):
        wait_for(page, f"window.cube3.frames > 0 && {STILL} && window.cube3.lastFrame.width === {W}")
        with page.expect_download() as dl:
            page.click("#screenshot")
        path = out_dir / "browser.png"
        dl.value.save_as(str(path))
    return read(path)


@pytest.mark.parametrize("case", ["mr-brain", "labels"])
def test_every_front_end_draws_the_same_picture(tmp_path, case):
    import pyvista as pv

    from cube3 import io
    from cube3_client import Client

    data = volume() if case == "mr-brain" else labels()
    grid = pv.ImageData(dimensions=data.shape[::-1], spacing=(0.9, 1.1, 1.3), origin=(-5.0, 2.0, 1.0))
    grid.point_data["values"] = data.reshape(-1)
    path = tmp_path / f"{case}.vti"
    grid.save(path)
    vf = io.load(str(path))  # what the command reads, uploaded as it is

    srv = ServerProcess("--web", "--web-port", "0")
    try:
        web_url = "http://127.0.0.1:{}/".format(re.search(r"web viewer on http://[\d.]+:(\d+)/",
                                                          "".join(srv.lines)).group(1))
        with Client(srv.address, client_name="test uploader") as c:  # the dataset lives with this session
            c.wait_ready(20)
            c.upload_volume(case, vf.data, spacing=vf.spacing, origin=vf.origin, publish=True)
            common = ["--preset", case, "--size", f"{W}x{H}", "--mode", "composite", *CAMERA]
            cube3_cmd("render", str(path), "-o", str(tmp_path / "local.png"), "-q", *common)
            cube3_cmd("render", case, "--server", srv.address, "-o", str(tmp_path / "remote.png"), "-q", *common)
            cube3_cmd("view", "--server", srv.address, "--dataset", case, "--frames", "1", "--encoding", "rgba8",
                      "--output", str(tmp_path / "view"), "--wait", "5", *common)
            images = {
                "cube3 render FILE": read(tmp_path / "local.png"),
                "cube3 render --server": read(tmp_path / "remote.png"),
                "cube3 view": read(next((tmp_path / "view").glob("frame_*.png"))),
                "browser viewer": browser_frame(web_url, case, case, tmp_path),
            }
    finally:
        srv.stop()
    for name, img in images.items():
        assert img.shape == (H, W, 4), (name, img.shape)
    local = images["cube3 render FILE"]
    assert (local[..., 3] > 0.1).mean() > 0.05, "the picture is empty: nothing to compare"
    for (na, a), (nb, b) in itertools.combinations(images.items(), 2):
        p = psnr(a, b)
        print(f"{case}: {na} vs {nb}: PSNR {p:.1f} dB")
        assert p >= 45.0, f"{na} vs {nb}: PSNR {p:.1f} dB < 45"


def test_options_that_cannot_apply_are_refused_not_ignored(tmp_path, server):
    from cube3_client import Client

    with Client(server.address) as c:
        c.wait_ready(20)
    for extra, text in ((["--colorbar"], "--colorbar needs the transfer function"),
                        (["--mpi", "2"], "--mpi renders a file on local MPI ranks"),
                        (["--engine", "sim"], "--engine picks the embedded device's engine"),
                        (["--orbit", "4"], "stream the orbit with `cube3 view --orbit`"),
                        (["--time", "all"], "cube3 view --replay"),
                        (["--size", "5000x64"], "each side of a server's frame must be in 1..4096")):
        r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", "shell", "--server", server.address,
                            "-o", str(tmp_path / "x.png"), *extra], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (extra, r.stdout, r.stderr)
        assert text in r.stderr, (extra, r.stderr)
        assert not (tmp_path / "x.png").exists()
