"""The `cube3` command as a person drives it (issue 15, items 7-9): recordings kept by default,
network errors to act on, one exit code per failure kind, and the papercuts. Real `cube3`
subprocesses, a real server on a localhost port, real files written with nibabel."""
from __future__ import annotations

import os
import pty
import socket
import subprocess
import sys
import time

import nibabel as nib
import numpy as np
import pytest

from conftest import ServerProcess
from cube3_app import exits


def cube3(*args, env=None, timeout=120):
    return subprocess.run([sys.executable, "-m", "cube3_app.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **(env or {})})


def unused_address() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"127.0.0.1:{s.getsockname()[1]}"  # closed again: nothing listens there


def nifti(path, steps: int = 1, tr: float = 0.0, units: str = "sec"):
    rng = np.random.default_rng(1)
    data = (rng.random((12, 10, 8, steps) if steps > 1 else (12, 10, 8)) * 1000).astype(np.int16)
    img = nib.Nifti1Image(data, np.diag([2.0, 2.0, 3.0, 1.0]))
    img.header.set_xyzt_units("mm", units)
    if steps > 1:
        img.header["pixdim"][4] = tr
    nib.save(img, str(path))
    return path


def truncated(path, keep: float = 0.8):
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])
    return path


# ------------------------------------------------------------ 7. nothing lost by default

def test_serve_records_into_the_data_folder_and_keeps_it(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))  # the server subprocess inherits it
    folder = tmp_path / "xdg" / "cube3" / "recordings"
    srv = ServerProcess(default_recording=True)
    assert f"recording time series in {folder} (kept after shutdown)" in srv.lines[-1], srv.lines
    r = cube3("scan", "--server", srv.address, "--dataset", "kept", "--simulate", "heart", "--dims", "12",
              "--steps", "3", "--rate", "0")
    assert r.returncode == 0, r.stderr
    assert "3 of 3 steps recorded" in r.stdout, r.stdout
    assert f"on the server in {folder / 'kept.ome.zarr'} (kept)" in r.stdout, r.stdout
    srv.stop()
    assert (folder / "kept.ome.zarr").is_dir()
    again = ServerProcess(default_recording=True)
    r = cube3("datasets", "--server", again.address)
    again.stop()
    assert r.returncode == 0 and "kept" in r.stdout and "3 steps" in r.stdout, r.stdout + r.stderr


def test_record_dir_temp_says_it_is_temporary_and_is_gone_after_shutdown():
    srv = ServerProcess("--record-dir", "temp")
    assert "(a temporary folder, deleted at shutdown)" in srv.lines[-1], srv.lines
    r = cube3("scan", "--server", srv.address, "--dataset", "gone", "--simulate", "blobs", "--dims", "8", "--steps",
              "1", "--rate", "0")
    assert r.returncode == 0 and "a temporary folder, deleted when the server stops" in r.stdout, r.stdout
    assert os.path.isdir(srv.recordings)
    srv.stop()
    assert not os.path.exists(srv.recordings)


def test_serve_help_documents_the_default_folder():
    r = cube3("serve", "--help")
    assert "$XDG_DATA_HOME/cube3/recordings" in r.stdout and "~/.local/share/cube3/recordings" in r.stdout
    assert "'temp'" in r.stdout


# ------------------------------------------------------------ 8. network errors a person can act on

def test_cannot_connect_is_said_within_seconds_by_every_command(tmp_path):
    address = unused_address()
    volume = nifti(tmp_path / "v.nii.gz")
    commands = {
        "view": ["view", "--server", address, "--dataset", "x"],
        "scan": ["scan", "--server", address, "--dataset", "x", "--simulate", "heart", "--dims", "8"],
        "upload": ["upload", str(volume), "--server", address, "--dataset", "x"],
        "datasets": ["datasets", "--server", address],
        "render": ["render", "--server", address, "x", "-o", str(tmp_path / "x.png")],
    }
    t0 = time.monotonic()
    procs = {name: subprocess.Popen([sys.executable, "-m", "cube3_app.cli", *argv], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True) for name, argv in commands.items()}
    results = {name: p.communicate(timeout=60) for name, p in procs.items()}
    elapsed = time.monotonic() - t0
    for name, p in procs.items():
        err = results[name][1]
        assert p.returncode == exits.UNREACHABLE, (name, p.returncode, err)
        assert f"cannot connect to {address} — is `cube3 serve` running?" in err, (name, err)
        assert "Traceback" not in err and err.count("\n") == 1, (name, err)
    assert elapsed < 10, elapsed  # 3 s of --connect-timeout each, side by side, and Python's start


@pytest.mark.parametrize("argv, words", [
    (["view", "--dataset", "x", "--size", "0x0"], "--size '0x0'"),
    (["view", "--dataset", "x", "--frames", "0"], "--frames 0"),
    (["view", "--dataset", "x", "--timeout", "0"], "--timeout 0"),
    (["view", "--dataset", "x", "--zoom", "-1"], "--zoom -1"),
    (["view", "--dataset", "x", "--camera", "eye=1,2,3"], "--camera: unknown key 'eye'"),
    (["view", "--dataset", "x", "--server", "localhost"], "--server 'localhost' must be HOST:PORT"),
    (["scan", "--dataset", "x", "--simulate", "heart", "--steps", "0"], "--steps 0"),
    (["scan", "--dataset", "x", "--simulate", "heart", "--dims", "8x9x8"], "a simulated series is a cube"),
    (["render", "--server", "SERVER", "x", "-o", "x.png", "--size", "0x0"], "--size '0x0'"),
    (["render", "--server", "SERVER", "x", "-o", "x.bmp"], "unknown output type .bmp"),
    (["datasets", "--connect-timeout", "0"], "--connect-timeout 0"),
])
def test_arguments_are_checked_before_connecting(argv, words):
    """Exit 2 with the argument named, against an address nothing listens on (6 would mean it
    connected first)."""
    address = unused_address()
    argv = [address if a == "SERVER" else a for a in argv]
    if "--server" not in argv:
        argv += ["--server", address]
    r = cube3(*argv)
    assert r.returncode == exits.USAGE and words in r.stderr, (r.returncode, r.stderr)


def test_no_frame_within_timeout_is_its_own_error(server):
    """A series whose producer is connected but sends nothing more: the viewer gives up after
    --timeout with exit 7, not the words of a refused connection."""
    from cube3_client import Client

    with Client(server.address) as c, c.acquire("stalled", (8, 8, 8), np.uint16, scalar_range=(0, 100)) as acq:
        acq.send_step(0, np.full((8, 8, 8), 50, np.uint16))
        assert acq.next_ack(30).step == 0
        r = cube3("view", "--server", server.address, "--dataset", "stalled", "--frames", "3", "--timeout", "2",
                  "--size", "16x16")
    assert r.returncode == exits.TIMEOUT, (r.returncode, r.stderr)
    assert "no frame within --timeout 2 s" in r.stderr and "cannot connect" not in r.stderr, r.stderr


def test_scan_shows_a_progress_bar_and_a_summary(server):
    """On a terminal (a pty for stderr): rich's bar, then the summary; never a line per step."""
    leader, follower = pty.openpty()
    p = subprocess.Popen([sys.executable, "-m", "cube3_app.cli", "scan", "--server", server.address, "--dataset",
                          "bar", "--simulate", "blobs", "--dims", "8", "--steps", "5", "--rate", "0"],
                         stdout=subprocess.PIPE, stderr=follower, text=True)
    os.close(follower)
    out, _ = p.communicate(timeout=120)
    chunks = []
    while True:
        try:
            chunk = os.read(leader, 65536)
        except OSError:
            break
        if not chunk:
            break
        chunks.append(chunk)
    os.close(leader)
    err = b"".join(chunks).decode(errors="replace")
    assert p.returncode == 0, out + err
    assert "steps recorded" in err and "━" in err, err  # the bar
    assert "5 of 5 steps recorded" in out and "acknowledged (recorded in" not in out + err, out


# ------------------------------------------------------------ 9. papercuts

@pytest.mark.parametrize("argv, meant", [
    (["render", "x.nii", "-o", "x.png", "--preset", "mr-brian"], "'mr-brain'"),
    (["view", "--dataset", "x", "--mode", "mipp"], "'mip'"),
    (["scan", "--dataset", "x", "--simulate", "hart"], "'heart'"),
    (["rendr", "x.nii"], "'render'"),
])
def test_a_misspelt_choice_is_one_line_with_did_you_mean(argv, meant):
    r = cube3(*argv)
    assert r.returncode == exits.USAGE, r.stderr
    assert f"did you mean {meant}?" in r.stderr and "usage:" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 2, r.stderr  # the error and "(see ... --help)"


def test_help_shows_the_pattern_as_typed_and_the_exit_codes():
    r = cube3("render", "--help")
    assert "f_%04d.png" in r.stdout and "%%" not in r.stdout, r.stdout
    top = cube3("--help").stdout
    for code, words in [(2, "bad command line"), (3, "input file cannot be read"), (5, "server refused"),
                        (6, "cannot connect"), (7, "no frame")]:
        assert f"  {code}    " in top and words in top, top


def test_a_truncated_file_is_the_same_exit_code_in_scan_and_render(tmp_path):
    bad = truncated(nifti(tmp_path / "cut.nii"), keep=0.5)
    scan = cube3("scan", "--server", unused_address(), "--dataset", "x", "--file", str(bad))
    render = cube3("render", str(bad), "-o", str(tmp_path / "x.png"))
    assert scan.returncode == render.returncode == exits.INPUT, (scan.stderr, render.stderr)
    assert "cut.nii" in scan.stderr and "cut.nii" in render.stderr


@pytest.mark.parametrize("name", ["cut4d.nii", "cut4d.nii.gz"])
def test_time_0_of_a_truncated_4d_file_is_an_error(tmp_path, name):
    bad = truncated(nifti(tmp_path / name, steps=3, tr=2.0), keep=0.8)
    r = cube3("render", str(bad), "-o", str(tmp_path / "x.png"), "--time", "0", "--size", "16x16")
    assert r.returncode == exits.INPUT and "truncated" in r.stderr and name in r.stderr, r.stderr
    assert not (tmp_path / "x.png").exists()


@pytest.mark.parametrize("tr, units, fps, ms", [(2.0, "sec", None, 2000), (1500.0, "msec", None, 1500),
                                                (2.0, "sec", "10", 100)])
def test_a_4d_movie_plays_at_the_series_time_step(tmp_path, tr, units, fps, ms):
    from PIL import Image

    src = nifti(tmp_path / "fmri.nii.gz", steps=2, tr=tr, units=units)
    out = tmp_path / "fmri.gif"
    r = cube3("render", str(src), "-o", str(out), "--time", "all", "--size", "16x16", *(["--fps", fps] if fps else []))
    assert r.returncode == 0, r.stderr
    with Image.open(out) as gif:
        assert gif.n_frames == 2 and gif.info["duration"] == ms, gif.info


def test_mpi_without_mpi4py_says_install_the_extra_once(tmp_path):
    """OpenMPI there (a stand-in mpirun that would leave a mark), mpi4py not (a package that
    fails to import, first on the path): the hint, once, and mpirun never started."""
    bin_dir, shadow = tmp_path / "bin", tmp_path / "shadow" / "mpi4py"
    bin_dir.mkdir()
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('No module named mpi4py')\n")
    mark = tmp_path / "mpirun-started"
    (bin_dir / "mpirun").write_text(f"#!/bin/sh\ntouch {mark}\nexit 1\n")
    (bin_dir / "mpirun").chmod(0o755)
    src = nifti(tmp_path / "v.nii.gz")
    r = cube3("render", str(src), "-o", str(tmp_path / "x.png"), "--mpi", "4", "--size", "16x16",
              env={"PATH": f"{bin_dir}:{os.environ['PATH']}", "PYTHONPATH": str(tmp_path / "shadow")})
    assert r.returncode == exits.USAGE, r.stderr
    assert r.stderr.count("install the mpi extra: pip install 'cube3[mpi]'") == 1, r.stderr
    assert "Traceback" not in r.stderr and not mark.exists(), r.stderr


@pytest.mark.parametrize("frames", [2, 5])
def test_view_shows_every_step_of_a_series_and_ends_with_it(server, frames):
    """The viewer watches before the series exists; 2 steps come as fast as the server takes
    them. It shows both (not only the latest) and ends when the series does: with --frames 2
    at the second step, with --frames 5 when the producer finishes (not at --timeout 600)."""
    view = subprocess.Popen([sys.executable, "-m", "cube3_app.cli", "view", "--server", server.address, "--dataset",
                             f"two{frames}", "--frames", str(frames), "--timeout", "600", "--size", "16x16"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    scan = cube3("scan", "--server", server.address, "--dataset", f"two{frames}", "--simulate", "blobs", "--dims",
                 "16", "--steps", "2", "--rate", "0")
    assert scan.returncode == 0, scan.stderr
    out, err = view.communicate(timeout=120)
    assert view.returncode == 0, out + err
    assert "steps 0..1 (2 distinct)" in out, out + err
    if frames > 2:
        assert "the series ended (its producer finished) at step 1" in err, err
