"""Sheared grids (a gantry-tilted CT series, a NIfTI sform whose axes are not at right angles):
one smooth object sampled on a sheared grid and on an axis-aligned one renders the same world
picture (the reference and both engines, a check that shares none of the mapping's formulas);
every mode of both engines renders a sheared (and rotated, mirrored) NIfTI as the float64
reference does; MPI bricks of a sheared volume composite to the device's whole picture."""
import nibabel as nib
import numpy as np
import pytest

import cube3
from cube3 import io, orientation
from cube3.parallel.mpi_render import device_renderer, render_local
from cube3.reference import psnr, render_reference

SIZE = (48, 40)

CENTRE = np.array([2.0, -3.0, 5.0])
BLOBS = (  # (centre offset, sigma, weight): smooth, no symmetry
    ((0.0, 0.0, 0.0), 5.0, 0.6), ((5.0, 3.0, 2.0), 2.5, 0.5), ((-4.0, 4.0, -3.0), 2.0, 0.45),
    ((2.0, -5.0, 4.0), 1.8, 0.35),
)


def field(points: np.ndarray) -> np.ndarray:
    """The object, an analytic function of world points (..., 3), in [0, 1)."""
    v = np.zeros(points.shape[:-1])
    for c, s, w in BLOBS:
        r2 = np.sum((points - CENTRE - np.asarray(c)) ** 2, axis=-1)
        v += w * np.exp(-r2 / (2 * s * s))
    return v / 1.2


def tilt(degrees: float, rotate: float = 0.0, mirror: bool = False) -> np.ndarray:
    """A direction matrix: z tilted towards y by `degrees` (a gantry tilt), then turned by
    `rotate` degrees about a skew axis, and x mirrored (a radiological LAS grid) if asked."""
    d = np.eye(3)
    t = np.radians(degrees)
    d[:, 2] = [0.0, np.sin(t), np.cos(t)]
    if mirror:
        d[:, 0] = -d[:, 0]
    axis = np.array([0.4, -0.3, 1.0]) / np.linalg.norm([0.4, -0.3, 1.0])
    a = np.radians(rotate)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return (np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k) @ d


def sampled(direction: np.ndarray, shape=(30, 28, 26), spacing=(0.9, 1.0, 1.1)):
    """(data (nz, ny, nx) uint16, spacing, origin): the object sampled on the grid of `direction`
    centred on it (voxel (i, j, k) at origin + direction @ (spacing * (i, j, k)))."""
    nx, ny, nz = shape
    sp = np.asarray(spacing)
    half = direction @ (sp * (np.array(shape) - 1) / 2)
    origin = CENTRE - half
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    idx = np.stack([i, j, k], axis=-1) * sp
    points = origin + idx @ direction.T
    data = np.round(field(points) * 60000).astype(np.uint16)
    return data, tuple(spacing), tuple(float(v) for v in origin)


def camera(view: str = "anterior", azimuth: float = 25.0, elevation: float = 15.0) -> cube3.Camera:
    r = 13.0
    bounds = (CENTRE[0] - r, CENTRE[0] + r, CENTRE[1] - r, CENTRE[1] + r, CENTRE[2] - r, CENTRE[2] + r)
    return cube3.Camera.framing(bounds, view=view, azimuth=azimuth, elevation=elevation)


def _tf(mode: str) -> cube3.TransferFunction:
    """Transparent below a tenth of the range (so a MIP shows the object, not the box around it)."""
    color = [(0, 0.2, 0.3, 0.9), (0.5, 0.9, 0.6, 0.2), (1, 1.0, 1.0, 1.0)]
    if mode == "minip":  # the faint rim a ray's minimum lies in
        return cube3.TransferFunction(color=color, opacity=[(0, 0), (1, 1)], range=(0.0, 3000.0))
    if mode in ("mip", "xray"):
        return cube3.TransferFunction(color=color, opacity=[(0, 0), (0.1, 0), (1, 1)], range=(0.0, 60000.0))
    if mode == "first_opaque":  # opaque from a third of the range up: the first surface there
        return cube3.TransferFunction(color=color, opacity=[(0, 0), (0.3, 0), (0.35, 1), (1, 1)], range=(0.0, 60000.0))
    return cube3.TransferFunction(color=color, opacity=[(0, 0), (0.1, 0.02), (1, 0.6)], range=(0.0, 60000.0))


def device_render(engine, data, spacing, origin, direction, cam, mode="composite", shading=False, **kw):
    dev = cube3.Device(engine=engine)
    vol = dev.load_volume(data, spacing=spacing, origin=origin, direction=direction, scalar_range=(0.0, 60000.0))
    return dev.render(vol, cam, *SIZE, mode=mode, transfer_function=_tf(mode), shading=shading, **kw)


def reference(data, spacing, origin, direction, cam, mode="composite", shading=False, **kw):
    return render_reference(data, cam, *SIZE, spacing=spacing, origin=origin, direction=direction, mode=mode,
                            transfer_function=_tf(mode), scalar_range=(0.0, 60000.0), shading=shading, **kw)


def test_a_tilted_direction_is_a_sheared_grid_of_unit_columns():
    d = tilt(20.0, rotate=35.0, mirror=True)
    checked = orientation.direction_matrix(d)
    np.testing.assert_allclose(checked, d, atol=1e-15)  # kept as given: not snapped to a rotation
    q, r = orientation.rigid_and_shear(checked)
    np.testing.assert_allclose(q @ r, d, atol=1e-12)
    np.testing.assert_allclose(q.T @ q, np.eye(3), atol=1e-12)
    assert np.all(np.diag(r) > 0) and np.allclose(np.tril(r, -1), 0)
    np.testing.assert_allclose(np.reshape(orientation.unshear(d), (3, 3)) @ r, np.eye(3), atol=1e-12)
    assert orientation.unshear(tilt(0.0, rotate=35.0)) is None  # a rotation is not a shear


@pytest.mark.parametrize("renderer", ["reference", "fast", "sim"])
@pytest.mark.parametrize("mode", ["composite", "mip"])
def test_one_object_on_a_sheared_and_a_straight_grid_renders_the_same_picture(renderer, mode):
    straight = sampled(np.eye(3))
    d = tilt(25.0, rotate=20.0, mirror=True)
    sheared = sampled(d)
    cam = camera("right", azimuth=30.0, elevation=20.0)

    def draw(data, spacing, origin, direction):
        if renderer == "reference":
            return reference(data, spacing, origin, direction, cam, mode)
        return device_render(renderer, data, spacing, origin, direction, cam, mode)

    a, b = draw(*straight, None), draw(*sheared, d)
    assert a[..., 3].max() > 0.3, "the render is blank"
    assert psnr(a, b) >= 35.0, (renderer, mode, psnr(a, b))
    # the shear matters: the same voxels on the rigid part of the grid alone are another picture
    q, _ = orientation.rigid_and_shear(d)
    assert psnr(draw(*sheared, q), b) < 30.0


def sheared_nifti(tmp_path, name, direction, spacing=(0.9, 1.0, 1.1)):
    """The object written by nibabel on a sheared grid (sform and qform codes set: the sform
    holds the shear, the qform only its rigid part), read back through cube3.io."""
    data, spacing, origin = sampled(direction, spacing=spacing)
    affine = np.eye(4)
    affine[:3, :3] = direction * np.asarray(spacing)
    affine[:3, 3] = origin
    img = nib.Nifti1Image(np.ascontiguousarray(data.transpose(2, 1, 0)), affine)
    img.set_sform(affine, code=1)
    path = tmp_path / f"{name}.nii.gz"
    nib.save(img, str(path))
    vf = io.load(path)
    np.testing.assert_allclose(np.reshape(vf.direction, (3, 3)), direction, atol=1e-6)
    np.testing.assert_array_equal(vf.data, data)
    return vf


MODES = ["composite", "shaded", "mip", "minip", "xray", "depth_cue", "first_opaque", "first_opaque_shaded"]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("engine", ["fast", "sim"])
def test_every_mode_renders_a_sheared_nifti_as_the_reference(tmp_path, engine, mode):
    d = tilt(18.0, rotate=40.0, mirror=True)
    vf = sheared_nifti(tmp_path, "sheared", d)
    shading = mode.endswith("shaded")
    mode = mode.removesuffix("_shaded").replace("shaded", "composite")
    cam = camera("left", azimuth=-35.0, elevation=25.0)
    planes = [(tuple(CENTRE + [0.0, 0.0, 6.0]), (0.2, 0.1, -1.0))]  # a clip plane, world space
    got = device_render(engine, vf.data, vf.spacing, vf.origin, vf.direction, cam, mode, shading, clip_planes=planes)
    want = reference(vf.data, vf.spacing, vf.origin, vf.direction, cam, mode, shading, clip_planes=planes)
    assert want[..., 3].max() > 0.05
    # The sim engine samples on Cube-3's lattices with its own gradient stencil: measured on this
    # object 39-75 dB sheared, 33-74 dB on its straight grid; first opaque is its lowest both ways.
    bound = 50.0 if engine == "fast" else (30.0 if mode == "first_opaque" else 40.0)
    assert psnr(got, want) >= bound, (engine, mode, shading, psnr(got, want))


@pytest.mark.parametrize("mode", ["composite", "mip", "xray"])
def test_bricks_of_a_sheared_volume_composite_to_the_devices_picture(mode):
    """render_local as the MPI ranks render (each brick a volume of direction R in the grid
    frame, rays and the brick order through its unshear) equals the device's one volume."""
    rng = np.random.default_rng()
    r = np.linalg.qr(tilt(float(rng.uniform(12, 30))))[1]
    r = r * np.sign(np.diag(r))[:, None]  # upper triangular, positive diagonal, unit columns
    data, spacing, origin = sampled(r)
    grid = orientation.grid_origin(origin, r)
    cam = camera(azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-40, 40)))
    dev = cube3.Device()
    kw = dict(spacing=spacing, origin=grid, mode=mode, transfer_function=_tf(mode), scalar_range=(0.0, 60000.0),
              renderer=device_renderer(dev), shear=r)
    one = render_local(data, 1, cam, *SIZE, **kw)
    many = render_local(data, int(rng.integers(2, 6)), cam, *SIZE, **kw)
    whole = device_render("fast", data, spacing, origin, r, cam, mode)
    assert whole[..., 3].max() > 0.05
    np.testing.assert_allclose(many, one, atol=1e-5)
    assert psnr(many, whole) >= 45.0, psnr(many, whole)
