"""Meshes over gRPC: UploadMesh (.vtu bytes and arrays), Render with projected tetrahedra, SortCells."""
import grpc
import numpy as np
import pytest

import cube3
from cube3_client import Client
from cube3_wire.v1 import render_pb2 as pb, render_pb2_grpc
from mesh_cases import delaunay, mixed_cells, new_rng, random_camera


@pytest.fixture(scope="module")
def client(request):
    from conftest import ServerProcess

    srv = ServerProcess()
    request.addfinalizer(srv.stop)
    c = Client(srv.address)
    request.addfinalizer(c.close)
    c.wait_ready()
    return c


def test_uploaded_mesh_renders_like_the_device_and_sorts_every_cell_once(client, tmp_path):
    rng, seed = new_rng()
    print("seed", seed)
    grid = delaunay(rng, n=200)
    info = client.upload_mesh("tets", grid)
    assert info.mesh and info.n_cells == grid.n_cells
    cam = random_camera(rng, grid.bounds)
    ids = client.sort_cells("tets", cam)
    assert sorted(ids.tolist()) == list(range(grid.n_cells)), "SortCells must return every cell id once"
    dev = cube3.Device()
    mesh = dev.load_mesh(grid)
    assert np.array_equal(ids, dev.sort_cells(mesh, cam))
    tf = cube3.TransferFunction(color=[(0, 0.2, 0.4, 1), (1, 1, 0.5, 0)], opacity=[(0, 0.5), (1, 2 / 3)])
    f = client.render("tets", cam, 48, 40, transfer_function=tf, encoding="exr_float")
    local = dev.render_mesh(mesh, cam, 48, 40, transfer_function=tf)
    err = np.abs(f.image() - local).max()
    assert err < 1e-6, f"served frame differs from the device's by {err} (bound 1e-6: the same renderer)"
    assert local[..., 3].max() > 0


def test_mesh_as_arrays_and_in_a_stream(client):
    rng, seed = new_rng()
    print("seed", seed)
    grid = mixed_cells(rng)
    conn, offsets = grid.cell_connectivity, grid.cell_offsets
    arrays = pb.MeshArrays(points=grid.points.ravel().tolist(), cell_types=grid.celltypes.tolist(),
                           offsets=offsets.tolist(), connectivity=conn.tolist(),
                           scalars=grid.point_data[grid.point_data.keys()[0]].tolist())
    with grpc.insecure_channel(client.aio.address) as ch:
        stub = render_pb2_grpc.RenderServiceStub(ch)
        hdr = pb.MeshHeader(session_id=client.session_id, name="mixed", format=pb.MESH_FORMAT_ARRAYS, arrays=arrays)
        info = stub.UploadMesh(iter([pb.UploadMeshRequest(header=hdr)]), timeout=30)
        assert info.n_cells == grid.n_cells
        bad = pb.MeshHeader(session_id=client.session_id, name="bad", format=pb.MESH_FORMAT_ARRAYS,
                            arrays=pb.MeshArrays(points=[0, 0, 0, 1], cell_types=[10], offsets=[0, 4],
                                                 connectivity=[0, 1, 2, 3]))
        with pytest.raises(grpc.RpcError) as err:
            stub.UploadMesh(iter([pb.UploadMeshRequest(header=bad)]), timeout=30)
        assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "points" in err.value.details()
        hdr = pb.MeshHeader(session_id=client.session_id, name="vtu-bad", format=pb.MESH_FORMAT_VTU,
                            total_bytes=10, crc32c=1)
        with pytest.raises(grpc.RpcError) as err:
            stub.UploadMesh(iter([pb.UploadMeshRequest(header=hdr), pb.UploadMeshRequest(chunk=bytes(10))]),
                            timeout=30)
        assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT and "crc32c" in err.value.details()
    ids = client.sort_cells("mixed", random_camera(rng, grid.bounds))
    assert sorted(ids.tolist()) == list(range(grid.n_cells))
    cam = random_camera(rng, grid.bounds)
    with client.stream("mixed", cam, 32, 32, encoding="rgba8") as s:
        f = s.next(30)
        assert (f.width, f.time_step) == (32, -1)
    with pytest.raises(grpc.RpcError) as err:
        client.sort_cells("shell", cam)
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT


def test_a_large_mesh_steers_on_its_level_of_detail_and_stills_on_its_tetrahedra():
    """cube3 serve --mesh-lod-min-tets 0 (every mesh counts as large): once the mesh's level of
    detail is built, interactive frames are ray-cast from it (level.mesh_proxy) and look like the
    mesh: the median PSNR of three such frames >= 22 dB against unary Renders of the same views
    and size (72^2 PNG frames: without a target frame rate they keep the encoding; one frame
    measured 27.2-31.5 dB over four runs on this gmsh block's 33-point grid; on the device, with
    the default transfer function, 26.2 dB at the least and median 34.9 over 60 random views; the
    view turned by 90 degrees
    gives 11.5-15.1 dB). The frame after the orbit stops is the projected tetrahedra, equal to
    a unary Render."""
    import asyncio

    from conftest import ServerProcess
    from cube3.reference import psnr
    from cube3_client import AsyncClient
    from mesh_cases import gmsh_block

    rng, seed = new_rng()
    grid = gmsh_block(rng)
    srv = ServerProcess("--mesh-lod-min-tets", "0")

    def premultiplied(rgba8):
        img = rgba8.astype(float) / 255
        return img[..., :3] * img[..., 3:] if img.shape[-1] == 4 else img

    async def main():
        async with AsyncClient(srv.address) as c:
            await c.upload_mesh("block", grid)
            cam = random_camera(rng, grid.bounds)
            views = {0: cam}
            steer = {"still_ms": 200, "scale": 0.75, "quality": 95}  # no target frame rate: 72^2 frames
            async with c.stream("block", cam, 96, 96, encoding="png", target_fps=0, interaction=steer) as s:
                await s.__anext__()
                lod = []
                for k in range(1, 300):
                    gen = await s.set_camera(cam.orbit(azimuth=2 * k))
                    views[gen] = cam.orbit(azimuth=2 * k)
                    async for f in s:
                        if f.interactive and f.level.mesh_proxy:
                            lod.append(f)
                        if f.params_generation >= gen:
                            break
                    if len(lod) >= 3:
                        break
                assert lod, f"seed {seed}: no interactive frame came from the level of detail"
                assert all(f.level.stage == 1 and f.width == 72 for f in lod)
                async for f in s:
                    if f.params_generation == gen and f.level.stage == 2:
                        break
                assert not f.level.mesh_proxy and (f.width, f.format) == (96, "png")
                ref = await c.render("block", views[gen], 96, 96, encoding="png")
                np.testing.assert_array_equal(f.image(), ref.image())
            dbs = []
            for shown in lod:
                ref = await c.render("block", views[shown.params_generation], shown.width, shown.height,
                                     encoding="png")
                dbs.append(psnr(premultiplied(shown.image()), premultiplied(ref.image())))
            assert np.median(dbs) >= 22, f"seed {seed}: {dbs} dB at {shown.width}x{shown.height} {shown.level.name}"
    try:
        asyncio.run(main())
    finally:
        srv.stop()
