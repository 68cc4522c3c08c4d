"""Shared fixtures: a real `cube3 serve` on a free localhost port, and tool lookup."""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import grpc
import pytest

REPO = Path(__file__).resolve().parents[1]

# `cube3 serve` records into $XDG_DATA_HOME/cube3/recordings unless told otherwise: the servers
# the tests start (and the commands they run) use a folder of their own, not the user's.
_DATA_HOME = tempfile.TemporaryDirectory(prefix="cube3-tests-xdg-")
os.environ["XDG_DATA_HOME"] = _DATA_HOME.name


def find_tool(*names: str) -> str | None:
    """A Go-installed tool on PATH, in $GOBIN or in ~/go/bin."""
    dirs = [os.environ.get("GOBIN", ""), os.path.expanduser("~/go/bin"), str(REPO / "build" / "gobin")]
    for name in names:
        found = shutil.which(name)
        if found:
            return found
        for d in dirs:
            p = os.path.join(d, name) if d else ""
            if p and os.access(p, os.X_OK):
                return p
    return None


class ServerProcess:
    """`cube3 serve --port 0` in a subprocess; the port is read from its first lines, and the
    folder it records in (`recordings`) from the next. It records into a temporary folder
    (--record-dir temp) unless `extra` has a --record-dir or default_recording is set."""

    def __init__(self, *extra: str, default_recording: bool = False):
        record = () if "--record-dir" in extra or default_recording else ("--record-dir", "temp")
        cmd = [sys.executable, "-m", "cube3_app.cli", "serve", "--port", "0", "--grace", "2", "--drain", "0",
               *record, *extra]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        deadline = time.monotonic() + 60
        self.port = None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            m = re.search(r"listening on [\d.]+:(\d+)", line)
            if m:
                self.port = int(m.group(1))
                self.lines.append(self.proc.stdout.readline())
                break
        if self.port is None:
            self.proc.kill()
            raise RuntimeError("server did not start:\n" + "".join(self.lines) + self.proc.stdout.read())
        self.address = f"127.0.0.1:{self.port}"
        self.recordings = self.lines[-1].split("recording time series in ", 1)[-1].rsplit(" (", 1)[0]

    def stop(self, sig=signal.SIGTERM, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait()
        self.proc.stdout.close()
        return rc


@pytest.fixture
def server():
    srv = ServerProcess()
    yield srv
    srv.stop()


@pytest.fixture
def channel(server):
    with grpc.insecure_channel(server.address) as ch:
        grpc.channel_ready_future(ch).result(timeout=20)
        yield ch


def self_signed_certificate(folder: Path) -> tuple[Path, Path]:
    """(key, certificate) PEM files for localhost and 127.0.0.1, made with openssl, valid a day."""
    key, cert = folder / "key.pem", folder / "cert.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key), "-out",
                    str(cert), "-days", "1", "-subj", "/CN=localhost",
                    "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"], check=True, capture_output=True)
    return key, cert
