"""The public API validates input at the boundary; errors name the argument and the value."""
import math

import numpy as np
import pytest

import cube3
from cube3 import Camera, Device, TransferFunction


@pytest.fixture(scope="module")
def dev():
    return Device(engine="fast", threads=2)


@pytest.fixture(scope="module")
def vol(dev):
    return dev.load_volume(np.zeros((4, 5, 6), np.uint8))


CAM = Camera(position=(2.5, 2, 20), focal_point=(2.5, 2, 1.5))


@pytest.mark.parametrize("dtype", [np.int32, np.float64, np.int8, bool])
def test_wrong_dtype(dev, dtype):
    with pytest.raises(TypeError, match="dtype"):
        dev.load_volume(np.zeros((3, 3, 3), dtype))


@pytest.mark.parametrize("shape", [(3, 3), (2, 3, 3, 3), (5,)])
def test_wrong_ndim(dev, shape):
    with pytest.raises(ValueError, match="3D"):
        dev.load_volume(np.zeros(shape, np.uint8))


def test_zero_sized_volume(dev):
    with pytest.raises(ValueError, match="zero-sized"):
        dev.load_volume(np.zeros((0, 3, 3), np.uint8))


@pytest.mark.parametrize("spacing", [(0, 1, 1), (1, -1, 1), (1, 1, math.nan)])
def test_bad_spacing(dev, spacing):
    with pytest.raises(ValueError, match="spacing"):
        dev.load_volume(np.zeros((3, 3, 3), np.uint8), spacing=spacing)


def test_nan_voxels(dev):
    a = np.zeros((3, 3, 3), np.float32)
    a[1, 1, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        dev.load_volume(a)


@pytest.mark.parametrize("w,h,match",
                         [(0, 10, "width"), (10, -1, "height"), (16385, 10, "width"), (10, 10**6, "height")])
def test_bad_image_size(dev, vol, w, h, match):
    with pytest.raises(ValueError, match=match):
        dev.render(vol, CAM, w, h)


def test_non_integer_image_size(dev, vol):
    with pytest.raises(TypeError, match="width"):
        dev.render(vol, CAM, 10.5, 10)


@pytest.mark.parametrize("field,value", [("position", (math.nan, 0, 0)), ("focal_point", (0, math.inf, 0)),
                                         ("view_up", (0, 1, math.nan))])
def test_non_finite_camera(field, value):
    with pytest.raises(ValueError, match=f"camera.{field}"):
        Camera(**{field: value})


@pytest.mark.parametrize("kw,match", [({"view_angle": 0}, "view_angle"), ({"view_angle": 200}, "view_angle"),
                                      ({"parallel_scale": -1}, "parallel_scale"),
                                      ({"position": (0, 0, 0)}, "equals")])
def test_bad_camera_values(kw, match):
    with pytest.raises(ValueError, match=match):
        Camera(**kw)


def test_view_up_parallel_to_view_direction():
    with pytest.raises(ValueError, match=r"view_up .* parallel"):
        Camera(position=(0, 0, 5), focal_point=(0, 0, 0), view_up=(0, 0, 2))


def test_transfer_function_unsorted():
    with pytest.raises(ValueError, match=r"x must increase.*point 2"):
        TransferFunction(opacity=[(0, 0), (0.5, 0.5), (0.4, 1)])


@pytest.mark.parametrize("pts,match", [([(0, 0), (1.2, 1)], r"opacity\[1\]\[0\] = 1.2"),
                                       ([(0, -0.1), (1, 1)], r"opacity\[0\]\[1\] = -0.1"),
                                       ([(0, 0), (1, math.nan)], "non-finite")])
def test_transfer_function_outside_unit_interval(pts, match):
    with pytest.raises(ValueError, match=match):
        TransferFunction(opacity=pts)


def test_transfer_function_color_rows():
    with pytest.raises(ValueError, match="color"):
        TransferFunction(color=[(0, 1, 1)])


def test_unknown_mode_and_engine(dev, vol):
    with pytest.raises(ValueError, match="mode = 'maximum'"):
        dev.render(vol, CAM, 8, 8, mode="maximum")
    with pytest.raises(ValueError, match="engine = 'gpu'"):
        Device(engine="gpu")
    with pytest.raises(ValueError, match="gradient"):
        dev.render(vol, CAM, 8, 8, gradient="8")


def test_clip_plane_with_zero_normal(dev, vol):
    with pytest.raises(ValueError, match=r"clip_planes\[0\].*zero normal"):
        dev.render(vol, CAM, 8, 8, clip_planes=[((0, 0, 0), (0, 0, 0))])
    with pytest.raises(ValueError, match=r"clip_planes\[1\].*zero normal"):
        dev.render(vol, CAM, 8, 8, clip_planes=[(0, 0, 1, 0), (0, 0, 0, 1)])


def test_wrong_argument_types(dev, vol):
    with pytest.raises(TypeError, match="camera"):
        dev.render(vol, "camera", 8, 8)
    with pytest.raises(TypeError, match="volume"):
        dev.render(np.zeros((2, 2, 2)), CAM, 8, 8)
    with pytest.raises(TypeError, match="transfer_function"):
        dev.render(vol, CAM, 8, 8, transfer_function={"a": 1})


def test_writes_check_dtype_and_shape(dev):
    v = dev.load_volume(np.zeros((4, 5, 6), np.uint16))
    with pytest.raises(TypeError, match="differs"):
        v.write(np.zeros((4, 5, 6), np.uint8))
    with pytest.raises(ValueError, match="shape"):
        v.write(np.zeros((4, 5, 7), np.uint16))
    with pytest.raises(ValueError, match="slab"):
        v.write_slab(3, np.zeros((2, 5, 6), np.uint16))
    v.write_slab(2, np.full((2, 5, 6), 9, np.uint16))
    v.commit()
    assert v.to_numpy()[2:].min() == 9 and v.to_numpy()[:2].max() == 0


def test_public_names():
    assert set(cube3.__all__) >= {"Device", "Camera", "TransferFunction"}
