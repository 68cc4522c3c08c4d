"""VTK-family files (.vti .vtk .vtr .nrrd .nhdr .mha .mhd): written by VTK's own writers or by
hand per the format spec, read through cube3.io, rendered, compared with the source array."""
import numpy as np
import pytest

from cube3 import io
from io_common import NX, NY, NZ, assert_renders_like, blob

SPACING, ORIGIN = (0.5, 1.0, 2.0), (1.0, -2.0, 3.0)


def image_data(vol):
    import pyvista as pv

    g = pv.ImageData(dimensions=(NX, NY, NZ), spacing=SPACING, origin=ORIGIN)
    g.point_data["density"] = vol.reshape(-1)
    return g


@pytest.mark.parametrize("ext", ["vti", "vtk"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.int16])
def test_pyvista_image_files(tmp_path, ext, dtype):
    vol = blob(dtype)
    path = tmp_path / f"v.{ext}"
    image_data(vol).save(path)
    vf = io.load(path)
    assert vf.format == ext and vf.scalar_name == "density"
    assert_renders_like(vf, vol, SPACING, ORIGIN)
    assert vf.dtype == (np.float32 if dtype == np.int16 and vol.min() < 0 else vf.dtype)


@pytest.mark.parametrize("ext", ["mha", "mhd"])
def test_metaimage_written_by_vtk(tmp_path, ext):
    import vtk
    vol = blob(np.uint16)
    w = vtk.vtkMetaImageWriter()
    w.SetFileName(str(tmp_path / f"v.{ext}"))
    w.SetInputData(image_data(vol))
    w.SetCompression(ext == "mha")
    w.Write()
    assert_renders_like(io.load(tmp_path / f"v.{ext}"), vol, SPACING, ORIGIN)


def write_nrrd(path, vol, detached=False):
    header = (f"NRRD0004\ntype: {vol.dtype.name}\ndimension: 3\nsizes: {NX} {NY} {NZ}\n"
              f"spacings: {SPACING[0]} {SPACING[1]} {SPACING[2]}\n"
              f"axis mins: {ORIGIN[0]} {ORIGIN[1]} {ORIGIN[2]}\nencoding: raw\nendian: little\n")
    if detached:
        raw = path.with_suffix(".raw")
        raw.write_bytes(vol.astype("<" + vol.dtype.str[1:]).tobytes())
        path.write_text(header + f"data file: {raw.name}\n")
    else:
        path.write_bytes((header + "\n").encode() + vol.astype("<" + vol.dtype.str[1:]).tobytes())


@pytest.mark.parametrize("detached", [False, True], ids=["nrrd", "nhdr"])
def test_nrrd_written_by_hand(tmp_path, detached):
    vol = blob(np.uint16)
    path = tmp_path / ("v.nhdr" if detached else "v.nrrd")
    write_nrrd(path, vol, detached)
    vf = io.load(path)
    # vtkNrrdReader takes the spacing from `spacings`; it leaves the origin at 0 for `axis mins`.
    assert_renders_like(vf, vol, SPACING, vf.origin)


def test_vtr_uniform_is_a_volume(tmp_path):
    import pyvista as pv

    vol = blob(np.float32)
    xs = [ORIGIN[a] + SPACING[a] * np.arange(n) for a, n in enumerate((NX, NY, NZ))]
    g = pv.RectilinearGrid(*xs)
    g.point_data["f"] = vol.reshape(-1)
    g.save(tmp_path / "u.vtr")
    assert_renders_like(io.load(tmp_path / "u.vtr"), vol, SPACING, ORIGIN)


def test_vtr_non_uniform_is_resampled_linearly(tmp_path):
    import pyvista as pv

    x = np.array([0.0, 1.0, 3.0, 4.0])  # gaps 1, 2, 1: resampled at step 1 -> 0, 1, 2, 3, 4
    y = np.arange(3.0)
    z = np.arange(2.0)
    zz, yy, xx = np.meshgrid(z, y, x, indexing="ij")
    g = pv.RectilinearGrid(x, y, z)
    g.point_data["f"] = (10 * xx + yy + 100 * zz).astype(np.float32).reshape(-1)
    g.save(tmp_path / "n.vtr")
    vf = io.load(tmp_path / "n.vtr")
    assert vf.shape == (2, 3, 5) and vf.spacing == (1.0, 1.0, 1.0)
    np.testing.assert_allclose(vf.data[1, 2], 100 + 2 + 10 * np.arange(5.0), atol=1e-5)  # linear in x


def test_pick_a_named_array_and_errors_name_the_file(tmp_path):
    g = image_data(blob(np.uint16))
    g.point_data["other"] = np.arange(NX * NY * NZ, dtype=np.float32)
    g.point_data["vec"] = np.zeros((NX * NY * NZ, 3), np.float32)
    g.save(tmp_path / "m.vti")
    vf = io.load(tmp_path / "m.vti", scalars="other")
    assert vf.data[0, 0, 1] == 1 and vf.data[1, 0, 0] == NX * NY
    with pytest.raises(io.VolumeFileError, match=r"m\.vti: has no point array 'nope'"):
        io.load(tmp_path / "m.vti", scalars="nope")
    with pytest.raises(io.VolumeFileError, match=r"m\.vti: point array 'vec' has 3 components"):
        io.load(tmp_path / "m.vti", scalars="vec")
    (tmp_path / "bad.vti").write_text("<VTKFile> truncated")
    with pytest.raises(io.VolumeFileError, match=r"bad\.vti"):
        io.load(tmp_path / "bad.vti")
    with pytest.raises(io.VolumeFileError, match=r"nothing\.vti: no such file"):
        io.load(tmp_path / "nothing.vti")


def test_array_named_with_bytes_that_are_not_utf8(tmp_path):
    # Found by the reader fuzz (2 bytes overwritten in a legacy .vtk's array name): pyvista hands
    # such a name back as bytes and refuses it as a key; the volume still loads, the name as text.
    vol = blob(np.uint16)
    path = tmp_path / "v.vtk"
    image_data(vol).save(path, binary=True)
    raw = bytearray(path.read_bytes())
    at = raw.index(b"density")
    raw[at:at + 2] = b"\xff\xfe"
    path.write_bytes(bytes(raw))
    vf = io.load(path)
    assert vf.scalar_name == "\ufffd\ufffdnsity"
    assert_renders_like(vf, vol, SPACING, ORIGIN)
    assert io.load(path, scalars=vf.scalar_name).scalar_name == vf.scalar_name
