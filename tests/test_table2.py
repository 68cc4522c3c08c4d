"""Cube-3 Table 2 (Fast-Bus performance, m = 16) reproduced from counted transfers.

The counts come from the view unit's PRP beam lists and per-beam bus channel maps
(cube3._core.units.count_parallel_frame), not from the paper's formula n^2 f m. The paper
rounds its figures loosely (n^2 f m gives 7.9, 31.5, 62.9 and 125.8 MHz for its 8, 33,
66 and 125): we require agreement within 5 %.
"""
import numpy as np
import pytest

from cube3._core import units

PAPER = [(128, 30, 8.0), (256, 30, 33.0), (512, 15, 66.0), (512, 30, 125.0)]
_COUNTS = {}


def counted(n, direction=(0.0, 0.0, 1.0)):
    key = (n, direction)
    if key not in _COUNTS:
        _COUNTS[key] = units.count_parallel_frame(n, n, n, direction, 16)
    return _COUNTS[key]


@pytest.mark.parametrize("n,f,paper_mhz", PAPER)
def test_table2_bus_clock_from_counted_transfers(n, f, paper_mhz):
    c = counted(n)
    assert c["beams"] == n * n and c["voxels"] == n ** 3  # one beam per PRP slice, n PRPs
    mhz = c["time_slices"] * f / 1e6
    assert abs(mhz - paper_mhz) <= 0.05 * paper_mhz, f"{n}^3 at {f} Hz: counted {mhz:.1f} MHz, paper {paper_mhz}"


def test_oblique_views_need_the_same_bus_clock():
    # The PRPs of any parallel view partition the volume's beams, so the bus load is the
    # same: n^2 beam transfers of m time slices each.
    rng = np.random.default_rng()
    d = rng.normal(size=3)
    d[2] = np.abs(d).max() + 0.1  # keep z the major axis
    n = 64
    c = units.count_parallel_frame(n, n, n, tuple(d), 16)
    assert c["beams"] == n * n, d
    assert c["time_slices"] == n * n * 16, d
    assert c["prps"] >= n


def test_bench_table2_prints_the_table(tmp_path, capsys):
    from cube3_bench import table2

    assert table2.main(["--max-n", "128", "--out", str(tmp_path / "t2.json")]) == 0
    text = capsys.readouterr().out
    assert "128x128x128" in text and (tmp_path / "t2.json").exists()
