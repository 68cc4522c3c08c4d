"""The gmsh meshes of `cube3 bench mesh` are cached in the user's cache directory, not in
the installed package: generated once, then read back the same."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("gmsh")
from cube3_bench import gmsh_meshes


def test_the_cache_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv("CUBE3_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert gmsh_meshes.cache_dir() == tmp_path / "xdg" / "cube3" / "gmsh-meshes"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert gmsh_meshes.cache_dir() == tmp_path / "home" / ".cache" / "cube3" / "gmsh-meshes"
    monkeypatch.setenv("CUBE3_CACHE_DIR", str(tmp_path / "mine"))
    assert gmsh_meshes.cache_dir() == tmp_path / "mine" / "gmsh-meshes"


def test_a_mesh_is_generated_once_then_read_from_the_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("CUBE3_CACHE_DIR", str(tmp_path))
    first = gmsh_meshes.cached_block(3000)
    files = list((tmp_path / "gmsh-meshes").iterdir())
    assert [f.name for f in files] == ["block-3000.npz"]
    stamp = files[0].stat().st_mtime_ns
    second = gmsh_meshes.cached_block(3000)
    assert files[0].stat().st_mtime_ns == stamp  # read, not written again
    assert first.n_cells == second.n_cells > 1000
    np.testing.assert_array_equal(first.points, second.points)
    np.testing.assert_array_equal(first.cells, second.cells)
