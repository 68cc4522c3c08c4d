"""`cube3 serve` as a user runs it: a subprocess on a free port, health over a real channel, SIGTERM."""
import signal

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

from conftest import ServerProcess


def test_health_serving_and_clean_sigterm():
    srv = ServerProcess()
    try:
        with grpc.insecure_channel(srv.address) as ch:
            stub = health_pb2_grpc.HealthStub(ch)
            for name in ("", "cube3.v1.RenderService", "cube3.v1.AcquisitionService"):
                resp = stub.Check(health_pb2.HealthCheckRequest(service=name), timeout=10)
                assert resp.status == health_pb2.HealthCheckResponse.SERVING, name
            with pytest.raises(grpc.RpcError) as err:
                stub.Check(health_pb2.HealthCheckRequest(service="no.such.Service"), timeout=10)
            assert err.value.code() == grpc.StatusCode.NOT_FOUND
    finally:
        rc = srv.stop(signal.SIGTERM)
    assert rc == 0, "".join(srv.lines)


def test_sigint_also_exits_cleanly():
    srv = ServerProcess()
    assert srv.stop(signal.SIGINT) == 0


def test_health_not_serving_during_grace_period():
    """A Watch stream sees NOT_SERVING before the server goes away."""
    srv = ServerProcess("--drain", "1")
    seen = []
    try:
        with grpc.insecure_channel(srv.address) as ch:
            stub = health_pb2_grpc.HealthStub(ch)
            stream = stub.Watch(health_pb2.HealthCheckRequest(service=""), timeout=30)
            seen.append(next(stream).status)
            srv.proc.send_signal(signal.SIGTERM)
            try:
                for resp in stream:
                    seen.append(resp.status)
            except grpc.RpcError:
                pass
    finally:
        srv.stop()
    assert seen[0] == health_pb2.HealthCheckResponse.SERVING
    assert health_pb2.HealthCheckResponse.NOT_SERVING in seen[1:]


def test_port_zero_prints_the_port(server):
    assert server.port > 0


def test_bad_port_is_a_clear_error():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "serve", "--port", "70000"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "--port 70000" in r.stderr
