"""NIfTI (3D, 4D, .nii and .nii.gz) through nibabel and DICOM series folders through pydicom:
files generated with those libraries, read through cube3.io, rendered, compared."""
import numpy as np
import pytest

from cube3 import io
from io_common import NX, NY, NZ, assert_renders_like, blob

SPACING, ORIGIN = (0.8, 0.8, 2.5), (-10.0, 5.0, 30.0)


def nifti(vol_zyx, path, steps=None):
    import nibabel as nib

    affine = np.diag([*SPACING, 1.0])
    affine[:3, 3] = ORIGIN
    data = np.transpose(vol_zyx, (2, 1, 0)) if steps is None else np.stack(
        [np.transpose(s, (2, 1, 0)) for s in steps], axis=-1)
    nib.save(nib.Nifti1Image(data, affine), str(path))


@pytest.mark.parametrize("name", ["head.nii", "head.nii.gz"])
def test_nifti_3d(tmp_path, name):
    vol = blob(np.int16)
    nifti(vol, tmp_path / name)
    vf = io.load(tmp_path / name)
    assert vf.n_steps == 1 and vf.format == "nifti"
    assert_renders_like(vf, vol, SPACING, ORIGIN)


def test_nifti_4d_is_a_series(tmp_path):
    steps = [np.roll(blob(np.uint16), 2 * t, axis=2) for t in range(4)]
    nifti(None, tmp_path / "beat.nii.gz", steps)
    vf = io.load(tmp_path / "beat.nii.gz")
    assert vf.n_steps == 4 and vf.format == "nifti-4d"
    for t in (0, 3):
        np.testing.assert_array_equal(vf.step(t), steps[t])
    assert_renders_like(vf, steps[0], SPACING, ORIGIN)
    with pytest.raises(io.VolumeFileError, match=r"beat\.nii\.gz: time step 4 is out of range 0\.\.3"):
        vf.step(4)


def test_nifti_with_an_unknown_units_code_reads_as_unknown_units(tmp_path):
    """xyzt_units (header byte 123) = 7 is no code nibabel knows (it raises KeyError); the
    file reads, its units unknown (found by test_fuzz_readers, seed 3320847612)."""
    vol = blob(np.int16)
    nifti(vol, tmp_path / "units.nii")
    raw = bytearray((tmp_path / "units.nii").read_bytes())
    raw[123] = 7
    (tmp_path / "units.nii").write_bytes(bytes(raw))
    vf = io.load(tmp_path / "units.nii")
    assert vf.n_steps == 1
    assert_renders_like(vf, vol, SPACING, ORIGIN)


def test_nifti_broken_names_the_file(tmp_path):
    (tmp_path / "broken.nii.gz").write_bytes(b"\x1f\x8b not really gzip")
    with pytest.raises(io.VolumeFileError, match=r"broken\.nii\.gz: cannot be read as NIfTI"):
        io.load(tmp_path / "broken.nii.gz")


def write_dicom_series(folder, vol_zyx, slope=1.0, intercept=-1024.0, shuffle=True, ext=".dcm"):
    """A CT series as a scanner writes it: one file per slice, stored values = (HU - intercept) / slope,
    files named in an order unrelated to the slice position."""
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import CTImageStorage, ExplicitVRLittleEndian, generate_uid

    folder.mkdir()
    series, study = generate_uid(), generate_uid()
    order = np.random.default_rng().permutation(len(vol_zyx)) if shuffle else np.arange(len(vol_zyx))
    for n, k in enumerate(order):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID, ds.SOPInstanceUID = CTImageStorage, meta.MediaStorageSOPInstanceUID
        ds.SeriesInstanceUID, ds.StudyInstanceUID, ds.Modality = series, study, "CT"
        ds.Rows, ds.Columns = vol_zyx.shape[1], vol_zyx.shape[2]
        ds.PixelSpacing = [SPACING[1], SPACING[0]]  # row spacing (y), column spacing (x)
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [ORIGIN[0], ORIGIN[1], ORIGIN[2] + SPACING[2] * int(k)]
        ds.InstanceNumber = int(n) + 1
        ds.SliceThickness = SPACING[2]
        ds.RescaleSlope, ds.RescaleIntercept = slope, intercept
        ds.SamplesPerPixel, ds.PhotometricInterpretation = 1, "MONOCHROME2"
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
        stored = np.round((vol_zyx[k].astype(np.float64) - intercept) / slope).astype(np.uint16)
        ds.PixelData = stored.tobytes()
        ds.save_as(folder / f"IM{n:04d}{ext}", enforce_file_format=True)


@pytest.mark.parametrize("ext", [".dcm", ""], ids=["dcm", "no-extension"])
def test_dicom_series_folder_sorted_and_rescaled_to_hu(tmp_path, ext):
    hu = (blob(np.float32) * 2000 - 1000).round().astype(np.float32)  # -1000 .. 1000 HU
    write_dicom_series(tmp_path / "ct", hu, ext=ext)
    vf = io.load(tmp_path / "ct")
    assert vf.format == "dicom" and vf.shape == (NZ, NY, NX) and vf.patient_frame == "RAS"
    # DICOM's patient coordinates are LPS; world space is RAS (x and y turned round)
    lps_to_ras = np.diag([-1.0, -1.0, 1.0])
    assert_renders_like(vf, hu, SPACING, tuple(lps_to_ras @ ORIGIN), direction=lps_to_ras)
    one = io.load(next((tmp_path / "ct").iterdir()))  # one slice file opens its series
    assert one.shape == (NZ, NY, NX)


def test_dicom_errors_name_the_file(tmp_path):
    write_dicom_series(tmp_path / "ct", blob(np.float32)[:3] * 100, shuffle=False)
    first = sorted((tmp_path / "ct").iterdir())[0]
    first.write_bytes(first.read_bytes()[:-100])  # an incomplete copy: pixel data cut short
    with pytest.raises(io.VolumeFileError, match=first.name + ": cannot decode the pixel data"):
        io.load(tmp_path / "ct")
