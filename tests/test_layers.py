"""The Python layers (pyproject.toml [tool.importlinter]): device <- wire <- server | client <-
app <- bench, no cycles inside a package, and a remote client that runs without the compiled
device. import-linter checks the installed packages; planted violations prove it would fail."""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

from conftest import REPO

PACKAGES = ("cube3", "cube3_wire", "cube3_server", "cube3_client", "cube3_app", "cube3_bench")
LINT = str(Path(sys.executable).with_name("lint-imports"))


def lint(config: Path, pythonpath: str | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    return subprocess.run([LINT, "--no-cache", str(config)], capture_output=True, text=True, env=env,
                          cwd=config.parent, timeout=300)


def test_the_layers_hold():
    r = lint(REPO / "pyproject.toml")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


def _copy_packages(tmp_path: Path) -> Path:
    """The installed packages' Python sources, copied to edit (compiled files left out)."""
    root = tmp_path / "site"
    for name in PACKAGES:
        src = Path(importlib.util.find_spec(name).submodule_search_locations[0])
        shutil.copytree(src, root / name, ignore=shutil.ignore_patterns("*.so", "__pycache__", "static"))
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    return root


def test_an_upward_import_or_a_cycle_breaks_the_contracts(tmp_path):
    root = _copy_packages(tmp_path)
    assert lint(tmp_path / "pyproject.toml", str(root)).returncode == 0
    plants = {
        "cube3_wire/names.py": "import cube3_server.errors  # upward: the wire reaching into the server\n",
        "cube3_client/frames.py": "from cube3 import device  # the client library needing the compiled device\n",
        "cube3_server/looks.py": "import cube3_client  # server and client are independent\n",
        "cube3/vocabulary.py": "from . import shading  # with shading -> vocabulary below: a cycle\n",
        "cube3/shading.py": "from . import vocabulary\n",
    }
    for rel, line in plants.items():
        with open(root / rel, "a", encoding="utf-8") as f:
            f.write(line)
    r = lint(tmp_path / "pyproject.toml", str(root))
    assert r.returncode != 0
    out = r.stdout
    assert "3 broken" in out, out
    for text in ("cube3_wire.names -> cube3_server.errors", "cube3_client.frames -> cube3.device",
                 "cube3_server.looks -> cube3_client", "No cycles are allowed in cube3."):
        assert text in out, out


REMOTE_VIEWER = textwrap.dedent("""
    import sys
    sys.modules["cube3._core"] = None          # the compiled device is not there
    import numpy as np
    import cube3
    from cube3_client import Client
    address = sys.argv[1]
    with Client(address) as c:
        c.wait_ready(20)
        info = c.get_dataset("shell")
        cam = cube3.Camera.framing((0, info.dims[0] - 1, 0, info.dims[1] - 1, 0, info.dims[2] - 1), azimuth=30)
        got = []
        with c.stream("shell", cam, 64, 48, transfer_function="mr-brain", encoding="rgba8") as s:
            for k in range(3):
                f = s.next(30)
                img = f.image()
                assert img.shape == (f.height, f.width, 4) and img.dtype == np.uint8, img.shape
                got.append(int(img[..., 3].max()))
                s.set_camera(cam.orbit(azimuth=10 * (k + 1)))
    loaded = sorted(m for m in sys.modules if m.startswith("cube3"))
    assert "cube3.device" not in loaded and "cube3.mesh" not in loaded, loaded
    print("frames", len(got), "alpha", got)
""")


def test_a_remote_viewer_streams_frames_without_the_compiled_core(server, tmp_path):
    script = tmp_path / "viewer.py"
    script.write_text(REMOTE_VIEWER)
    r = subprocess.run([sys.executable, str(script), server.address], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "frames 3" in r.stdout
    alphas = [int(v) for v in r.stdout.split("alpha [")[1].rstrip("]\n").split(",")]
    assert min(alphas) > 0, "the frames are empty"
