"""Who sees and who may delete a dataset: private uploads, published ones, the server's own,
time series; principals with roles from a token file. Over real servers."""
import subprocess
import sys

import grpc
import numpy as np
import pytest

from conftest import ServerProcess
from cube3_client import Client

VOL = np.arange(8 * 8 * 8, dtype=np.uint16).reshape(8, 8, 8)


def code_of(call):
    with pytest.raises(grpc.RpcError) as e:
        call()
    return e.value.code(), e.value.details()


def test_a_private_upload_is_seen_by_its_session_alone(server):
    with Client(server.address, client_name="a") as a, Client(server.address, client_name="b") as b:
        a.upload_volume("a-private", VOL)
        assert a.get_dataset("a-private").private
        assert "a-private" not in [d.name for d in b.list_datasets()]
        code, details = code_of(lambda: b.get_dataset("a-private"))
        assert code == grpc.StatusCode.NOT_FOUND and details.count("a-private") == 1, details  # named once: the ask
        code, details = code_of(lambda: b.get_dataset("nope"))
        assert code == grpc.StatusCode.NOT_FOUND and "a-private" not in details, details
        from cube3 import Camera

        cam = Camera.framing((0, 7, 0, 7, 0, 7))
        assert code_of(lambda: b.render("a-private", cam, 8, 8))[0] == grpc.StatusCode.NOT_FOUND
        assert a.render("a-private", cam, 8, 8).width == 8


def test_published_datasets_outlive_their_session_and_private_ones_do_not(server):
    with Client(server.address) as a:
        a.upload_volume("kept", VOL, publish=True)
        a.upload_volume("gone", VOL)
        a.upload_volume("later", VOL)
        info = a.publish_dataset("later")
        assert not info.private
    with Client(server.address) as b:
        names = [d.name for d in b.list_datasets()]
        assert "kept" in names and "later" in names and "gone" not in names, names


def test_delete_own_datasets_not_the_servers(server):
    with Client(server.address) as a:
        a.upload_volume("mine", VOL, publish=True)
        a.delete_dataset("mine")
        assert code_of(lambda: a.get_dataset("mine"))[0] == grpc.StatusCode.NOT_FOUND
        code, details = code_of(lambda: a.delete_dataset("shell"))
        assert code == grpc.StatusCode.PERMISSION_DENIED and "built into the server" in details
        with a.acquire("series-to-delete", (8, 8, 8), np.uint16) as acq:
            acq.send_step(0, VOL)
        a.delete_dataset("series-to-delete")
        assert code_of(lambda: a.get_dataset("series-to-delete"))[0] == grpc.StatusCode.NOT_FOUND
        with a.acquire("series-to-delete", (8, 8, 8), np.uint16) as acq:  # its recording went with it
            assert acq.ready.next_step == 0


TOKENS = """# TOKEN NAME ROLE
tok-viewer   vera   viewer
tok-prod-1   paul   producer
tok-prod-2   petra  producer
tok-admin    ada    admin
"""


@pytest.fixture(scope="module")
def principals_server(tmp_path_factory):
    path = tmp_path_factory.mktemp("auth") / "tokens"
    path.write_text(TOKENS)
    srv = ServerProcess("--token-file", str(path))
    yield srv
    srv.stop()


def test_roles_from_a_token_file(principals_server):
    address = principals_server.address
    with Client(address, token="tok-viewer") as vera, Client(address, token="tok-prod-1") as paul, \
            Client(address, token="tok-prod-2") as petra, Client(address, token="tok-admin") as ada:
        code, details = code_of(lambda: vera.upload_volume("v", VOL))
        assert code == grpc.StatusCode.PERMISSION_DENIED and "vera (role viewer) may not call UploadVolume" in details
        assert "shell" in [d.name for d in vera.list_datasets()]
        paul.upload_volume("pauls", VOL, publish=True)
        assert "pauls" in [d.name for d in vera.list_datasets()]
        code, details = code_of(lambda: petra.delete_dataset("pauls"))
        assert code == grpc.StatusCode.PERMISSION_DENIED and "paul's" in details and "petra" in details, details
        ada.delete_dataset("pauls")
        assert "pauls" not in [d.name for d in paul.list_datasets()]
        # a session id works only for the principal that opened it
        from cube3_wire.v1 import render_pb2 as pb, render_pb2_grpc

        with grpc.insecure_channel(address) as ch:
            stub = render_pb2_grpc.RenderServiceStub(ch)
            petras = petra.list_datasets() and petra._async.session_id
            code, details = code_of(lambda: stub.ListDatasets(pb.ListDatasetsRequest(session_id=petras),
                                                              metadata=[("authorization", "Bearer tok-prod-1")]))
            assert code == grpc.StatusCode.NOT_FOUND and "not an open session of paul" in details, details
            admin = [("authorization", "Bearer tok-admin")]
            stub.ListDatasets(pb.ListDatasetsRequest(session_id=petras), metadata=admin)  # an admin may
    with Client(address, token="wrong") as nobody:
        assert code_of(lambda: nobody.list_datasets())[0] == grpc.StatusCode.UNAUTHENTICATED


def test_a_bad_token_file_is_refused_by_name(tmp_path):
    bad = tmp_path / "tokens"
    bad.write_text("tok-a ann superuser\n")
    r = subprocess.run([sys.executable, "-m", "cube3_app.cli", "serve", "--port", "0", "--token-file", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and f"{bad}:1: expected 'TOKEN NAME ROLE'" in r.stderr, r.stderr


def test_cube3_upload_and_datasets(server, tmp_path):
    import pyvista as pv

    path = tmp_path / "vol.vti"
    grid = pv.ImageData(dimensions=(8, 8, 8))
    grid.point_data["v"] = VOL.ravel()  # x fastest, as VTK stores it
    grid.save(path)

    def cube3(*args):
        return subprocess.run([sys.executable, "-m", "cube3_app.cli", *args, "--server", server.address],
                              capture_output=True, text=True, timeout=120)
    r = cube3("upload", str(path), "--dataset", "from-cli", "--publish")
    assert r.returncode == 0 and "published" in r.stdout, r.stdout + r.stderr
    r = cube3("datasets")
    assert r.returncode == 0 and "from-cli" in r.stdout and "8x8x8" in r.stdout, r.stdout + r.stderr
    r = cube3("datasets", "--delete", "from-cli")
    assert r.returncode == 0 and "deleted from-cli" in r.stdout, r.stdout + r.stderr
    r = cube3("datasets", "--delete", "shell")
    assert r.returncode == 5 and "PERMISSION_DENIED" in r.stderr and "Traceback" not in r.stderr, r.stderr
