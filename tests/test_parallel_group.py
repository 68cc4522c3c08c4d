"""The persistent MPI render group (cube3 serve --mpi N) behaves as a Device: loads, slab
writes visible at commit, sort-last renders equal to the single-process brick path."""
import shutil

import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.parallel.mpi_render import device_renderer, render_local
from cube3.reference import psnr

pytestmark = pytest.mark.skipif(shutil.which("mpirun") is None, reason="OpenMPI (mpirun) not installed")


@pytest.fixture(scope="module")
def group():
    pytest.importorskip("mpi4py")
    from cube3_server.render_group import RenderGroup

    with RenderGroup(4) as g:
        yield g


def test_group_renders_like_one_process(group):
    rng = np.random.default_rng()
    data = (rng.random((18, 20, 23)) * 65535).astype(np.uint16)
    spacing = (1.0, 1.2, 0.9)
    vol = group.load_volume(data, spacing=spacing)
    tf = TransferFunction(color=[(0, 1, 0.2, 0), (1, 0, 0.3, 1)], opacity=[(0, 0), (1, 0.5)])
    cam = Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=25)
    dev = Device()
    for mode in ("composite", "mip", "minip"):
        img = group.render(vol, cam, 40, 32, mode=mode, transfer_function=tf, shading=mode == "composite")
        one = render_local(data, 1, cam, 40, 32, spacing=spacing, mode=mode, transfer_function=tf,
                           shading=mode == "composite", renderer=device_renderer(dev))
        if mode == "composite":
            np.testing.assert_allclose(img, one, atol=1e-6)
        else:
            np.testing.assert_array_equal(img, one)


def test_slab_writes_show_only_after_commit(group):
    rng = np.random.default_rng()
    data = (rng.random((16, 16, 16)) * 255).astype(np.uint8)
    vol = group.load_volume(data, scalar_range=(0, 255))
    cam = Camera.framing(vol.bounds, azimuth=40, elevation=30)
    before = group.render(vol, cam, 24, 24)
    new = data.copy()
    new[6:10] = 255
    vol.write_slab(6, new[6:10])
    np.testing.assert_array_equal(group.render(vol, cam, 24, 24), before)
    vol.commit()
    dev = Device()
    want = render_local(new, 1, cam, 24, 24, scalar_range=(0, 255), renderer=device_renderer(dev))
    np.testing.assert_allclose(group.render(vol, cam, 24, 24), want, atol=1e-6)


def test_bad_requests_leave_the_group_serving(group):
    vol = group.load_volume(np.zeros((8, 8, 8), np.uint16))
    cam = Camera.framing(vol.bounds)
    with pytest.raises(ValueError, match="mode"):
        group.render(vol, cam, 8, 8, mode="bogus")
    with pytest.raises(ValueError, match="slab"):
        vol.write_slab(7, np.zeros((3, 8, 8), np.uint16))
    with pytest.raises(TypeError, match="dtype"):
        vol.write(np.zeros((8, 8, 8), np.uint8))
    with pytest.raises(ValueError, match="output"):
        group.render(vol, cam, 8, 8, output="nope")
    assert group.render(vol, cam, 8, 8).shape == (8, 8, 4)
    with pytest.raises(ValueError, match=r"width = 99999 must be in 1\.\.16384"):  # checked by every rank alike
        group.render(vol, cam, 99999, 8)
    gone = group.load_volume(np.zeros((4, 4, 4), np.uint8))
    group.free(gone)
    with pytest.raises(ValueError, match=f"volume {gone.id} is not held by the group"):
        group.render(gone, cam, 8, 8)
    assert group.render(vol, cam, 8, 8).shape == (8, 8, 4)


@pytest.mark.parametrize("grid", ["oblique", "sheared"])
def test_group_renders_an_oriented_volume_like_the_device(group, tmp_path, grid):
    """An oblique, mirrored volume (cube3.orientation): the ranks hold it in its own frame, the
    group turns the camera and clip planes into it, and mirrors back, as cube3.Device does; a
    sheared grid's bricks are volumes of its shear there (RenderParams.unshear)."""
    from test_orientation import oblique, ras_image, read, stored_as
    from test_sheared_volumes import sheared_nifti, tilt

    if grid == "oblique":
        vf = read(oblique(stored_as(ras_image(), "LPI")), tmp_path, "oblique")
    else:
        vf = sheared_nifti(tmp_path, "sheared", tilt(20.0, rotate=30.0, mirror=True))
    vol = group.load_volume(vf.data, spacing=vf.spacing, origin=vf.origin, direction=vf.direction)
    dev = Device()
    mine = dev.load_volume(vf.data, spacing=vf.spacing, origin=vf.origin, direction=vf.direction)
    np.testing.assert_allclose(vol.bounds, mine.bounds)
    cam = Camera.framing(vol.bounds, view="anterior", azimuth=30, elevation=10)
    tf = TransferFunction(color=[(0, 1, 0.2, 0), (1, 0, 0.3, 1)], opacity=[(0, 0), (1, 0.5)])
    planes = [((0.0, 0.0, 5.0), (0.2, 0.1, -1.0))]
    for mode in ("composite", "mip"):
        img = group.render(vol, cam, 40, 32, mode=mode, transfer_function=tf, clip_planes=planes)
        one = dev.render(mine, cam, 40, 32, mode=mode, transfer_function=tf, clip_planes=planes)
        assert one[..., 3].max() > 0.02
        if mode == "composite" and grid == "sheared":
            # Ray entry and exit in the grid frame, found by the brick path's and the whole
            # frame's own arithmetic: a grazing ray may differ by one sample (measured: 4 of 5120
            # values by up to 1.8e-3, one pixel).
            assert psnr(img, one) >= 50.0, psnr(img, one)
        else:
            np.testing.assert_allclose(img, one, atol=1e-4 if mode == "composite" else 0)  # sort-last blends in float
