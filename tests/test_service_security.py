"""Bearer token (health exempt) and TLS with a certificate generated in the test."""
import shutil

import grpc
import pytest
from grpc_health.v1 import health_pb2, health_pb2_grpc

import cube3
from conftest import ServerProcess, self_signed_certificate
from cube3_client import Client


def test_bearer_token_is_required_except_for_health():
    srv = ServerProcess("--token", "s3cret")
    try:
        with grpc.insecure_channel(srv.address) as ch:
            r = health_pb2_grpc.HealthStub(ch).Check(health_pb2.HealthCheckRequest(), timeout=10)
            assert r.status == health_pb2.HealthCheckResponse.SERVING
        for token, code in ((None, "missing"), ("wrong", "wrong")):
            with Client(srv.address, token=token) as c:
                with pytest.raises(grpc.RpcError) as err:
                    c.get_dataset("shell")
                assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED and code in err.value.details()
        with Client(srv.address, token="s3cret") as c:
            f = c.render("shell", cube3.Camera.framing((0, 63, 0, 63, 0, 63)), 16, 16)
            assert f.width == 16
            # Streams are checked too.
            with pytest.raises(grpc.RpcError):
                with Client(srv.address) as anon:
                    s = anon.stream("shell", cube3.Camera(), 8, 8)
                    s.start()
                    s.next(10)
    finally:
        srv.stop()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")
def test_tls_with_a_generated_certificate(tmp_path):
    key, cert = self_signed_certificate(tmp_path)
    srv = ServerProcess("--tls-cert", str(cert), "--tls-key", str(key))
    try:
        with Client(f"localhost:{srv.port}", root_certificates=cert.read_bytes()) as c:
            f = c.render("shell", cube3.Camera.framing((0, 63, 0, 63, 0, 63)), 16, 16)
            assert f.width == 16
        with Client(srv.address) as plain:  # a plaintext client cannot talk to a TLS server
            with pytest.raises(grpc.RpcError) as err:
                plain.aio.timeout = 5
                plain.get_dataset("shell")
            assert err.value.code() in (grpc.StatusCode.UNAVAILABLE, grpc.StatusCode.DEADLINE_EXCEEDED)
    finally:
        srv.stop()
