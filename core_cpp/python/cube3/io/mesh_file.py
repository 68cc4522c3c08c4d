"""Unstructured grids (.vtu, or a legacy .vtk holding UNSTRUCTURED_GRID): recognising one, and
reading it with pyvista as a MeshFile. read_unstructured is also cube3.mesh.read_grid's reader."""
from __future__ import annotations

import os
from collections.abc import Callable

from .types import MeshFile, VolumeFileError, _short

MESH_EXTS = (".vtu",)


def is_mesh_file(path) -> bool:
    """True for files holding an unstructured grid (.vtu, or legacy .vtk with UNSTRUCTURED_GRID)."""
    path = os.fspath(path)
    low = path.lower()
    if low.endswith(MESH_EXTS):
        return True
    if low.endswith(".vtk") and os.path.isfile(path):
        with open(path, "rb") as f:
            head = f.read(512)
        return b"UNSTRUCTURED_GRID" in head.upper()
    return False


def read_unstructured(path: str, error: type[ValueError] = VolumeFileError,
                      describe: Callable[[Exception], str] = _short):
    """Read path as a pyvista UnstructuredGrid, or raise `error` naming the file (with the
    reader's message as `describe` gives it; cube3.mesh.read_grid passes MeshError and str)."""
    import pyvista as pv

    if not is_mesh_file(path):  # other formats never reach VTK's readers unchecked (cube3.io.load does that)
        kind = "a legacy .vtk file without UNSTRUCTURED_GRID" if path.lower().endswith(".vtk") else "not a .vtu file"
        raise error(f"{path}: {kind}; a mesh is a .vtu, or a legacy .vtk holding an UNSTRUCTURED_GRID")
    try:
        ds = pv.read(path)
    except Exception as exc:  # the readers raise many types
        raise error(f"{path}: cannot be read as a mesh ({describe(exc)})") from exc
    if not isinstance(ds, pv.UnstructuredGrid):
        raise error(f"{path}: holds a {type(ds).__name__}, not an unstructured grid")
    return ds


def _mesh(path: str) -> MeshFile:
    return MeshFile(path, read_unstructured(path))
