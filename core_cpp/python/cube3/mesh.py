"""Unstructured meshes on the device: loading, and the pieces the CLI needs.

A mesh is a pyvista ``UnstructuredGrid`` (in memory, or read from ``.vtu`` / ``.vtk``)
of tetrahedra, pyramids, wedges and hexahedra (VTK voxels are accepted and reordered
as hexahedra), with one scalar per point, picked by name. The scalar field is
piecewise linear over a consistent split of the cells into tetrahedra (quadrilateral
faces cut by the diagonal through their smallest point id, hexahedra around their
centroid); the renderer and ``cube3.mesh_reference`` use that same field.

Bad input and how it is handled:

- a cell type other than the four (or voxel): ``MeshError`` naming the type and a cell;
- missing scalars (no such point array, a cell array, several components, no point
  arrays at all): ``MeshError`` listing the point arrays there are;
- NaN or infinite points or scalars: ``MeshError`` naming the point;
- a grid without cells, or an object that is not a dataset: ``MeshError`` / ``TypeError``;
- inverted cells (inside-out point order): accepted; the sort and the renderer do not
  depend on orientation (face normals are oriented from the cell's centre);
  ``Mesh.n_inverted`` counts them;
- degenerate (zero-volume) cells: accepted; they render nothing, their zero-area
  faces are never used as separating planes, and the sort still returns them;
  ``Mesh.n_degenerate`` counts them;
- cells not wholly in front of a perspective camera: the sort puts them first
  without testing them and the renderer skips them (``stats["behind_camera"]``).
"""
from __future__ import annotations

import os

import numpy as np

from . import _core
from .io.mesh_file import read_unstructured

SUPPORTED = {10: "tetra", 12: "hexahedron", 13: "wedge", 14: "pyramid"}
VTK_VOXEL = 11


class MeshError(ValueError):
    """Input that cannot be used as a mesh; the message names the file, array or cell."""


class Mesh:
    """A mesh on the device (from Device.load_mesh)."""

    def __init__(self, core, scalars_name: str, cell_types: np.ndarray, source: str = "<memory>"):
        self._core = core
        self.scalars_name = scalars_name
        self.cell_types = cell_types
        self.source = source

    n_cells = property(lambda self: self._core.n_cells)
    n_points = property(lambda self: self._core.n_points)
    n_tets = property(lambda self: self._core.n_tets)
    n_degenerate = property(lambda self: self._core.n_degenerate)
    n_inverted = property(lambda self: self._core.n_inverted)
    # Cells and points renumbered inside along a space-filling curve (docs/mesh.md,
    # "Numbering"); every id given or returned is still the grid's.
    renumbered = property(lambda self: self._core.renumbered)
    scalar_range = property(lambda self: tuple(self._core.scalar_range))
    bounds = property(lambda self: tuple(self._core.bounds))

    @property
    def scalars(self) -> np.ndarray:
        """The point scalars the mesh is drawn with (what a preset is resolved against)."""
        return self._core.all_scalars()

    def tetrahedra(self):
        """The split: (points (m, 3), scalars (m,), tets (k, 4), tet_offsets (n_cells + 1,))."""
        c = self._core
        return c.all_points(), c.all_scalars(), c.tets(), c.tet_offsets()

    def __repr__(self) -> str:
        return (f"Mesh({self.n_cells} cells, {self.n_points} points, scalars {self.scalars_name!r}, "
                f"from {self.source})")


def read_grid(path):
    """Read a .vtu / .vtk file as a pyvista UnstructuredGrid."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise MeshError(f"{path}: no such file")
    return read_unstructured(path, MeshError, str)  # the reader's whole message, not cube3.io's first line


def _pick_scalars(grid, scalars, where: str) -> tuple[str, np.ndarray]:
    # Arrays are taken by position: a damaged file can name one with bytes that are not UTF-8,
    # which pyvista hands back as a bytes key it then refuses as an index.
    keys = list(grid.point_data.keys())
    names = [k if isinstance(k, str) else k.decode("utf-8", "replace") for k in keys]
    if scalars is None:
        active = grid.point_data.active_scalars_name
        if active in keys:
            index = keys.index(active)
        else:
            ones = [i for i in range(len(keys)) if np.asarray(grid.point_data.get_array(i)).ndim == 1]
            if not ones:
                cells = list(grid.cell_data.keys())
                raise MeshError(f"{where}: has no point scalars (point arrays: {names or 'none'}; "
                                f"cell arrays: {cells or 'none'})")
            index = ones[0]
    else:
        if not isinstance(scalars, str):
            raise TypeError(f"scalars must be the name of a point array, got {scalars!r}")
        if scalars not in names:
            hint = " (it is a cell array; point scalars are needed)" if scalars in grid.cell_data else ""
            raise MeshError(f"{where}: no point array {scalars!r}{hint}; point arrays: {names or 'none'}")
        index = names.index(scalars)
    name = names[index]
    arr = np.asarray(grid.point_data.get_array(index))
    if arr.ndim != 1:
        raise MeshError(f"{where}: point array {name!r} has {arr.shape[1]} components; one is needed")
    if not np.issubdtype(arr.dtype, np.number):
        raise MeshError(f"{where}: point array {name!r} is not numeric ({arr.dtype})")
    return name, arr.astype(np.float64)


def grid_arrays(grid, where: str = "grid"):
    """(points, cell types, offsets, connectivity) of a grid, voxels reordered as hexahedra."""
    import pyvista as pv

    if not isinstance(grid, pv.DataSet):
        raise TypeError(f"mesh must be a pyvista UnstructuredGrid or a .vtu/.vtk path, got {type(grid).__name__}")
    if not isinstance(grid, pv.UnstructuredGrid):
        if isinstance(grid, pv.PolyData):
            raise MeshError(f"{where}: is a surface (PolyData), not a volume mesh")
        grid = grid.cast_to_unstructured_grid()
    if grid.n_cells == 0:
        raise MeshError(f"{where}: has no cells")
    types = np.asarray(grid.celltypes, dtype=np.uint8)
    offsets = np.asarray(grid.cell_offsets if hasattr(grid, "cell_offsets") else grid.offset, dtype=np.int64)
    conn = np.asarray(grid.cell_connectivity, dtype=np.int64)
    bad = ~np.isin(types, list(SUPPORTED) + [VTK_VOXEL])
    if bad.any():
        c = int(np.flatnonzero(bad)[0])
        raise MeshError(f"{where}: cell {c} has unsupported VTK cell type {int(types[c])} "
                        f"({int(bad.sum())} such cells); supported: tetra 10, voxel 11, hexahedron 12, "
                        f"wedge 13, pyramid 14")
    vox = np.flatnonzero(types == VTK_VOXEL)
    if vox.size:
        conn = conn.copy()
        idx = offsets[vox][:, None] + np.array([0, 1, 3, 2, 4, 5, 7, 6])[None, :]
        conn[offsets[vox][:, None] + np.arange(8)[None, :]] = conn[idx]
        types = types.copy()
        types[vox] = 12
    points = np.ascontiguousarray(np.asarray(grid.points, dtype=np.float64))
    nonfinite = ~np.isfinite(points).all(axis=1)
    if nonfinite.any():
        raise MeshError(f"{where}: point {int(np.flatnonzero(nonfinite)[0])} is not finite "
                        f"({int(nonfinite.sum())} NaN/infinite points)")
    return grid, points, types, offsets, conn


def load_mesh(grid_or_path, scalars=None) -> Mesh:
    """Device-side mesh from a pyvista grid or a .vtu/.vtk path; see the module doc."""
    if isinstance(grid_or_path, (str, os.PathLike)):
        where = os.fspath(grid_or_path)
        grid = read_grid(grid_or_path)
    else:
        where, grid = "grid", grid_or_path
    grid, points, types, offsets, conn = grid_arrays(grid, where)
    name, values = _pick_scalars(grid, scalars, where)
    bad = ~np.isfinite(values)
    if bad.any():
        raise MeshError(f"{where}: scalars {name!r} are not finite at point {int(np.flatnonzero(bad)[0])}")
    try:
        core = _core.mesh.Mesh(points, values, types, offsets, conn)
    except ValueError as exc:
        raise MeshError(f"{where}: {exc}") from None
    return Mesh(core, name, types, where)
