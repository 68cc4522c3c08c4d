"""Oriented volumes (cube3.orientation): one anatomy stored in several voxel orders, written by
nibabel as NIfTI with the affine that says so, read through cube3.io, renders the same picture
for the same world camera, on both engines; an oblique one renders as the float64 reference
maps its rays; a marker on the patient's left shows on the viewer's right from the front."""
import nibabel as nib
import numpy as np
import pytest

import cube3
from cube3 import io, orientation
from cube3.camera import default_view
from cube3.reference import psnr, render_reference

SHAPE_XYZ = (26, 22, 18)        # (nx, ny, nz) of the RAS original
SPACING = (0.9, 1.1, 1.4)
ORIGIN = (-12.0, -8.0, 4.0)
SIZE = (48, 40)


def anatomy() -> np.ndarray:
    """(nx, ny, nz) uint16 in RAS voxel order: a head-like ellipsoid, a nose in front (+y), a
    bright marker on the patient's left (-x) near the top (+z): no symmetry left."""
    x, y, z = np.meshgrid(*(np.linspace(-1, 1, n) for n in SHAPE_XYZ), indexing="ij")
    v = 0.5 * ((x / 0.8) ** 2 + (y / 0.9) ** 2 + (z / 0.85) ** 2 < 1)
    v = v + 0.4 * ((x ** 2 + (y - 0.85) ** 2 + z ** 2) < 0.05)                     # nose, anterior
    v = v + 0.5 * (((x + 0.55) ** 2 + y ** 2 + (z - 0.45) ** 2) < 0.04)            # marker, left-superior
    return (v / v.max() * 60000).astype(np.uint16)


def ras_image(smooth: bool = False) -> nib.Nifti1Image:
    """smooth: edges blurred over a voxel or two, so gradients (shading) are defined everywhere."""
    from cube3.phantoms import _smooth

    affine = np.diag([*SPACING, 1.0])
    affine[:3, 3] = ORIGIN
    data = anatomy()
    return nib.Nifti1Image(_smooth(data.astype(np.float64), 1.5).astype(np.uint16) if smooth else data, affine)


def stored_as(img: nib.Nifti1Image, codes: str) -> nib.Nifti1Image:
    """The same anatomy in another voxel order (axes permuted and flipped), its affine saying so."""
    ornt = nib.orientations.ornt_transform(nib.io_orientation(img.affine), nib.orientations.axcodes2ornt(tuple(codes)))
    return img.as_reoriented(ornt)


def oblique(img: nib.Nifti1Image, degrees: float = 9.0) -> nib.Nifti1Image:
    """Turned by `degrees` about an axis through the volume's centre, as a tilted acquisition."""
    c = img.affine @ np.array([*(np.array(img.shape) - 1) / 2.0, 1.0])
    axis = np.array([0.3, 1.0, 0.5]) / np.linalg.norm([0.3, 1.0, 0.5])
    t = np.radians(degrees)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(4)
    r[:3, :3] = np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k
    move, back = np.eye(4), np.eye(4)
    move[:3, 3], back[:3, 3] = -c[:3], c[:3]
    return nib.Nifti1Image(np.asanyarray(img.dataobj), back @ r @ move @ img.affine)


def read(img: nib.Nifti1Image, tmp_path, name: str):
    path = tmp_path / f"{name}.nii.gz"
    nib.save(img, str(path))
    return io.load(path)


def world_camera(view: str = "anterior") -> cube3.Camera:
    nx, ny, nz = SHAPE_XYZ
    bounds = orientation.world_bounds((nz, ny, nx), SPACING, ORIGIN)
    return cube3.Camera.framing(bounds, view=view, azimuth=25.0, elevation=15.0)


def render(vf, engine: str, camera: cube3.Camera, mode: str = "composite", shading: bool = False) -> np.ndarray:
    dev = cube3.Device(engine=engine)
    vol = dev.load_volume(vf.data, spacing=vf.spacing, origin=vf.origin, direction=vf.direction,
                          scalar_range=(0.0, 60000.0))
    return dev.render(vol, camera, *SIZE, mode=mode, transfer_function=_tf(mode), shading=shading)


def _tf(mode: str) -> cube3.TransferFunction:
    if mode in ("mip", "minip", "xray"):
        return cube3.TransferFunction.grey_ramp(range=(0.0, 60000.0))
    if mode == "first_opaque":  # opaque from a third of the range up: the first surface there
        return cube3.TransferFunction(color=[(0, 0.9, 0.8, 0.7), (1, 1.0, 1.0, 1.0)],
                                      opacity=[(0, 0), (0.3, 0), (0.35, 1), (1, 1)], range=(0.0, 60000.0))
    return cube3.TransferFunction(color=[(0, 0.9, 0.8, 0.7), (1, 1.0, 1.0, 1.0)],
                                  opacity=[(0, 0), (0.3, 0.05), (1, 0.6)], range=(0.0, 60000.0))


@pytest.mark.parametrize("engine", ["fast", "sim"])
@pytest.mark.parametrize("codes", ["LAS", "PIR", "ASL", "LPI"])
def test_one_anatomy_in_any_voxel_order_renders_the_same_picture(tmp_path, engine, codes):
    ras = read(ras_image(), tmp_path, "ras")
    other = read(stored_as(ras_image(), codes), tmp_path, codes)
    assert ras.patient_frame == other.patient_frame == "RAS"
    assert orientation.anatomical_labels(other.direction, other.patient_frame) == codes
    assert other.data.shape != ras.data.shape or not np.array_equal(other.data, ras.data)
    np.testing.assert_allclose(other.bounds, ras.bounds, atol=1e-9)
    for mode in ("composite", "mip"):
        cam = world_camera()
        a, b = render(ras, engine, cam, mode), render(other, engine, cam, mode)
        assert a[..., 3].max() > 0.3, "the render is blank"
        assert psnr(a, b) >= 40.0, (codes, mode, psnr(a, b))


@pytest.mark.parametrize("mode", ["first_opaque", "minip", "xray", "depth_cue", "shaded"])
def test_every_mode_renders_an_oblique_mirrored_volume_as_the_reference(tmp_path, mode):
    vf = read(oblique(stored_as(ras_image(smooth=True), "PIR")), tmp_path, "oblique")
    shading, mode = (True, "composite") if mode == "shaded" else (False, mode)
    cam = world_camera("right")
    got = render(vf, "fast", cam, mode, shading)
    ref = render_reference(vf.data, cam, *SIZE, spacing=vf.spacing, origin=vf.origin, direction=vf.direction,
                           mode=mode, transfer_function=_tf(mode), scalar_range=(0.0, 60000.0), shading=shading)
    assert ref[..., 3].max() > 0.05
    assert psnr(got, ref) >= 40.0, (mode, shading, psnr(got, ref))


@pytest.mark.parametrize("engine", ["fast", "sim"])
def test_an_oblique_volume_renders_as_the_reference_maps_its_rays(tmp_path, engine):
    vf = read(oblique(stored_as(ras_image(), "LPS")), tmp_path, "oblique")
    d = np.asarray(vf.direction).reshape(3, 3)
    assert abs(abs(np.linalg.det(d)) - 1) < 1e-9 and not np.allclose(np.abs(d), np.round(np.abs(d)))
    cam = world_camera()
    for mode in ("composite", "mip"):
        got = render(vf, engine, cam, mode)
        ref = render_reference(vf.data, cam, *SIZE, spacing=vf.spacing, origin=vf.origin, direction=vf.direction,
                               mode=mode, transfer_function=_tf(mode), scalar_range=(0.0, 60000.0))
        assert got[..., 3].max() > 0.3
        assert psnr(got, ref) >= 40.0, (mode, psnr(got, ref))
    # and it is not the straight volume's picture: the 9 degrees show
    straight = render(read(ras_image(), tmp_path, "ras"), engine, cam)
    assert psnr(render(vf, engine, cam), straight) < 35.0


@pytest.mark.parametrize("codes", ["RAS", "LAS"])
def test_the_patients_left_is_on_the_viewers_right_from_the_front(tmp_path, codes):
    vf = read(stored_as(ras_image(), codes), tmp_path, codes)
    nx, ny, nz = SHAPE_XYZ
    cam = cube3.Camera.framing(orientation.world_bounds((nz, ny, nx), SPACING, ORIGIN), view="anterior")
    img = render(vf, "fast", cam, "mip")[..., 0]
    # the marker is the brightest thing, left-superior: right half of the picture, top half
    row, col = np.unravel_index(np.argmax(img), img.shape)
    assert col > SIZE[0] / 2 and row < SIZE[1] / 2, (codes, row, col)


def test_the_default_view_of_patient_data_is_anterior_and_orbits_turn_about_superior(tmp_path):
    from cube3_app.options import orbit_camera

    vf = read(ras_image(), tmp_path, "ras")
    cam = orbit_camera(vf.bounds, view=default_view(vf.patient_frame))
    np.testing.assert_allclose(cam.direction, (0, -1, 0), atol=1e-12)  # looking from the front, backwards
    np.testing.assert_allclose(cam.view_up, (0, 0, 1), atol=1e-12)
    turned = cam.orbit(azimuth=90)  # a turntable: the camera stays level, superior stays up
    np.testing.assert_allclose(turned.view_up, (0, 0, 1), atol=1e-12)
    assert abs(turned.position[2] - cam.position[2]) < 1e-9
    assert default_view("") == "superior"  # data without a patient frame: VTK's reset camera


def test_a_degenerate_direction_is_refused_naming_the_angle():
    d = np.eye(3)
    d[:, 2] = [0.0, np.sin(np.radians(80)), np.cos(np.radians(80))]  # z tilted 80 degrees towards y
    with pytest.raises(ValueError, match=r"axes y and z meet at 10\.000 degrees: a grid this sheared"):
        cube3.Device().load_volume(np.zeros((4, 4, 4), np.uint8), direction=d)
    d[:, 2] = [0.0, np.sin(np.radians(10)), np.cos(np.radians(10))]  # a 10 degree gantry tilt: a sheared grid
    vol = cube3.Device().load_volume(np.zeros((4, 4, 4), np.uint8), direction=d)
    assert vol.unshear is not None
    with pytest.raises(ValueError, match="has length 2"):
        orientation.direction_matrix(np.diag([2.0, 1.0, 1.0]))


def test_clip_planes_are_in_world_space_for_an_oriented_volume(tmp_path):
    ras = read(ras_image(), tmp_path, "ras")
    other = read(stored_as(ras_image(), "PIR"), tmp_path, "pir")
    cam = world_camera()
    planes = [((0.0, 0.0, 6.0), (0.0, 0.3, -1.0))]  # keep below z = 6 (tilted)
    imgs = []
    for vf in (ras, other):
        dev = cube3.Device()
        vol = dev.load_volume(vf.data, spacing=vf.spacing, origin=vf.origin, direction=vf.direction,
                              scalar_range=(0.0, 60000.0))
        imgs.append(dev.render(vol, cam, *SIZE, mode="mip", transfer_function=_tf("mip"), clip_planes=planes))
    full = render(ras, "fast", cam, "mip")
    assert psnr(imgs[0], imgs[1]) >= 40.0
    assert psnr(imgs[0], full) < 40.0, "the plane cut something away"
