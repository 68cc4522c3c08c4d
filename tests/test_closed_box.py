"""DESIGN §4: an axis-aligned parallel MIP with pixel centres on voxel centres is numpy's max."""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.reference import render_reference


def axis_camera(shape, axis):
    nz, ny, nx = shape
    c = np.array([(nx - 1) / 2, (ny - 1) / 2, (nz - 1) / 2])
    if axis == 0:  # look down -z: image x = volume x, image up = +y
        return Camera(position=tuple(c + [0, 0, 3 * nz]), focal_point=tuple(c), view_up=(0, 1, 0),
                      parallel_projection=True, parallel_scale=ny / 2), (nx, ny)
    if axis == 1:  # look down -y with up +z
        return Camera(position=tuple(c + [0, 3 * ny, 0]), focal_point=tuple(c), view_up=(0, 0, 1),
                      parallel_projection=True, parallel_scale=nz / 2), (nx, nz)
    return Camera(position=tuple(c + [3 * nx, 0, 0]), focal_point=tuple(c), view_up=(0, 1, 0),
                  parallel_projection=True, parallel_scale=ny / 2), (nz, ny)


def expected(vol, axis):
    m = vol.max(axis=axis).astype(np.float64)
    if axis == 0:
        return m[::-1, :]  # rows: y from the top
    if axis == 1:
        return m[::-1, ::-1]  # (z, x): looking down -y with up +z, right is -x
    return m[::-1, ::-1].T  # (z, y) -> rows y from the top, columns: right is -z


# sim keeps 16-bit words: float32 data are quantised over the volume's [min, max] (200 here),
# half a step is 200 / 65535 / 2 in data units, / 255 in the grey ramp.
ATOL = {"fast": 1e-6, "sim": 1e-6 + 200.0 / 65535 / 2 / 255}


@pytest.mark.parametrize("engine", ["fast", "sim"])
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_axis_aligned_mip_is_numpy_max(axis, dtype, engine):
    rng = np.random.default_rng()
    shape = (5, 6, 7)
    vol = (rng.random(shape) * 200).astype(dtype)
    cam, (w, h) = axis_camera(shape, axis)
    tf = TransferFunction.grey_ramp(range=(0, 255))
    want = expected(vol, axis) / 255.0
    ref = render_reference(vol, cam, w, h, mode="mip", transfer_function=tf)
    np.testing.assert_allclose(ref[..., 0], want, atol=1e-9)
    dev = Device(engine=engine)
    img = dev.render(dev.load_volume(vol), cam, w, h, mode="mip", transfer_function=tf)
    np.testing.assert_allclose(img[..., 0], want, atol=ATOL[engine] if dtype == np.float32 else 1e-6)
    np.testing.assert_allclose(img[..., 3], 1.0)
