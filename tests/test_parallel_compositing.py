"""Footprint direct send (cube3.parallel.compositing): blending only the rectangles that hold
anything equals combining the full partial images, bit for bit, in every mode."""
import numpy as np
import pytest

from cube3.parallel.compositing import clip_rows, combine, combine_regions, footprint, rect_size, strips

MODES = ["composite", "first_opaque", "xray", "depth_cue", "mip", "minip"]


def partials(rng, n, h, w, mode):
    """n partial images (and extrema for mip/minip), each zero outside a random rectangle
    (some empty), with ties between ranks' extrema."""
    imgs, exts = [], []
    for _ in range(n):
        img = np.zeros((h, w, 4), np.float32)
        ext = np.zeros((h, w, 4), np.float32)
        if rng.random() > 0.15:
            y0, x0 = rng.integers(0, h), rng.integers(0, w)
            y1, x1 = rng.integers(y0 + 1, h + 1), rng.integers(x0 + 1, w + 1)
            a = rng.random((y1 - y0, x1 - x0, 1)).astype(np.float32) * (0.3 if mode in ("xray", "depth_cue") else 1)
            img[y0:y1, x0:x1] = np.concatenate([rng.random((y1 - y0, x1 - x0, 3)).astype(np.float32) * a, a], axis=2)
            hit = rng.random((y1 - y0, x1 - x0)) > 0.2
            ext[y0:y1, x0:x1, 0] = np.where(hit, rng.integers(0, 5, hit.shape) / 4.0, 0)  # few values: ties
            ext[y0:y1, x0:x1, 3] = hit
        imgs.append(img)
        exts.append(ext)
    return imgs, exts


def test_footprint_and_clipping():
    img = np.zeros((6, 7, 4), np.float32)
    assert footprint(img) == (0, 0, 0, 0) and rect_size(footprint(img)) == 0
    img[2, 3, 1] = 0.5
    img[4, 1, 3] = 0.25
    assert footprint(img) == (2, 5, 1, 4)
    assert clip_rows((2, 5, 1, 4), 3, 6) == (0, 2, 1, 4)
    assert clip_rows((2, 5, 1, 4), 5, 6) == (0, 0, 0, 0)
    assert strips(10, 3) == [(0, 3), (3, 7), (7, 10)]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_strips_of_footprints_equal_combining_full_images(mode, n):
    rng = np.random.default_rng()
    h, w = int(rng.integers(5, 40)), int(rng.integers(5, 40))
    imgs, exts = partials(rng, n, h, w, mode)
    extremal = mode in ("mip", "minip")
    order = list(rng.permutation(n))
    want = combine([imgs[r] for r in order], mode, [exts[r] for r in order] if extremal else None)
    payloads = [np.concatenate([i, e], axis=2) if extremal else i for i, e in zip(imgs, exts, strict=True)]
    rects = [footprint(p) for p in payloads]
    got = np.zeros_like(want)
    for r0, r1 in strips(h, max(1, n - 1)):  # strip owners need not equal the ranks
        pieces = []
        for r in order:
            q = clip_rows(rects[r], r0, r1)
            if rect_size(q):
                y0, y1, x0, x1 = q
                pieces.append((q, payloads[r][r0 + y0:r0 + y1, x0:x1]))
        got[r0:r1] = combine_regions((r1 - r0, w), pieces, mode, 4)
    np.testing.assert_array_equal(got, want)
