"""Transfer-function presets, the colour bar, and pictures out (PNG/EXR/TIFF frames, numbered
sequences, MP4 and GIF movies) read back with OIIO and imageio/ffmpeg."""
import numpy as np
import pytest

import cube3
from cube3 import image_io, presets


def ct_phantom():
    """A CT-like phantom in HU: air -1000, a soft-tissue cylinder 40 HU, a bone core 1200 HU."""
    z, y, x = np.mgrid[:32, :32, :32].astype(np.float32)
    r = np.hypot(x - 15.5, y - 15.5)
    hu = np.full((32, 32, 32), -1000, np.float32)
    hu[r < 12] = 40
    hu[(r < 4) & (z > 4) & (z < 27)] = 1200
    return hu


@pytest.mark.parametrize("name", sorted(presets.PRESETS))
def test_every_preset_renders(name):
    data = ct_phantom()
    if name == "labels":
        data = np.digitize(data, [-500, 500]).astype(np.uint8)  # 0 air, 1 tissue, 2 bone
    tf, mode, shading = presets.get(name).apply(data)
    dev = cube3.Device()
    vol = dev.load_volume(data)
    img = dev.render(vol, cube3.Camera.framing(vol.bounds, azimuth=30, elevation=20), 48, 48,
                     mode=mode, transfer_function=tf, shading=shading)
    assert img[..., 3].max() > 0.3, f"{name}: blank"
    assert img[0, 0, 3] < 0.01, f"{name}: the corner (outside the data) is not empty"


def test_ct_bone_hides_soft_tissue_and_ct_skin_shows_it():
    bone, _, _ = presets.get("ct-bone").apply(None)
    skin, _, _ = presets.get("ct-skin").apply(None)

    def u(tf, hu):
        return (hu - tf.range[0]) / (tf.range[1] - tf.range[0])

    assert bone.eval(u(bone, -1000))[1] == 0 and bone.eval(u(bone, 40))[1] < 0.1 and bone.eval(u(bone, 1200))[1] > 0.7
    assert skin.eval(u(skin, -1000))[1] == 0 and skin.eval(u(skin, 40))[1] > 0.5


def test_mr_and_mip_presets_follow_the_data_scale():
    rng = np.random.default_rng()
    data = (rng.random((16, 16, 16)) * 3000).astype(np.float32)
    tf, mode, _ = presets.get("mr-brain").apply(data)
    assert mode == "composite" and 0 <= tf.range[0] < 100 and 2900 < tf.range[1] <= 3000
    tf, mode, shading = presets.get("mip-grey").apply(data)
    # windowed by percentiles as mr-brain is (issue 15: a T1 MIP over the full range was nearly white)
    assert mode == "mip" and not shading and tf.range == presets.robust_range(data)
    with pytest.raises(ValueError, match="preset 'nope' is not one of"):
        presets.get("nope")


def test_colorbar_adds_an_opaque_ramp_and_labels():
    frame = np.zeros((120, 160, 4), np.float32)
    tf = cube3.TransferFunction(color=[(0, 0, 0, 1), (1, 1, 0, 0)], opacity=[(0, 1), (1, 1)], range=(0, 10))
    out = presets.colorbar(frame, tf, (0, 10), title="HU")
    assert out.shape == frame.shape and frame.max() == 0
    bar = out[:, :, 3] == 1
    cols = np.nonzero(bar.sum(axis=0) > 50)[0]  # the bar's columns (text is a few rows)
    assert cols.size >= 5
    x = int(cols[0]) + 1
    column = out[bar[:, x], x]
    assert column[0, 0] > 0.9 and column[-1, 2] > 0.9  # top red (hi), bottom blue (lo)
    text = out[..., :3].min(axis=2) > 0.5
    assert text[:, int(cols[-1]) + 1:].sum() > 20, "value labels are drawn"
    lab = presets.colorbar(frame, presets.label_transfer_function([0, 1, 2]), (0, 2), label_values=[0, 1, 2])
    assert (lab[..., 3] == 1).sum() > 50


def frame_gradient(h=48, w=64, t=0.0):
    y, x = np.mgrid[:h, :w].astype(np.float32)
    f = np.zeros((h, w, 4), np.float32)
    f[..., 0] = x / (w - 1)
    f[..., 1] = y / (h - 1)
    f[..., 2] = t
    f[..., 3] = 1.0
    return f


@pytest.mark.parametrize("ext,tol", [("png", 1 / 255), ("tif", 1 / 255), ("exr", 0.0)])
def test_frames_round_trip(tmp_path, ext, tol):
    f = frame_gradient()
    f[:10, :10] *= 0.5  # premultiplied, half transparent
    image_io.write_image(tmp_path / f"f.{ext}", f)
    back = image_io.read_image(tmp_path / f"f.{ext}")
    np.testing.assert_allclose(back, f, atol=tol + 1e-6)


def test_numbered_sequence(tmp_path):
    frames = [frame_gradient(t=k / 4) for k in range(4)]
    paths = image_io.write_sequence(tmp_path / "seq" / "f_####.png", frames)
    assert [p.rsplit("/", 1)[1] for p in paths] == ["f_0000.png", "f_0001.png", "f_0002.png", "f_0003.png"]
    assert image_io.sequence_path("a_%03d.exr", 7) == "a_007.exr"
    np.testing.assert_allclose(image_io.read_image(paths[3])[..., 2], 0.75, atol=1 / 255)


@pytest.mark.parametrize("ext", ["mp4", "gif"])
def test_movies(tmp_path, ext):
    frames = [frame_gradient(t=k / 9) for k in range(10)]
    n = image_io.write_movie(tmp_path / f"m.{ext}", frames, fps=10)
    assert n == 10
    back = image_io.read_movie(tmp_path / f"m.{ext}")
    assert len(back) == 10 and back[0].shape == (48, 64, 3)
    # blue grows frame by frame (lossy: H.264 / GIF palette), red grows along x
    blues = [float(b[..., 2].mean()) for b in back]
    assert blues[-1] - blues[0] > 150 and np.all(np.diff(blues) > -10)
    assert back[5][24, 60, 0] > 200 and back[5][24, 2, 0] < 40
    with pytest.raises(ValueError, match=r"frame 1 is 32x48; the movie is 64x48"):
        image_io.write_movie(tmp_path / f"bad.{ext}", [frames[0], frames[1][:, :32]])


def test_background_and_colour_names():
    f = np.zeros((2, 2, 4), np.float32)
    f[0, 0] = (0.5, 0, 0, 0.5)
    out = image_io.over_background(f, image_io.parse_color("#ffffff"))
    np.testing.assert_allclose(out[0, 0], (1.0, 0.5, 0.5, 1.0))
    np.testing.assert_allclose(out[1, 1], (1, 1, 1, 1))
    assert image_io.parse_color("26,26,51") == pytest.approx((26 / 255, 26 / 255, 0.2))
    with pytest.raises(ValueError, match="colour 'nope'"):
        image_io.parse_color("nope")


def test_transfer_function_from_vtk_points_and_objects():
    """Points in data units, as VTK writes them (lists or the VTK function objects), carry over:
    the same samples as VTK's own evaluation, over the same range."""
    import vtk

    from cube3 import TransferFunction

    color = [(-1000.0, 0.0, 0.0, 0.0), (200.0, 0.9, 0.5, 0.3), (1500.0, 1.0, 1.0, 0.9)]
    opacity = [(-1000.0, 0.0), (100.0, 0.05), (1500.0, 0.8)]
    ctf, otf = vtk.vtkColorTransferFunction(), vtk.vtkPiecewiseFunction()
    for x, r, g, b in color:
        ctf.AddRGBPoint(x, r, g, b)
    for x, a in opacity:
        otf.AddPoint(x, a)
    for tf in (TransferFunction.from_vtk(color, opacity), TransferFunction.from_vtk(ctf, otf)):
        assert tf.range == (-1000.0, 1500.0)
        rng = np.random.default_rng()
        values = rng.uniform(-1000, 1500, 64)
        rgb, a = tf.eval((values - tf.range[0]) / (tf.range[1] - tf.range[0]))
        assert np.allclose(rgb, [ctf.GetColor(v) for v in values], atol=1e-6)
        assert np.allclose(a, [otf.GetValue(v) for v in values], atol=1e-6)
    with pytest.raises(ValueError, match="span no range"):
        TransferFunction.from_vtk([(5, 0, 0, 0)], [(5, 1)])
    with pytest.raises(TypeError, match="in data units or a VTK function"):
        TransferFunction.from_vtk(3, opacity)


def test_mip_grey_leaves_no_opaque_box_and_keeps_the_grey():
    """Over black the mip-grey picture is the opaque grey ramp's; its alpha follows the brightness,
    so over a transparent background (PNG) the dark voxels of the box do not show."""
    import cube3
    from cube3 import presets

    rng = np.random.default_rng()
    z, y, x = np.mgrid[:32, :32, :32] / 31 - 0.5
    data = (np.exp(-(x * x + y * y + z * z) / 0.02) * 50000 + rng.integers(0, 500, (32, 32, 32))).astype(np.uint16)
    dev = cube3.Device(threads=1)
    vol = dev.load_volume(data)
    cam = cube3.Camera.framing(vol.bounds, azimuth=float(rng.uniform(0, 360)), elevation=20)
    tf = presets.get("mip-grey").build(data)
    img = dev.render(vol, cam, 48, 48, mode="mip", transfer_function=tf)
    grey = cube3.TransferFunction.grey_ramp(range=tf.range)
    opaque = dev.render(vol, cam, 48, 48, mode="mip", transfer_function=grey)
    np.testing.assert_allclose(img[..., :3], opaque[..., :3], atol=2e-3)  # the same grey over black
    inside = opaque[..., 3] > 0.5  # the volume's projected box
    dark = inside & (img[..., 0] < 0.05)
    assert dark.mean() > 0.1 and img[..., 3][dark].max() < 0.05, "the box's dark voxels are opaque"


def test_a_mip_is_windowed_by_percentiles_unless_a_range_is_given():
    """A T1-like head with a few very bright voxels (vessels): over the full range the MIP is a dim
    grey; windowed by percentiles it spans the grey levels, and the background stays clear."""
    import cube3

    rng = np.random.default_rng()
    z, y, x = np.mgrid[:40, :40, :40] / 39.0 - 0.5
    head = (x ** 2 + y ** 2 + z ** 2 < 0.2) * (400 + 300 * (x + 0.5)) + rng.random((40, 40, 40)) * 20
    head[rng.integers(0, 40, 30), rng.integers(0, 40, 30), rng.integers(0, 40, 30)] = 20000.0  # outliers
    data = head.astype(np.float32)
    dev = cube3.Device()
    vol = dev.load_volume(data)
    cam = cube3.Camera.framing(vol.bounds)
    tf, mode, _ = presets.get("mip-grey").apply(data)
    img = dev.render(vol, cam, 64, 64, mode=mode, transfer_function=tf)
    full = dev.render(vol, cam, 64, 64, mode=mode, transfer_function=presets.with_range(tf, vol.scalar_range))
    inside = img[..., 3] > 0.05
    assert img[0, 0, 3] == 0.0, "the background (the data's minimum) is clear"
    assert np.ptp(img[..., 0][inside]) > 0.5, "the window spans the head's grey levels"
    assert np.median(full[..., 0][inside]) < 0.1 < np.median(img[..., 0][inside])
