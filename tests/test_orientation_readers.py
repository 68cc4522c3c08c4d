"""Every reader keeps its format's orientation: a file written by that format's own library
(nibabel, pydicom, pynrrd, SimpleITK, VTK) with an oblique direction, or a sheared one (axes
not at right angles), read through cube3.io, places each voxel where the library says it is
(in RAS world space: LPS formats turned round), and holds the voxels in the file's own order
(nothing resampled)."""
import numpy as np
import pytest

from cube3 import io, orientation

LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])
NX, NY, NZ = 7, 6, 5
SPACING = (0.7, 0.9, 1.3)
ORIGIN = (12.0, -30.0, 45.0)
CORNERS = [(0, 0, 0), (NX - 1, 0, 0), (0, NY - 1, 0), (0, 0, NZ - 1), (NX - 1, NY - 1, NZ - 1), (3, 2, 1)]


def rotation(degrees=9.0, axis=(0.2, 0.4, 1.0)) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(degrees)
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


DIRECTION = rotation() @ np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])  # oblique, axes swapped, mirrored
_LEAN = np.array([[1.0, 0.2, -0.3], [0.0, 1.0, 0.25], [0.0, 0.0, 1.0]])
SHEARED = DIRECTION @ (_LEAN / np.linalg.norm(_LEAN, axis=0))  # the same, its axes leaning (unit columns)
DIRECTIONS = pytest.mark.parametrize("direction", [DIRECTION, SHEARED], ids=["oblique", "sheared"])


def volume() -> np.ndarray:
    """(nz, ny, nx) uint16, every voxel distinct."""
    return np.arange(NX * NY * NZ, dtype=np.uint16).reshape(NZ, NY, NX) * 7


def world(vf, ijk) -> np.ndarray:
    return np.asarray(vf.origin) + np.reshape(vf.direction, (3, 3)) @ (np.asarray(vf.spacing) * np.asarray(ijk))


def check(vf, physical, voxels=None):
    """physical(ijk) -> the library's world point of voxel ijk, in RAS."""
    voxels = volume() if voxels is None else voxels
    np.testing.assert_array_equal(vf.data, voxels)
    for ijk in CORNERS:
        np.testing.assert_allclose(world(vf, ijk), physical(ijk), atol=1e-6, err_msg=str(ijk))


@DIRECTIONS
def test_nifti_sform_by_nibabel(tmp_path, direction):
    import nibabel as nib

    affine = np.eye(4)
    affine[:3, :3] = direction * SPACING
    affine[:3, 3] = ORIGIN
    img = nib.Nifti1Image(volume().transpose(2, 1, 0), affine)
    nib.save(img, tmp_path / "a.nii.gz")
    vf = io.load(tmp_path / "a.nii.gz")
    assert vf.patient_frame == "RAS"
    check(vf, lambda ijk: nib.affines.apply_affine(affine, ijk))


def test_nifti_qform_only_and_a_sheared_sform(tmp_path):
    import nibabel as nib

    q = np.eye(4)
    q[:3, :3] = DIRECTION * SPACING
    q[:3, 3] = ORIGIN
    img = nib.Nifti1Image(volume().transpose(2, 1, 0), None)
    img.set_qform(q, code="scanner")
    sheared = q.copy()
    sheared[:3, 2] += 0.3 * q[:3, 1]  # a gantry tilt: z steps lean along y
    img.set_sform(sheared, code="aligned")
    nib.save(img, tmp_path / "q.nii")
    vf = io.load(tmp_path / "q.nii")  # nibabel's rule: the sform when its code is set, sheared or not
    check(vf, lambda ijk: nib.affines.apply_affine(sheared, ijk))
    assert orientation.is_sheared(vf.direction)
    img.set_sform(None, code=0)
    nib.save(img, tmp_path / "s.nii")
    vf = io.load(tmp_path / "s.nii")  # no sform: the qform
    check(vf, lambda ijk: nib.affines.apply_affine(img.get_qform(), ijk))
    flat = q.copy()
    flat[:3, 2] = 0.5 * DIRECTION[:, 0] + 0.5 * DIRECTION[:, 1] + 0.02 * DIRECTION[:, 2]  # z nearly in the x-y plane
    img.set_sform(flat, code="aligned")
    nib.save(img, tmp_path / "d.nii")
    degenerate = r"d\.nii: .*axis x is 2\.[0-9]+ degrees from the plane of axes y and z"
    with pytest.raises(io.VolumeFileError, match=degenerate):
        io.load(tmp_path / "d.nii")
    plain = nib.Nifti1Image(volume().transpose(2, 1, 0), None)  # no sform, no qform: no patient frame
    plain.header.set_zooms(SPACING)
    nib.save(plain, tmp_path / "p.nii")
    vf = io.load(tmp_path / "p.nii")
    assert vf.patient_frame == "" and vf.origin == (0.0, 0.0, 0.0)
    np.testing.assert_allclose(vf.spacing, SPACING, rtol=1e-6)


def write_dicom_series(folder, row, col, position) -> None:
    """volume() as a DICOM series written by pydicom, one file per slice in a shuffled order:
    rows along `row`, columns along `col` (LPS unit vectors), slice k at position(k)."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, MRImageStorage, generate_uid

    folder.mkdir()
    series, vol = generate_uid(), volume()
    for k in np.random.default_rng().permutation(NZ):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID, meta.MediaStorageSOPInstanceUID = MRImageStorage, generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = MRImageStorage, meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID, ds.StudyInstanceUID, ds.Modality = series, generate_uid(), "MR"
        ds.Rows, ds.Columns = NY, NX
        ds.PixelSpacing = [SPACING[1], SPACING[0]]
        ds.ImageOrientationPatient = [*map(float, row), *map(float, col)]
        ds.ImagePositionPatient = [float(v) for v in position(int(k))]
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        ds.PixelData = vol[k].tobytes()
        ds.save_as(folder / f"IM{k:03d}.dcm", enforce_file_format=True)


def test_dicom_oblique_series_by_pydicom(tmp_path):
    d_lps = rotation(9.0, (1.0, 0.3, 0.0))  # rows, columns and the slice normal, tilted
    row, col, normal = d_lps[:, 0], d_lps[:, 1], d_lps[:, 2]
    write_dicom_series(tmp_path / "mr", row, col, lambda k: np.asarray(ORIGIN) + k * SPACING[2] * normal)
    vf = io.load(tmp_path / "mr")
    assert vf.patient_frame == "RAS" and vf.format == "dicom"
    check(vf, lambda ijk: LPS_TO_RAS @ (np.asarray(ORIGIN) + d_lps @ (np.asarray(SPACING) * ijk)))


@DIRECTIONS
@pytest.mark.parametrize("space", ["left-posterior-superior", "right-anterior-superior"])
def test_nrrd_space_directions_by_pynrrd(tmp_path, space, direction):
    import nrrd

    steps = direction * SPACING  # columns: one index step along x, y, z
    nrrd.write(str(tmp_path / "a.nrrd"), volume().transpose(2, 1, 0),
               {"space": space, "space directions": steps.T, "space origin": np.asarray(ORIGIN)})
    vf = io.load(tmp_path / "a.nrrd")
    flip = LPS_TO_RAS if space.startswith("left") else np.eye(3)
    assert vf.patient_frame == "RAS"
    check(vf, lambda ijk: flip @ (np.asarray(ORIGIN) + steps @ np.asarray(ijk, float)))


@DIRECTIONS
@pytest.mark.parametrize("ext", ["mha", "mhd"])
def test_metaimage_direction_by_simpleitk(tmp_path, ext, direction):
    sitk = pytest.importorskip("SimpleITK")
    img = sitk.GetImageFromArray(volume())
    img.SetSpacing(SPACING)
    img.SetOrigin(ORIGIN)
    img.SetDirection(tuple(direction.reshape(-1)))
    sitk.WriteImage(img, str(tmp_path / f"a.{ext}"))
    vf = io.load(tmp_path / f"a.{ext}")
    assert vf.patient_frame == "RAS"
    check(vf, lambda ijk: LPS_TO_RAS @ np.asarray(img.TransformIndexToPhysicalPoint(tuple(int(v) for v in ijk))))


@DIRECTIONS
def test_vti_direction_matrix_by_vtk(tmp_path, direction):
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk

    im = vtk.vtkImageData()
    im.SetDimensions(NX, NY, NZ)
    im.SetSpacing(*SPACING)
    im.SetOrigin(*ORIGIN)
    im.SetDirectionMatrix(*direction.reshape(-1))
    arr = numpy_to_vtk(volume().reshape(-1), deep=True)
    arr.SetName("v")
    im.GetPointData().SetScalars(arr)
    w = vtk.vtkXMLImageDataWriter()
    w.SetFileName(str(tmp_path / "a.vti"))
    w.SetInputData(im)
    w.Write()
    vf = io.load(tmp_path / "a.vti")
    assert vf.patient_frame == ""  # VTK keeps no patient frame: world coordinates as they are
    def physical(ijk):
        out = [0.0, 0.0, 0.0]
        im.TransformIndexToPhysicalPoint([int(v) for v in ijk], out)
        return np.asarray(out)

    check(vf, physical)


def test_a_gantry_tilted_dicom_series_is_read_as_a_sheared_grid(tmp_path):
    """Slices that step sideways (a tilted CT gantry): the z axis is the step between slices,
    so every voxel is where its ImagePositionPatient puts it (a sheared grid, nothing resampled)."""
    tilt = np.radians(12.0)
    step = np.array([0.0, SPACING[2] * np.tan(tilt), SPACING[2]])
    write_dicom_series(tmp_path / "ct", (1.0, 0.0, 0.0), (0.0, 1.0, 0.0), lambda k: np.asarray(ORIGIN) + k * step)
    vf = io.load(tmp_path / "ct")
    assert orientation.is_sheared(vf.direction)
    lps = np.column_stack([(SPACING[0], 0, 0), (0, SPACING[1], 0), step])
    check(vf, lambda ijk: LPS_TO_RAS @ (np.asarray(ORIGIN) + lps @ np.asarray(ijk, float)))
    d = np.reshape(vf.direction, (3, 3))
    assert abs(np.degrees(np.arccos(abs(d[:, 1] @ d[:, 2]))) - (90 - 12.0)) < 1e-6
