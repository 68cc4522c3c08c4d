"""The recording is standard OME-Zarr: zarr reads back exactly what was acknowledged."""
import json

import numpy as np
import zarr

from cube3_server.recorder import MANIFEST, Recorder


def test_recorded_steps_read_back_through_zarr(tmp_path):
    rng = np.random.default_rng()
    shape = (5, 6, 7)
    path = tmp_path / "s.ome.zarr"
    rec = Recorder.create(path, shape, np.uint16, (0.5, 1.0, 2.0), (1.0, 2.0, 3.0), (0.0, 1000.0))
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
    assert again.next_step() == 4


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
