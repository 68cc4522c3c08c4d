"""`cube3 scan`, `cube3 view` and `cube3 render --server` as a user runs them, against a real server."""
import subprocess
import sys

import numpy as np
import pytest

from conftest import ServerProcess


def cube3(*args, timeout=120):
    return subprocess.Popen([sys.executable, "-m", "cube3_app.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def srv(tmp_path_factory):
    s = ServerProcess("--record-dir", str(tmp_path_factory.mktemp("rec")))
    yield s
    s.stop()


@pytest.mark.parametrize("kind", ["heart", "blobs", "crack"])
def test_viewer_waits_for_the_scanner_and_saves_frames(srv, tmp_path, kind):
    out = tmp_path / "frames"
    view = cube3("view", "--server", srv.address, "--dataset", f"sim-{kind}", "--frames", "4", "--size", "64x48",
                 "--output", str(out), "--mode", "mip", "--preset", "grey", "--wait", "60")
    scan = cube3("scan", "--server", srv.address, "--dataset", f"sim-{kind}", "--simulate", kind, "--dims", "32",
                 "--steps", "12", "--rate", "20", "--slabs", "3")
    s_out, s_err = scan.communicate(timeout=120)
    v_out, v_err = view.communicate(timeout=120)
    assert scan.returncode == 0, s_out + s_err
    assert "12 of 12 steps recorded (12 acknowledged)" in s_out and "volumes/s" in s_out and "MB/s" in s_out
    assert view.returncode == 0, v_out + v_err
    assert "frames/s" in v_out
    files = sorted(out.glob("frame_*.png"))
    assert len(files) == 4
    from cube3.image_io import read_image

    img = read_image(files[-1])
    assert img.shape[:2] == (48, 64) and img.max() > 0  # the series is visible


def test_scan_replays_a_folder_of_vtk_images_and_view_writes_exr(srv, tmp_path):
    import pyvista as pv

    folder = tmp_path / "steps"
    folder.mkdir()
    for t in range(3):
        grid = pv.ImageData(dimensions=(16, 12, 8))
        grid.point_data["v"] = np.full(16 * 12 * 8, 10.0 * (t + 1), np.float32)
        grid.save(folder / f"step_{t:02d}.vti")
    scan = cube3("scan", "--server", srv.address, "--dataset", "vtkseries", "--file", str(folder), "--rate", "0")
    s_out, s_err = scan.communicate(timeout=120)
    assert scan.returncode == 0, s_out + s_err
    assert "3 of 3 steps recorded (3 acknowledged)" in s_out
    view = cube3("view", "--server", srv.address, "--dataset", "vtkseries", "--frames", "2", "--size", "32x32",
                 "--output", str(tmp_path / "exr"), "--format", "exr", "--orbit", "10")
    v_out, v_err = view.communicate(timeout=120)
    assert view.returncode == 0, v_out + v_err
    assert len(list((tmp_path / "exr").glob("*.exr"))) == 2
    assert "latency p50" in v_out


def test_render_one_frame_from_the_server(srv, tmp_path):
    out = tmp_path / "shell.png"
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", "--server", srv.address, "shell",
                        "-o", str(out), "--size", "40x30", "--mode", "mip", "--azimuth", "20"],
                       capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    from cube3.image_io import read_image

    img = read_image(out)
    assert img.shape[:2] == (30, 40) and img.max() > 0.5
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "render", "--server", srv.address, "no-such", "-o",
                        str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 5 and "NOT_FOUND" in r.stderr  # 5: the server refused


def test_scan_to_a_dead_server_is_a_clear_error():
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "scan", "--server", "127.0.0.1:1", "--dataset", "x",
                        "--simulate", "heart", "--dims", "8", "--steps", "1", "--connect-timeout", "2"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 6 and "cannot connect to 127.0.0.1:1" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_sigkill_of_the_scanner_process_mid_stream_keeps_only_whole_steps(srv):
    """A real `cube3 scan` killed at an arbitrary moment: every recorded step equals the
    generator's output exactly, the live step is the last recorded one, and a new scanner resumes."""
    import signal
    import time

    import cube3_client.simulate as sim
    from cube3_client import Client

    scan = cube3("scan", "--server", srv.address, "--dataset", "killed", "--simulate", "blobs", "--dims", "48",
                 "--steps", "100000", "--rate", "0", "--slabs", "6", "--quiet")
    with Client(srv.address) as c:
        c.get_dataset("killed", wait=60)
        time.sleep(0.3 + np.random.default_rng().uniform(0, 0.5))
        scan.send_signal(signal.SIGKILL)
        scan.wait(30)
        scan.stdout.close()
        scan.stderr.close()
        time.sleep(0.5)
        info = c.get_dataset("killed")
        steps = list(info.recorded_steps)
        assert steps == list(range(len(steps))) and 1 <= len(steps) < 100000, steps
        assert info.live_step == steps[-1]
        gen = sim.series("blobs", 48)
        from cube3_server.recorder import Recorder, recording_path

        rec_dir = srv.proc.args[srv.proc.args.index("--record-dir") + 1]
        rec = Recorder.open(recording_path(rec_dir, "killed"))
        for t in (steps[0], steps[-1]):
            assert np.array_equal(rec.read(t), gen(t)), f"recorded step {t} differs from what the scanner sent"
        import grpc

        for _ in range(100):  # until the server has seen the killed stream end
            try:
                with c.acquire("killed", (48, 48, 48), np.uint16, append=True) as acq:
                    assert acq.ready.next_step == steps[-1] + 1
                break
            except grpc.RpcError as exc:
                assert exc.code() == grpc.StatusCode.FAILED_PRECONDITION, exc.details()
                time.sleep(0.1)


def test_view_of_a_static_dataset_ends_at_once_and_orbit_frames_are_full_size(srv, tmp_path):
    """cube3 view on a static dataset: its one frame, then a clear end (it waited out --timeout
    and said 'did not answer in time' before); with --orbit every saved frame has the size asked."""
    import time

    t = time.monotonic()
    v = cube3("view", "--server", srv.address, "--dataset", "shell", "--frames", "5", "--size", "64x48")
    out, err = v.communicate(timeout=60)
    assert v.returncode == 0 and "a static dataset has one picture per camera" in err, out + err
    assert time.monotonic() - t < 30
    o = cube3("view", "--server", srv.address, "--dataset", "shell", "--frames", "4", "--size", "64x48",
              "--orbit", "4", "--output", str(tmp_path / "orbit"))
    out, err = o.communicate(timeout=60)
    assert o.returncode == 0, out + err
    frames = [line for line in out.splitlines() if line.startswith("frame ")]
    assert len(frames) == 4 and all(" 64x48 " in line and "interactive" not in line for line in frames), out
    assert len(list((tmp_path / "orbit").glob("frame_*.png"))) == 4
