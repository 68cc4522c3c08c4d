"""Label volumes (colour segmentation): pyvista's bundled frog_tissues.vti and a generated one.
Each label shows its own colour; the border of two non-adjacent labels shows neither the labels
in between (tri-linear interpolation passes through them) nor a crash."""
import numpy as np
import pytest

import cube3
from cube3 import io, presets


def render_labels(data, spacing=(1, 1, 1), size=(64, 48), **cam):
    vals = io.label_values(data)
    tf = presets.label_transfer_function(vals, spacing=spacing)
    dev = cube3.Device()
    vol = dev.load_volume(data, spacing=spacing)
    camera = cube3.Camera.framing(vol.bounds, **cam)
    return dev.render(vol, camera, size[0], size[1], mode="composite", transfer_function=tf, shading=False)


def test_generated_labels_show_only_their_own_colours():
    data = np.zeros((24, 24, 40), np.uint8)
    data[6:18, 6:18, 4:16] = 1   # label 1
    data[6:18, 6:18, 24:36] = 3  # label 3: its border with 0 passes through 1 and 2
    img = render_labels(data, size=(80, 48), parallel=True)
    seen = img[..., 3] > 0.05
    assert seen.sum() > 200, "labels are not visible"
    rgb = img[seen][:, :3] / img[seen][:, 3:]
    c1, c3 = (np.array(presets.label_colour(v)[:3]) for v in (1, 3))

    def cos(c):
        return (rgb @ c) / (np.linalg.norm(rgb, axis=1) * np.linalg.norm(c) + 1e-12)

    nearest = np.maximum(cos(c1), cos(c3))
    assert nearest.min() > 0.995, f"a pixel shows a colour of neither label (cos {nearest.min():.4f})"
    left, right = img[:, :40], img[:, 40:]
    assert (left[..., 3] > 0.5).sum() > 50 and (right[..., 3] > 0.5).sum() > 50


def test_frog_tissues_bundled_with_pyvista():
    from pyvista import examples

    vf = io.load(examples.frogtissuesfile)
    assert vf.labels, "frog_tissues.vti is recognised as a label volume"
    vals = io.label_values(vf.data)
    assert vals[0] == 0 and 10 < len(vals) <= 64
    img = render_labels(vf.data, vf.spacing, size=(48, 32), elevation=50)
    assert (img[..., 3] > 0.3).mean() > 0.05, "the frog is not visible"
    hues = {tuple(np.round(c / c.max(), 1)) for c in img[img[..., 3] > 0.5][:, :3] if c.max() > 0}
    assert len(hues) >= 3, "several tissues show in several colours"


def test_label_colour_file_and_errors(tmp_path):
    (tmp_path / "c.txt").write_text("# value r g b\n1 255 0 0\n3 0 0 1 0.5\n")
    colours = presets.read_label_colours(tmp_path / "c.txt")
    assert colours == {1: (1.0, 0.0, 0.0), 3: (0.0, 0.0, 1.0, 0.5)}
    assert presets.label_colour(1, colours) == (1.0, 0.0, 0.0, 1.0)
    (tmp_path / "bad.txt").write_text("1 2\n")
    with pytest.raises(ValueError, match=r"bad\.txt: label colour row"):
        presets.read_label_colours(tmp_path / "bad.txt")
    with pytest.raises(ValueError, match="needs a label volume"):
        presets.labels(np.random.default_rng().random((4, 4, 4)).astype(np.float32))
