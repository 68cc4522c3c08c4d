"""The service as a client in another language sees it: tests/node_conformance/conformance.mjs, a
Node.js client (@grpc/grpc-js + @grpc/proto-loader) written from proto/cube3/v1 and
docs/service.md alone, run against a real server with three principals from a token file (two
producers and a viewer; `make setup` installs its packages with npm)."""
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from conftest import REPO, ServerProcess

HERE = Path(__file__).resolve().parent / "node_conformance"
TOKEN, OTHER, VIEWER = "node-producer-a", "node-producer-b", "node-viewer"


def test_node_client_conforms(tmp_path):
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is not installed (scripts/setup_system.sh installs Debian's nodejs)")
    if not (HERE / "node_modules" / "@grpc" / "grpc-js").is_dir():
        pytest.fail("the conformance client's packages are missing: run `make node` (part of `make setup`)")
    tokens = tmp_path / "tokens"
    tokens.write_text(f"{TOKEN} ann producer\n{OTHER} bob producer\n{VIEWER} val viewer\n")
    srv = ServerProcess("--token-file", str(tokens))
    try:
        r = subprocess.run([node, str(HERE / "conformance.mjs"), "--address", srv.address, "--protos",
                            str(REPO / "proto"), "--token", TOKEN, "--other-token", OTHER, "--viewer-token", VIEWER],
                           capture_output=True, text=True, timeout=300)
    finally:
        srv.stop()
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    summary = json.loads(r.stdout.strip().splitlines()[-1])
    assert summary["ok"] and summary["failed"] == 0 and summary["cases"] >= 10, summary
    assert summary["stream"]["updates"] == 20 and summary["frames"] > 20, summary
    assert summary["bad_requests"]["no bearer token"] == "UNAUTHENTICATED", summary
    assert summary["bad_requests"]["deleting another principal's dataset"] == "PERMISSION_DENIED", summary
    assert summary["bad_requests"]["a viewer uploading"] == "PERMISSION_DENIED", summary
