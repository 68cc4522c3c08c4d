"""The simulated scanner's series: the heart's shell-only fast path equals the whole grid."""
import numpy as np
import pytest

from cube3_client.simulate import Heart, series


@pytest.mark.parametrize("n", [4, 9, 33, 64, 130])
def test_heart_equals_the_whole_grid_formula(n):
    r = np.random.default_rng()
    h = Heart(n, period=int(r.integers(2, 41)))
    for t in sorted(set(r.integers(0, 200, 12).tolist()) | {0, h.period // 4, h.period // 2}):
        fast, ref = h(t), h.reference(t)
        assert fast.dtype == np.uint16 and fast.shape == (n, n, n)
        assert np.array_equal(fast, ref), f"n = {n}, t = {t}"
    assert h(h.period // 4).max() > 0


def test_series_kinds():
    for kind in ("heart", "blobs", "crack"):
        v = series(kind, 16)(3)
        assert v.shape == (16, 16, 16) and v.dtype == np.uint16
    with pytest.raises(ValueError, match="simulate"):
        series("nope", 16)
