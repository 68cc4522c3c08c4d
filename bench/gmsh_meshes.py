"""A mesher's mesh with cavities, made with gmsh (pip `gmsh`): a block with spherical and
cylindrical cavities and a through hole, tetrahedralised at a requested size.

Many boundary faces (the cavities' walls and the outer surface), a non-convex outer
surface and a curved mesh grading: the case an exact sort of real meshes must handle
(issue 17). Generated meshes are cached as .npz (points, tetrahedra) in the user's cache
directory (cache_dir())."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def cache_dir() -> Path:
    """Where generated meshes are kept: $CUBE3_CACHE_DIR/gmsh-meshes, else
    $XDG_CACHE_HOME/cube3/gmsh-meshes (~/.cache/cube3/gmsh-meshes): not inside the installed
    package, which may be read-only and is replaced by every install."""
    if os.environ.get("CUBE3_CACHE_DIR"):
        return Path(os.environ["CUBE3_CACHE_DIR"]) / "gmsh-meshes"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cube3" / "gmsh-meshes"

# Tetrahedra per unit volume at mesh size 1 (measured on this geometry), to aim the size.
_TETS_AT_SIZE_1 = 4.0


def block_with_cavities(h: float) -> tuple[np.ndarray, np.ndarray]:
    """(points (n, 3), tetrahedra (m, 4) int64) of a 4 x 3 x 2 block with two spherical
    cavities, a cylindrical cavity along x, and a hole through it along z; mesh size h."""
    import gmsh

    gmsh.initialize(["-noenv"], readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 2)
        gmsh.model.add("block")
        occ = gmsh.model.occ
        block = occ.addBox(0, 0, 0, 4, 3, 2)
        tools = [occ.addSphere(1.0, 1.0, 1.0, 0.6), occ.addSphere(2.9, 2.0, 1.0, 0.5),
                 occ.addCylinder(0.5, 2.3, 0.7, 3.0, 0, 0, 0.3), occ.addCylinder(3.2, 0.8, -0.1, 0, 0, 2.2, 0.35)]
        occ.cut([(3, block)], [(3, t) for t in tools])
        occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMin", h)
        gmsh.option.setNumber("Mesh.MeshSizeMax", h)
        gmsh.option.setNumber("Mesh.Algorithm3D", 10)  # HXT: parallel Delaunay
        gmsh.model.mesh.generate(3)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        _, elem_nodes = gmsh.model.mesh.getElementsByType(4)  # 4-node tetrahedra
    finally:
        gmsh.finalize()
    index = np.zeros(int(tags.max()) + 1, np.int64)
    index[tags.astype(np.int64)] = np.arange(len(tags))
    tets = index[np.asarray(elem_nodes, np.int64)].reshape(-1, 4)
    used = np.unique(tets)  # drop nodes of no tetrahedron (none expected)
    remap = np.full(len(tags), -1, np.int64)
    remap[used] = np.arange(len(used))
    return np.asarray(coords, float).reshape(-1, 3)[used], remap[tets]


def size_for(n_tets: int) -> float:
    volume = 4 * 3 * 2 - 4 / 3 * np.pi * (0.6**3 + 0.5**3) - np.pi * 0.3**2 * 3.0 - np.pi * 0.35**2 * 2.0
    return float((_TETS_AT_SIZE_1 * volume / n_tets) ** (1 / 3))


def cached_block(n_tets: int):
    """A pyvista UnstructuredGrid of about n_tets tetrahedra with a smooth point scalar 's',
    generated once and cached in cache_dir()."""
    import pyvista as pv

    path = cache_dir() / f"block-{n_tets}.npz"
    if path.exists():
        data = np.load(path)
        pts, tets = data["points"], data["tets"]
    else:
        pts, tets = block_with_cavities(size_for(n_tets))
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, points=pts, tets=tets)
    cells = np.hstack([np.full((len(tets), 1), 4, np.int64), tets]).ravel()
    grid = pv.UnstructuredGrid(cells, np.full(len(tets), 10, np.uint8), pts)
    grid.point_data["s"] = np.sin(1.5 * pts[:, 0]) * np.cos(2.0 * pts[:, 1]) + 0.5 * pts[:, 2]
    return grid
