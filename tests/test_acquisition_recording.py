"""The recording is standard OME-Zarr: zarr reads back exactly what was acknowledged."""
import json

import numpy as np
import pytest
import zarr

from cube3_server.recorder import MANIFEST, Recorder, choose_compression


def scanner_like(rng, shape, dtype):
    """An object in empty background (as a scanner's volume): random values inside a ball."""
    z, y, x = np.indices(shape)
    c = [rng.uniform(0.3, 0.7) * n for n in shape]
    inside = ((z - c[0]) / shape[0]) ** 2 + ((y - c[1]) / shape[1]) ** 2 + ((x - c[2]) / shape[2]) ** 2 < 0.05
    hi = np.iinfo(dtype).max if np.issubdtype(dtype, np.integer) else 1.0
    vals = rng.uniform(0, hi, shape)
    return np.where(inside, vals, 0).astype(dtype)


@pytest.mark.parametrize("compression", ["none", "lz4", "lz4-noshuffle"])
def test_recorded_steps_read_back_through_zarr(tmp_path, compression):
    rng = np.random.default_rng()
    shape = (5, 6, 7)
    path = tmp_path / "s.ome.zarr"
    rec = Recorder.create(path, shape, np.uint16, (0.5, 1.0, 2.0), (1.0, 2.0, 3.0), (0.0, 1000.0), compression)
    assert rec.compression == compression
    steps = {0: rng.integers(0, 65535, shape, dtype=np.uint16), 3: rng.integers(0, 65535, shape, dtype=np.uint16)}
    for s, d in steps.items():
        rec.write(s, d)
    g = zarr.open_group(str(path), mode="r")
    arr = g["0"]
    assert arr.shape == (4, 1) + shape and arr.dtype == np.uint16
    for s, d in steps.items():
        assert np.array_equal(arr[s, 0], d)
    assert not np.any(arr[1, 0])  # never written: zarr's fill value
    ome = g.attrs["ome"]
    ms = ome["multiscales"][0]
    assert [a["name"] for a in ms["axes"]] == ["t", "c", "z", "y", "x"]
    assert ms["datasets"][0]["coordinateTransformations"][0]["scale"] == [1.0, 1.0, 2.0, 1.0, 0.5]
    assert json.loads((path / MANIFEST).read_text())["steps"] == [0, 3]
    again = Recorder.open(path)
    assert again.steps() == [0, 3] and np.array_equal(again.read(3), steps[3])
    assert again.next_step() == 4 and again.compression == compression
    again.write(4, steps[0])  # a reopened recording goes on with its own codec
    assert np.array_equal(zarr.open_group(str(path), mode="r")["0"][4, 0], steps[0])


@pytest.mark.parametrize("compression", ["lz4", "lz4-noshuffle"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
def test_compressed_steps_are_exact_and_smaller(tmp_path, dtype, compression):
    """Blosc LZ4 chunks, written by hand, are what zarr's Blosc codec reads back, bit for bit;
    a volume with background is stored in a fraction of its bytes."""
    rng = np.random.default_rng()
    shape = (24, 20, 28)
    rec = Recorder.create(tmp_path / "z.ome.zarr", shape, dtype, (1, 1, 1), (0, 0, 0), (0, 1), compression)
    steps = [scanner_like(rng, shape, dtype) for _ in range(3)]
    for s, d in enumerate(steps):
        rec.write(s, d)
    arr = zarr.open_group(str(tmp_path / "z.ome.zarr"), mode="r")["0"]
    for s, d in enumerate(steps):
        assert np.array_equal(arr[s, 0], d)
        assert rec._chunk_path(s).stat().st_size < d.nbytes / 2


def test_auto_compression_follows_the_first_step():
    rng = np.random.default_rng()
    shape = (64, 48, 40)
    # Exact zeros around the object: no shuffle needed.
    assert choose_compression("auto", scanner_like(rng, shape, np.uint16)) == "lz4-noshuffle"
    # 10-bit noise in uint16 everywhere: the shuffle (the high bytes) shrinks it only ~1.2x: raw.
    ten_bit = rng.integers(0, 1024, shape, dtype=np.uint16)
    assert choose_compression("auto", ten_bit) == "none"
    # The same noise on 80 % zeros: ~2.2x without the shuffle, ~1.9x with it.
    sparse = np.where(rng.random(shape) < 0.8, 0, ten_bit).astype(np.uint16)
    assert choose_compression("auto", sparse) == "lz4-noshuffle"
    assert choose_compression("auto", rng.integers(0, 65535, shape, dtype=np.uint16)) == "none"  # noise
    assert choose_compression("auto", np.zeros((0, 4, 4), np.uint8)) == "none"
    assert choose_compression("none", np.zeros(shape, np.uint16)) == "none"
    assert choose_compression("lz4", rng.integers(0, 65535, shape, dtype=np.uint16)) == "lz4"
    with pytest.raises(ValueError, match="zstd"):
        choose_compression("zstd", np.zeros(shape, np.uint16))


def test_a_step_cut_short_is_not_in_the_recording(tmp_path):
    """A chunk left as .partial by a crash is ignored: the manifest lists whole steps only."""
    shape = (2, 3, 4)
    path = tmp_path / "c.ome.zarr"
    rec = Recorder.create(path, shape, np.uint8, (1, 1, 1), (0, 0, 0), (0, 255))
    rec.write(0, np.full(shape, 7, np.uint8))
    part = rec._chunk_path(1).with_name("0.partial")
    part.parent.mkdir(parents=True)
    part.write_bytes(b"\x01\x02")
    again = Recorder.open(path)
    assert again.steps() == [0] and again.next_step() == 1
    again.write(1, np.full(shape, 9, np.uint8))
    assert np.array_equal(zarr.open_group(str(path), mode="r")["0"][1, 0], np.full(shape, 9, np.uint8))
