"""Bricking for sort-last rendering: bricks tile the volume, each sample has one owner, ghosts
cover the stencils, and the k-d visibility order is front to back along every ray."""
import numpy as np
import pytest

from cube3 import Camera
from cube3.parallel import decompose


@pytest.mark.parametrize("nranks", [1, 2, 3, 4, 5, 7, 8])
def test_every_sample_has_exactly_one_owner(nranks):
    rng = np.random.default_rng()
    shape = tuple(int(v) for v in rng.integers(8, 30, size=3))
    origin = rng.uniform(-5, 5, 3)
    spacing = rng.uniform(0.5, 2, 3)
    tree = decompose(shape, nranks, origin, spacing)
    assert len(tree.bricks) == nranks
    hi = origin + spacing * (np.array(shape[::-1]) - 1)
    pts = origin + rng.random((5000, 3)) * (hi - origin)
    # include points exactly on brick faces and on the volume's far faces
    faces = origin + spacing * np.array([[b.lo[0], b.lo[1], b.lo[2]] for b in tree.bricks])
    pts = np.vstack([pts, faces, hi[None, :], origin[None, :]])
    owners = np.zeros(len(pts), dtype=int)
    for b in tree.bricks:
        lo_w, hi_w = b.world_region(origin, spacing)
        owners += np.all((pts >= lo_w) & (pts < hi_w), axis=1)
    assert np.all(owners == 1)


@pytest.mark.parametrize("nranks", [2, 4, 6])
def test_ghosts_cover_the_trilinear_and_gradient_stencils(nranks):
    shape = (20, 17, 23)
    tree = decompose(shape, nranks)
    n = np.array(shape[::-1])
    for b in tree.bricks:
        for a in range(3):
            need_lo = max(0, b.lo[a] - 1)          # gradient at g - 1
            need_hi = min(n[a], b.hi[a] + 2)       # tri-linear at g + 1 needs floor(g + 1) + 1
            assert b.data_lo[a] <= need_lo and b.data_hi[a] >= need_hi


def test_bad_rank_counts():
    with pytest.raises(ValueError, match="nranks"):
        decompose((8, 8, 8), 0)
    with pytest.raises(ValueError, match="too small"):
        decompose((1, 1, 2), 3)


@pytest.mark.parametrize("parallel", [True, False])
def test_visibility_order_is_front_to_back_along_rays(parallel):
    """For random rays, the bricks a ray enters appear in the order at increasing depth."""
    from cube3.reference import box_interval, pixel_rays

    rng = np.random.default_rng()
    shape = (16, 20, 24)
    tree = decompose(shape, 6)
    bounds = (0, 23, 0, 19, 0, 15)
    for _ in range(5):
        cam = Camera.framing(bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-80, 80)),
                             parallel=parallel)
        order = tree.front_to_back(cam)
        pos = {r: i for i, r in enumerate(order)}
        o, d = pixel_rays(cam, 24, 20)
        o, d = o.reshape(-1, 3), d.reshape(-1, 3)
        entries = []
        for b in tree.bricks:
            lo = np.array(b.lo, float)
            hi = np.minimum(np.array(b.hi, float), np.array(shape[::-1]) - 1)
            t0, t1 = box_interval(o, d, lo, hi)
            entries.append(np.where(t1 > t0 + 1e-9, (t0 + t1) / 2, np.nan))
        entries = np.array(entries)  # (bricks, rays): midpoint depth where crossed
        for ray in range(entries.shape[1]):
            crossed = [r for r in range(len(tree.bricks)) if not np.isnan(entries[r, ray])]
            by_depth = sorted(crossed, key=lambda r: entries[r, ray])
            assert sorted(crossed, key=pos.get) == by_depth
