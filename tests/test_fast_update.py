"""4D updates in the fast engine: only the dirty bricks of its min-max grid are rebuilt,
and the image after a partial update equals the image of a fresh full load."""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction

BRICK = 8  # cells per brick side (fast/brick_grid.hpp)


def case(rng, shape=(40, 34, 30)):
    data = np.zeros(shape, np.uint16)
    data[5:30, 6:28, 4:25] = (rng.random((25, 22, 21)) * 65535).astype(np.uint16)
    return data


def render(dev, vol, mode="composite"):
    tf = TransferFunction(color=[(0, 0, 0, 0), (1, 1, 0.8, 0.5)], opacity=[(0, 0), (0.3, 0), (1, 0.4)],
                          range=(0, 65535))
    cam = Camera.framing(vol.bounds, azimuth=33, elevation=21)
    return dev.render(vol, cam, 32, 30, mode=mode, transfer_function=tf, shading=mode == "composite")


def bricks_for(n):
    return -(-(n - 1) // BRICK)


@pytest.mark.parametrize("mode", ["composite", "mip", "minip", "xray"])
def test_slab_update_rebuilds_only_dirty_bricks(mode):
    rng = np.random.default_rng()
    a = case(rng)
    nz, ny, nx = a.shape
    dev = Device(engine="fast")
    vol = dev.load_volume(a, scalar_range=(0, 65535))
    render(dev, vol, mode)
    total = dev.stats()["bricks"]
    assert total == bricks_for(nx) * bricks_for(ny) * bricks_for(nz)
    b = a.copy()
    z0 = int(rng.integers(0, nz - 16))
    b[z0:z0 + 16] = (rng.random((16, ny, nx)) * 65535).astype(np.uint16)  # the new slab has no empty space
    vol.write_slab(z0, b[z0:z0 + 16])
    vol.commit()
    img = render(dev, vol, mode)
    rebuilt = dev.stats()["bricks_rebuilt"]
    # Voxel z lies in bricks (z - 1) // 8 .. z // 8, and the differences of bricks (z - 2) // 8 ..
    # (z + 1) // 8 read it (BrickGrid::d1, d2): a 16-slab touches at most 4 brick layers.
    layers = min(bricks_for(nz), (z0 + 16) // BRICK + 1) - max(0, (z0 - 2) // BRICK)
    assert rebuilt == layers * bricks_for(nx) * bricks_for(ny) < total
    fresh = Device(engine="fast")
    np.testing.assert_array_equal(img, render(fresh, fresh.load_volume(b, scalar_range=(0, 65535)), mode))


def test_brick_updates_and_skipped_versions_equal_full_reload():
    rng = np.random.default_rng()
    a = case(rng)
    dev = Device(engine="fast")
    vol = dev.load_volume(a, scalar_range=(0, 65535))
    render(dev, vol)
    b = a.copy()
    for _ in range(3):  # several bricks in one commit
        z, y, x = (int(rng.integers(0, s - 5)) for s in a.shape)
        blk = (rng.random((5, 5, 5)) * 65535).astype(np.uint16)
        b[z:z + 5, y:y + 5, x:x + 5] = blk
        vol.write_brick((x, y, z), blk)
    vol.commit()
    fresh = Device(engine="fast")
    want = render(fresh, fresh.load_volume(b, scalar_range=(0, 65535)))
    np.testing.assert_array_equal(render(dev, vol), want)
    assert 0 < dev.stats()["bricks_rebuilt"] < dev.stats()["bricks"]
    # Two commits between renders: the engine saw neither parent, so it rebuilds everything.
    b[0:4] = 65535
    vol.write_slab(0, b[0:4])
    vol.commit()
    b[-4:] = 1000
    vol.write_slab(b.shape[0] - 4, b[-4:])
    vol.commit()
    fresh = Device(engine="fast")
    np.testing.assert_array_equal(render(dev, vol), render(fresh, fresh.load_volume(b, scalar_range=(0, 65535))))
    assert dev.stats()["bricks_rebuilt"] == dev.stats()["bricks"]


def test_two_volumes_on_one_device_keep_their_own_bricks():
    rng = np.random.default_rng()
    a, b = case(rng), case(rng)
    b[:] = b[::-1]
    dev = Device(engine="fast")
    va = dev.load_volume(a, scalar_range=(0, 65535))
    vb = dev.load_volume(b, scalar_range=(0, 65535))
    ia, ib = render(dev, va), render(dev, vb)
    assert not np.array_equal(ia, ib)
    np.testing.assert_array_equal(render(dev, va), ia)
    one = Device(engine="fast")
    np.testing.assert_array_equal(render(one, one.load_volume(b, scalar_range=(0, 65535))), ib)
