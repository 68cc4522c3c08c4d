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


def grpcurl(address: str, *args: str, data: str | None = None) -> subprocess.CompletedProcess:
    cmd = [GRPCURL, "-plaintext", *(["-d", "@"] if data is not None else []), address, *args]
    return subprocess.run(cmd, input=data, capture_output=True, text=True, timeout=60)


@pytest.mark.skipif(GRPCURL is None, reason="grpcurl not installed (needs Go)")
def test_grpcurl_describes_with_the_protos_comments(server):
    """Reflection serves the protos with their comments (units, layouts, limits)."""
    r = grpcurl(server.address, "describe", "cube3.v1.RenderService.StreamFrames")
    assert r.returncode == 0, r.stderr
    assert "half-closes" in r.stdout, r.stdout
    r = grpcurl(server.address, "describe", "cube3.v1.UploadHeader")
    assert r.returncode == 0 and "The first message of an UploadVolume stream" in r.stdout, r.stdout + r.stderr


def test_reflection_v1_and_v1alpha_are_both_served(server):
    import grpc
    from grpc_reflection.v1alpha import reflection_pb2 as rpb

    with grpc.insecure_channel(server.address) as ch:
        for version in ("v1", "v1alpha"):
            call = ch.stream_stream(f"/grpc.reflection.{version}.ServerReflection/ServerReflectionInfo",
                                    request_serializer=rpb.ServerReflectionRequest.SerializeToString,
                                    response_deserializer=rpb.ServerReflectionResponse.FromString)
            (resp,) = list(call(iter([rpb.ServerReflectionRequest(list_services="")]), timeout=30))
            names = {s.name for s in resp.list_services_response.service}
            assert {"cube3.v1.RenderService", "grpc.reflection.v1.ServerReflection",
                    "grpc.reflection.v1alpha.ServerReflection"} <= names, (version, names)


@pytest.mark.skipif(GRPCURL is None, reason="grpcurl not installed (needs Go)")
def test_grpcurl_health_check_and_list(server):
    import json

    r = grpcurl(server.address, "grpc.health.v1.Health/List", data="{}")
    assert r.returncode == 0, r.stderr
    statuses = json.loads(r.stdout)["statuses"]
    assert statuses[""]["status"] == "SERVING" and statuses["cube3.v1.RenderService"]["status"] == "SERVING"
    r = grpcurl(server.address, "grpc.health.v1.Health/Check", data='{"service": "cube3.v1.AcquisitionService"}')
    assert r.returncode == 0 and "SERVING" in r.stdout, r.stdout + r.stderr


@pytest.mark.skipif(GRPCURL is None, reason="grpcurl not installed (needs Go)")
def test_grpcurl_stream_frames_ends_with_ok_on_half_close(server):
    """grpcurl (Go) sends its messages, closes its side and reads to the end: the stream ends
    with OK after the frames owed, instead of waiting forever."""
    import json

    r = grpcurl(server.address, "cube3.v1.RenderService/OpenSession", data='{"client_name": "grpcurl"}')
    assert r.returncode == 0, r.stderr
    sid = json.loads(r.stdout)["sessionId"]
    params = {"camera": {"position": [0, 0, 200], "focalPoint": [31.5, 31.5, 31.5], "viewUp": [0, 1, 0]},
              "width": 16, "height": 12, "encoding": {"format": "FORMAT_PNG"}}
    turned = {"position": [200, 0, 0], "focalPoint": [31.5, 31.5, 31.5], "viewUp": [0, 1, 0]}
    msgs = [{"start": {"sessionId": sid, "dataset": "shell", "params": params}}, {"camera": turned}]
    r = grpcurl(server.address, "cube3.v1.RenderService/StreamFrames", data="\n".join(json.dumps(m) for m in msgs))
    assert r.returncode == 0, r.stderr
    frames = [json.loads(chunk) for chunk in r.stdout.replace("}\n{", "}\x00{").split("\x00") if chunk.strip()]
    assert frames and frames[-1]["width"] == 16 and not frames[-1].get("interactive", False), frames
    assert frames[-1].get("paramsGeneration") == "1", frames[-1]  # the update's full-quality frame came last


def test_health_watch_reports_serving(server):
    import grpc
    from grpc_health.v1 import health_pb2, health_pb2_grpc

    with grpc.insecure_channel(server.address) as ch:
        stream = health_pb2_grpc.HealthStub(ch).Watch(health_pb2.HealthCheckRequest(service="cube3.v1.RenderService"),
                                                      timeout=30)
        first = next(stream)
        assert first.status == health_pb2.HealthCheckResponse.SERVING
        stream.cancel()
