"""A producer survives a server restart: `cube3 scan` keeps its unacknowledged steps, reconnects
with backoff when the server is killed, resumes where the restarted server says the series
stands, and every step it sends is recorded exactly once. Real server, real SIGKILL."""
import signal
import subprocess
import sys
import time

import numpy as np

from conftest import ServerProcess
from cube3_client import Client

STEPS, N = 40, 24


def test_cube3_scan_survives_a_server_restart(tmp_path):
    import cube3_client.simulate as sim
    from cube3_server.recorder import Recorder, recording_path

    rec = tmp_path / "rec"
    srv = ServerProcess("--record-dir", str(rec))
    port = srv.port
    scan = subprocess.Popen([sys.executable, "-m", "cube3_app.cli", "scan", "--server", srv.address, "--dataset",
                             "restart", "--simulate", "blobs", "--dims", str(N), "--steps", str(STEPS), "--rate", "20",
                             "--slabs", "3", "--retry-for", "90", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    srv2 = None
    try:
        with Client(srv.address) as c:
            c.get_dataset("restart", wait=60)
            deadline = time.monotonic() + 60
            while len(c.get_dataset("restart").recorded_steps) < 8:
                assert time.monotonic() < deadline and scan.poll() is None
                time.sleep(0.05)
        srv.stop(signal.SIGKILL)
        time.sleep(1.5)  # the scanner meets a dead server and retries
        srv2 = ServerProcess("--record-dir", str(rec), "--port", str(port))
        out, err = scan.communicate(timeout=240)
        assert scan.returncode == 0, out + err
        assert "Traceback" not in err and "Event loop is closed" not in err, err
        assert "reconnected" in err and f"{STEPS} of {STEPS} steps recorded" in out, out + err
        with Client(srv2.address) as c:
            info = c.get_dataset("restart")
        assert list(info.recorded_steps) == list(range(STEPS)), list(info.recorded_steps)  # each exactly once
        gen = sim.series("blobs", N)
        r = Recorder.open(recording_path(rec, "restart"))
        for t in (0, 9, STEPS - 1):
            assert np.array_equal(r.read(t), gen(t)), f"step {t} differs from what the scanner sent"
    finally:
        if scan.poll() is None:
            scan.kill()
            scan.communicate()
        for s in (srv, srv2):
            if s is not None:
                s.stop()


def test_cube3_scan_gives_up_with_a_message_when_no_server_comes_back(tmp_path):
    srv = ServerProcess("--record-dir", str(tmp_path / "rec"))
    scan = subprocess.Popen([sys.executable, "-m", "cube3_app.cli", "scan", "--server", srv.address, "--dataset",
                             "lost", "--simulate", "blobs", "--dims", "16", "--steps", "1000", "--rate", "20",
                             "--retry-for", "3", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with Client(srv.address) as c:
            c.get_dataset("lost", wait=60)
        srv.stop(signal.SIGKILL)
        out, err = scan.communicate(timeout=120)
        assert scan.returncode == 6, out + err  # 6: the server cannot be reached
        assert "no server took the series 'lost' again within 3 s" in err, err
        assert "Traceback" not in err, err
    finally:
        if scan.poll() is None:
            scan.kill()
            scan.communicate()
        srv.stop()
