"""`cube3 serve --mpi N`: the server hands volumes to an MPI render group; frames stream as before."""
import asyncio
import shutil

import numpy as np
import pytest

import cube3
from conftest import ServerProcess
from cube3.parallel.mpi_render import device_renderer, render_local
from cube3_client import AsyncClient, Client
from test_acquisition_live import check_frame, scan, view_until

pytestmark = pytest.mark.skipif(shutil.which("mpirun") is None, reason="OpenMPI (mpirun) not installed")


@pytest.fixture(scope="module")
def mpi_server(tmp_path_factory):
    pytest.importorskip("mpi4py")
    srv = ServerProcess("--mpi", "3", "--record-dir", str(tmp_path_factory.mktemp("rec")))
    yield srv
    srv.stop()


def test_render_over_the_group_equals_one_process(mpi_server):
    rng = np.random.default_rng()
    data = (rng.random((20, 18, 22)) * 65535).astype(np.uint16)
    tf = cube3.TransferFunction(color=[(0, 1, 0.5, 0), (1, 0, 0.5, 1)], opacity=[(0, 0), (1, 0.4)])
    with Client(mpi_server.address) as c:
        c.upload_volume("rand", data, spacing=(1.0, 1.1, 0.9))
        cam = cube3.Camera.framing((0, 21, 0, 17 * 1.1, 0, 19 * 0.9), azimuth=float(rng.uniform(0, 360)),
                                   elevation=20)
        frame = c.render("rand", cam, 40, 32, transfer_function=tf, shading=True, encoding="exr_float")
    img = frame.image()
    want = render_local(data, 1, cam, 40, 32, spacing=(1.0, 1.1, 0.9), transfer_function=tf, shading=True,
                        renderer=device_renderer(cube3.Device()))
    assert img.shape == (32, 40, 4)
    np.testing.assert_allclose(img, want, atol=1e-6)


def test_acquired_steps_stream_through_the_group(mpi_server):
    """Slabs from a scanner land in the right ranks' bricks; every frame shows the step it claims."""
    async def main():
        async with AsyncClient(mpi_server.address) as scanner, AsyncClient(mpi_server.address) as viewer:
            frames = []
            v = asyncio.create_task(view_until(viewer, "live", 5, frames))
            await asyncio.sleep(0.3)
            acks = await scan(scanner, "live", 6, slabs=4, policy="block")
            await asyncio.wait_for(v, 120)
            assert [a.step for a in acks] == list(range(6))
            shown = [check_frame(f) for f in frames]
            assert shown[-1] == 5 and shown == sorted(shown)

    asyncio.run(main())
