"""Shared by tests/test_io_*.py: a small asymmetric volume (a transposed or flipped axis shows)
and a check that a loaded file renders exactly as the array it was written from."""
from __future__ import annotations

import numpy as np

import cube3

NX, NY, NZ = 20, 16, 12


def blob(dtype=np.uint16, rng=None) -> np.ndarray:
    """(NZ, NY, NX): an off-centre Gaussian plus a ramp along x, scaled to the dtype; values differ
    along every axis so a swapped or flipped axis changes the array."""
    z, y, x = np.mgrid[:NZ, :NY, :NX].astype(np.float64)
    v = np.exp(-((x - 6) ** 2 / 30 + (y - 10) ** 2 / 20 + (z - 4) ** 2 / 10)) + 0.3 * x / NX + 0.1 * y / NY
    if rng is not None:
        v += 0.05 * rng.random(v.shape)
    v /= v.max()
    if np.dtype(dtype).kind == "f":
        return v.astype(dtype)
    top = {np.dtype(np.uint8): 250, np.dtype(np.int16): 3000}.get(np.dtype(dtype), 60000)
    return (v * top).astype(dtype)


def render(data, spacing=(1, 1, 1), origin=(0, 0, 0), mode="mip", size=(40, 32), direction=None):
    dev = cube3.Device()
    vol = dev.load_volume(np.ascontiguousarray(data), spacing=spacing, origin=origin, direction=direction)
    cam = cube3.Camera.framing(vol.bounds, azimuth=30, elevation=20)
    return dev.render(vol, cam, size[0], size[1], mode=mode,
                      transfer_function=cube3.TransferFunction.grey_ramp(range=vol.scalar_range))


def assert_renders_like(vf, expected: np.ndarray, spacing=(1, 1, 1), origin=(0, 0, 0), atol=0.0, direction=None):
    """The file's voxels equal `expected` (after the device dtype), the grid is as written (in
    RAS world space: cube3.orientation), and a render of the loaded volume equals the render of
    the array (not blank)."""
    from cube3.io import VolumeFile

    assert isinstance(vf, VolumeFile), vf
    got = vf.data
    assert got.shape == expected.shape, (got.shape, expected.shape)
    np.testing.assert_allclose(got.astype(np.float64), expected.astype(np.float64), atol=atol, rtol=0)
    np.testing.assert_allclose(vf.spacing, spacing, rtol=1e-6)
    np.testing.assert_allclose(vf.origin, origin, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.reshape(vf.direction, (3, 3)), np.eye(3) if direction is None else direction,
                               atol=1e-9)
    a = render(got, vf.spacing, vf.origin, direction=vf.direction)
    b = render(expected.astype(got.dtype), spacing, origin, direction=direction)
    assert a[..., 3].max() > 0.5, "the render is blank"
    np.testing.assert_allclose(a, b, atol=1e-5)
