"""grpcurl and grpc_health_probe (installed by `go install` in .ci/run) as real external clients."""
import signal
import subprocess
import time

import pytest

from conftest import ServerProcess, find_tool

GRPCURL = find_tool("grpcurl")
PROBE = find_tool("grpc_health_probe", "grpc-health-probe")


@pytest.mark.skipif(GRPCURL is None, reason="grpcurl not installed "
                    "(needs Go: go install github.com/fullstorydev/grpcurl/cmd/grpcurl@v1.9.3)")
def test_grpcurl_lists_services_through_reflection(server):
    r = subprocess.run([GRPCURL, "-plaintext", server.address, "list"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    services = set(r.stdout.split())
    assert {"grpc.health.v1.Health", "cube3.v1.RenderService", "cube3.v1.AcquisitionService"} <= services
    r = subprocess.run([GRPCURL, "-plaintext", server.address, "describe", "cube3.v1.RenderService"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "rpc Render" in r.stdout


@pytest.mark.skipif(PROBE is None, reason="grpc_health_probe not installed "
                    "(needs Go: go install github.com/grpc-ecosystem/grpc-health-probe@v0.4.57)")
def test_grpc_health_probe_passes(server):
    r = subprocess.run([PROBE, f"-addr={server.address}"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "SERVING" in r.stdout + r.stderr


@pytest.mark.skipif(PROBE is None, reason="grpc_health_probe not installed (needs Go)")
def test_grpc_health_probe_reports_not_serving_during_shutdown():
    srv = ServerProcess("--drain", "5")
    try:
        srv.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5
        outs = []
        while time.monotonic() < deadline:
            r = subprocess.run([PROBE, f"-addr={srv.address}", "-connect-timeout=1s", "-rpc-timeout=1s"],
                               capture_output=True, text=True, timeout=30)
            outs.append((r.returncode, r.stdout + r.stderr))
            if r.returncode != 0:
                break
        assert outs and outs[-1][0] != 0 and "NOT_SERVING" in outs[-1][1], outs
    finally:
        srv.stop()
