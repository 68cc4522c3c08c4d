"""Image stacks through OpenImageIO (multi-page TIFF; numbered PNG/TIFF/EXR series; a folder of
slices), raw files with explicit layout, and 4D folders of steps: generated, read, rendered."""
import numpy as np
import pytest

from cube3 import io
from io_common import NX, NY, NZ, assert_renders_like, blob


def write_slice(path, plane):
    import OpenImageIO as oiio

    fmt = {np.dtype(np.uint8): oiio.UINT8, np.dtype(np.uint16): oiio.UINT16}.get(plane.dtype, oiio.FLOAT)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), oiio.ImageSpec(plane.shape[1], plane.shape[0], 1, fmt)), oiio.geterror()
    assert out.write_image(np.ascontiguousarray(plane)[..., None])  # (h, w, 1): OIIO reads 2D as (w, c)
    out.close()


def write_multipage_tiff(path, vol):
    import OpenImageIO as oiio

    specs = [oiio.ImageSpec(NX, NY, 1, oiio.UINT16) for _ in range(len(vol))]
    out = oiio.ImageOutput.create(str(path))
    assert out.supports("multiimage")
    assert out.open(str(path), specs), out.geterror()
    for k, plane in enumerate(vol):
        if k:
            assert out.open(str(path), specs[k], "AppendSubimage"), out.geterror()
        assert out.write_image(np.ascontiguousarray(plane)[..., None])  # (h, w, 1): OIIO reads 2D as (w, c)
    out.close()


def as_stack(vol):
    """What a slice reader yields: image row 0 is the top, so y runs the other way."""
    return vol[:, ::-1, :]


def test_multipage_tiff(tmp_path):
    vol = blob(np.uint16)
    write_multipage_tiff(tmp_path / "confocal.tif", as_stack(vol))
    vf = io.load(tmp_path / "confocal.tif", spacing=(0.2, 0.2, 0.5))
    assert vf.format == "multipage-tif"
    assert_renders_like(vf, vol, (0.2, 0.2, 0.5))


@pytest.mark.parametrize("ext,dtype", [("png", np.uint8), ("png", np.uint16), ("tif", np.uint16), ("exr", np.float32)])
def test_numbered_series(tmp_path, ext, dtype):
    vol = blob(dtype)
    for k, plane in enumerate(as_stack(vol)):
        write_slice(tmp_path / f"z_{k:04d}.{ext}", plane)
    (tmp_path / "notes.txt").write_text("not a slice")
    for given in (f"z_%04d.{ext}", f"z_####.{ext}", f"z_*.{ext}", f"z_0003.{ext}"):
        vf = io.load(tmp_path / given)
        assert vf.format == f"stack-{ext}", given
        assert_renders_like(vf, vol, atol=1e-3 if dtype == np.float32 else 0)  # EXR half rounding
    assert_renders_like(io.load(tmp_path), vol, atol=1e-3 if dtype == np.float32 else 0)  # the folder


def test_stack_errors_name_the_slice(tmp_path):
    vol = blob(np.uint8)
    for k, plane in enumerate(vol[:3]):
        write_slice(tmp_path / f"s{k:02d}.png", plane)
    write_slice(tmp_path / "s03.png", vol[3, :-1])
    with pytest.raises(io.VolumeFileError,
                       match=r"s03\.png: slice is 20x15 pixels; the first slice .*s00\.png.* is 20x16"):
        io.load(tmp_path / "s%02d.png")
    with pytest.raises(io.VolumeFileError, match=r"q_%02d\.png: no files match"):
        io.load(tmp_path / "q_%02d.png")
    write_slice(tmp_path / "single.png", vol[0])
    with pytest.raises(io.VolumeFileError, match=r"single\.png: a single 2D image is not a volume"):
        io.load(tmp_path / "single.png")


@pytest.mark.parametrize("dtype,order", [("uint8", "little"), ("int16", "big"), ("uint16", "little"),
                                         ("float32", "little"), ("float64", "big")])
def test_raw_with_layout(tmp_path, dtype, order):
    vol = blob(np.float32) * 100 if dtype.startswith("float") else blob(np.uint8 if dtype == "uint8" else np.uint16)
    if dtype == "int16":
        vol = vol.astype(np.int32) - 30000  # -30000 .. 30000 fits int16
    arr = vol.astype(np.dtype(dtype).newbyteorder("<" if order == "little" else ">"))
    (tmp_path / "scan.raw").write_bytes(b"HDR!" * 4 + arr.tobytes())
    layout = io.RawLayout((NX, NY, NZ), dtype, order, offset=16)
    vf = io.load(tmp_path / "scan.raw", raw=layout, spacing=(0.5, 0.5, 1.0))
    assert_renders_like(vf, vol, (0.5, 0.5, 1.0))


def test_raw_size_mismatch_says_what_fits(tmp_path):
    (tmp_path / "scan.raw").write_bytes(np.zeros((NZ, NY, NX), np.uint16).tobytes())
    with pytest.raises(io.VolumeFileError, match=r"scan\.raw: holds 7680 bytes, but dims 20x16x12 of uint8 need 3840"
                                                 r".*--dtype uint16 or int16\?"):
        io.load(tmp_path / "scan.raw", raw=io.RawLayout((NX, NY, NZ), "uint8"))
    with pytest.raises(io.VolumeFileError, match=r"scan\.raw: raw bytes need their layout: --dims"):
        io.load(tmp_path / "scan.raw")
    with pytest.raises(ValueError, match=r"raw dtype 'int64' is not one of"):
        io.RawLayout((NX, NY, NZ), "int64")


def test_folder_of_steps_is_4d(tmp_path):
    import pyvista as pv

    steps = [np.roll(blob(np.uint16), 3 * t, axis=2) for t in range(3)]
    for t, s in enumerate(steps):
        g = pv.ImageData(dimensions=(NX, NY, NZ), spacing=(1, 1, 2))
        g.point_data["v"] = s.reshape(-1)
        g.save(tmp_path / f"step_{t}.vti")
    (tmp_path / "step_10.vti").write_bytes((tmp_path / "step_2.vti").read_bytes())  # natural order: 10 after 2
    vf = io.load(tmp_path)
    assert vf.n_steps == 4 and vf.format == "series of vti"
    assert vf.step_names[-1].endswith("step_10.vti")
    for t in range(3):
        np.testing.assert_array_equal(vf.step(t), steps[t])
    assert_renders_like(vf, steps[0], (1, 1, 2))
    g = pv.ImageData(dimensions=(NX, NY, NZ - 1))
    g.point_data["v"] = np.zeros(NX * NY * (NZ - 1), np.uint16)
    g.save(tmp_path / "step_11.vti")
    vf = io.load(tmp_path / "step_*.vti")
    with pytest.raises(io.VolumeFileError, match=r"step_11\.vti: shape \(11, 16, 20\) differs from step 0's"):
        vf.step(4)
