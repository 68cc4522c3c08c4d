"""Volume.take_buffer / commit_buffer (a whole step shown without the copy into the back
buffer) against the reference: write() + commit() of the same data, on fresh random steps,
mixed with slab writes, with renders holding earlier states."""
import numpy as np
import pytest

import cube3

SHAPE = (12, 9, 10)
SIDE = 24


def rng_steps(seed, n, dtype=np.uint16):
    r = np.random.default_rng(seed)
    hi = 1.0 if dtype == np.float32 else np.iinfo(dtype).max
    return [(r.random(SHAPE) * hi).astype(dtype) for _ in range(n)]


def render(dev, vol):
    return dev.render(vol, cube3.Camera.framing(vol.bounds, azimuth=20, elevation=10), SIDE, SIDE, mode="mip",
                      transfer_function=cube3.TransferFunction.grey_ramp(range=(0, 65535)))


def address(a: np.ndarray) -> int:
    return a.__array_interface__["data"][0]


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_commit_buffer_equals_write_and_commit(dtype):
    steps = rng_steps(1, 6, dtype)
    dev = cube3.Device(threads=1)
    fast = dev.load_volume(np.zeros(SHAPE, dtype), scalar_range=(0, 1))
    ref = dev.load_volume(np.zeros(SHAPE, dtype), scalar_range=(0, 1))
    r = np.random.default_rng(2)
    for k, data in enumerate(steps):
        if k % 3 == 2:  # a slab written the usual way in between
            z0 = int(r.integers(0, SHAPE[0] - 2))
            slab = steps[(k + 1) % len(steps)][z0:z0 + 2]
            for v in (fast, ref):
                v.write_slab(z0, slab)
                v.commit()
            assert np.array_equal(fast.to_numpy(), ref.to_numpy())
        buf = fast.take_buffer()
        assert buf.shape == SHAPE and buf.dtype == dtype and buf.flags.writeable
        assert address(buf) % 4096 == 0  # the recorder writes it with O_DIRECT
        buf[...] = data
        version = fast.version
        fast.commit_buffer(buf)
        assert fast.version == version + 1
        ref.write(data)
        ref.commit()
        assert np.array_equal(fast.to_numpy(), data)
        assert np.array_equal(fast.to_numpy(), ref.to_numpy())
        del buf


def test_renders_show_the_committed_buffer():
    steps = rng_steps(3, 4)
    dev = cube3.Device(threads=1)
    vol = dev.load_volume(steps[0], scalar_range=(0, 65535))
    for data in steps[1:]:
        buf = vol.take_buffer()
        buf[...] = data
        vol.commit_buffer(buf)
        del buf
        fresh = dev.load_volume(data, scalar_range=(0, 65535))
        assert np.array_equal(render(dev, vol), render(dev, fresh))


def test_buffers_are_reused_only_when_nothing_holds_them():
    a, b, c = rng_steps(4, 3)
    vol = cube3.Device(threads=1).load_volume(a, scalar_range=(0, 65535))
    first = vol.take_buffer()  # no spare yet: fresh memory
    first[...] = b
    first_at = address(first)
    vol.commit_buffer(first)
    second = vol.take_buffer()
    second[...] = c
    vol.commit_buffer(second)  # first's memory is now the spare, but the array `first` still holds it
    third = vol.take_buffer()
    assert address(third) != first_at
    assert np.array_equal(first, b)  # never written behind the holder's back
    del first, third
    second_at = address(second)
    vol.commit_buffer(vol.take_buffer())  # first's memory again (contents do not matter here); second's is the spare
    del second
    again = vol.take_buffer()  # second's memory: unheld now
    assert address(again) == second_at


def test_commit_buffer_refuses_other_arrays():
    vol = cube3.Device(threads=1).load_volume(np.zeros(SHAPE, np.uint16), scalar_range=(0, 1))
    other = cube3.Device(threads=1).load_volume(np.zeros((4, 4, 4), np.uint16), scalar_range=(0, 1))
    with pytest.raises(TypeError, match="take_buffer"):
        vol.commit_buffer(np.zeros(SHAPE, np.uint16))
    buf = vol.take_buffer()
    with pytest.raises(TypeError, match="take_buffer"):
        vol.commit_buffer(buf[1:])
    with pytest.raises(TypeError, match="take_buffer"):
        vol.commit_buffer(buf.copy())
    with pytest.raises(ValueError, match="shape and dtype"):
        other.commit_buffer(buf)
    vol.commit_buffer(buf)  # still usable
    assert vol.to_numpy().shape == SHAPE
