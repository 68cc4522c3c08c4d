"""Meshes for the mesh tests: random Delaunay tetrahedra, a hollow piston inside a
cylinder (tetgen), a block with cavities (gmsh), mixed cell types, and a mesh built to
defeat a centroid sort."""
from __future__ import annotations

import warnings

import numpy as np
import pyvista as pv

from cube3 import Camera


def new_rng():
    """A fresh generator and its seed (printed by the tests on failure)."""
    seed = int(np.random.SeedSequence().entropy % (2**63))
    return np.random.default_rng(seed), seed


def with_field(grid, rng, name="s"):
    c = rng.uniform(grid.bounds[::2], grid.bounds[1::2])
    grid.point_data[name] = np.linalg.norm(grid.points - c, axis=1) + 0.3 * grid.points[:, 0]
    return grid


def delaunay(rng, n=400):
    pts = rng.uniform(-1, 1, (n, 3))
    grid = pv.PolyData(pts).delaunay_3d()
    return with_field(grid, rng)


def _tetgen(surface, maxvolume):
    import tetgen

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tetgen uses a pyvista API that pyvista deprecates
        tg = tetgen.TetGen(surface.triangulate().clean())
        tg.tetrahedralize(order=1, quality=True, minratio=1.5, maxvolume=maxvolume, verbose=0)
        return tg.grid


def piston_in_cylinder(rng, res=28, maxvolume=0.004):
    """A cylinder wall (a tube) and, inside it with a gap, a hollow piston (a cup with
    a vent in its crown): two bodies, a non-convex mesh with cavities. Meshed by tetgen."""
    tube = pv.Disc(inner=0.8, outer=1.0, r_res=1, c_res=res).extrude((0, 0, 2.0), capping=True)
    # Cup profile in the x-z plane (closed polygon, off the axis), revolved about z.
    prof = np.array([[0.1, 0, 0.3], [0.7, 0, 0.3], [0.7, 0, 1.7], [0.55, 0, 1.7],
                     [0.55, 0, 0.5], [0.1, 0, 0.5]])
    lines = np.r_[len(prof) + 1, np.arange(len(prof)), 0]
    cup = pv.PolyData(prof, lines=lines).extrude_rotate(resolution=res, capping=False, angle=360)
    cup = cup.clean(tolerance=1e-6)
    grids = [_tetgen(tube, maxvolume), _tetgen(cup, maxvolume)]
    grid = grids[0].merge(grids[1], merge_points=False)
    grid = pv.UnstructuredGrid(grid.cells, grid.celltypes, grid.points)
    return with_field(grid, rng)


def gmsh_block(rng, h=0.2):
    """A mesher's mesh: a block with spherical and cylindrical cavities and a through hole
    (cube3_bench.gmsh_meshes), about 11k tetrahedra at h = 0.2. Meshed by gmsh."""
    from cube3_bench.gmsh_meshes import block_with_cavities

    pts, tets = block_with_cavities(h)
    cells = np.hstack([np.full((len(tets), 1), 4, np.int64), tets]).ravel()
    return with_field(pv.UnstructuredGrid(cells, np.full(len(tets), 10, np.uint8), pts), rng)


def mixed_cells(rng, n=4):
    """An n^3 grid of cubes, each a hexahedron, 2 wedges, 6 pyramids (apex at the cube
    centre) or 5 tetrahedra, chosen at random; slightly sheared, so faces are planar but
    not axis-aligned."""
    pts, cells, types = [], [], []
    idx = {}

    def pid(p):
        key = tuple(np.round(p, 9))
        if key not in idx:
            idx[key] = len(pts)
            pts.append(p)
        return idx[key]

    for i in range(n):
        for j in range(n):
            for k in range(n):
                c = np.array([i, j, k], float)
                v = [pid(c + np.array(o, float)) for o in
                     [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]]
                kind = rng.integers(4)
                if kind == 0:
                    cells.append([8, *v])
                    types.append(12)
                elif kind == 1:  # two wedges split by the plane through edges 0-4 and 2-6
                    cells.append([6, v[0], v[1], v[2], v[4], v[5], v[6]])
                    types.append(13)
                    cells.append([6, v[0], v[2], v[3], v[4], v[6], v[7]])
                    types.append(13)
                elif kind == 2:
                    ctr = pid(c + 0.5)
                    for f in [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]:
                        cells.append([5, *(v[q] for q in f), ctr])
                        types.append(14)
                else:
                    for t in [(0, 1, 3, 4), (1, 2, 3, 6), (1, 4, 5, 6), (3, 4, 6, 7), (1, 3, 4, 6)]:
                        cells.append([4, *(v[q] for q in t)])
                        types.append(10)
    P = np.array(pts) / n
    shear = np.eye(3) + rng.uniform(-0.3, 0.3, (3, 3))
    grid = pv.UnstructuredGrid(np.concatenate(cells), np.array(types, np.uint8), P @ shear.T)
    return with_field(grid, rng)


def centroid_trap(rng, n=6):
    """Long slabs tilted in depth (their far ends far from the eye at +z), each with a
    small box just in front of its far end: by cell centres the small box is farther
    than the slab, so a centroid sort draws it first, although it is in front."""
    pts, cells = [], []

    def box(lo, hi, tilt):
        base = len(pts)
        for z in (lo[2], hi[2]):
            for x, y in ((lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])):
                pts.append((x, y, z - tilt * x))
        cells.append([8, *range(base, base + 8)])

    for i in range(n):
        y0 = 1.5 * i
        L = rng.uniform(6, 10)
        box((0, y0, 0), (L, y0 + 1, 0.5), 1.0)  # slab: top surface z = 0.5 - x
        x0 = L - rng.uniform(0.3, 0.8)
        gap = rng.uniform(0.05, 0.3)
        box((x0, y0 + 0.25, 0.5 + gap), (L, y0 + 0.75, 0.5 + gap + 0.3), 1.0)
    grid = pv.UnstructuredGrid(np.concatenate(cells), np.full(len(cells), 12, np.uint8), np.array(pts, float))
    grid.point_data["s"] = np.asarray(grid.points)[:, 2]  # differs between the cells on a ray
    return grid


def shuffled(grid, rng, name="s"):
    """The grid with its points and cells in a random order (the same cells and field)."""
    types = np.asarray(grid.celltypes)
    offsets = np.asarray(grid.cell_offsets if hasattr(grid, "cell_offsets") else grid.offset)
    conn = np.asarray(grid.cell_connectivity)
    new_of_point = rng.permutation(grid.n_points)
    points = np.empty_like(np.asarray(grid.points))
    points[new_of_point] = grid.points
    scalars = np.empty(grid.n_points)
    scalars[new_of_point] = grid.point_data[name]
    order = rng.permutation(grid.n_cells)
    cells = [np.concatenate([[offsets[c + 1] - offsets[c]], new_of_point[conn[offsets[c]:offsets[c + 1]]]])
             for c in order]
    out = pv.UnstructuredGrid(np.concatenate(cells).astype(np.int64), types[order], points)
    out.point_data[name] = scalars
    return out


def random_camera(rng, bounds, parallel=None):
    parallel = bool(rng.integers(2)) if parallel is None else parallel
    return Camera.framing(bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-80, 80)),
                          zoom=float(rng.uniform(0.9, 1.4)), parallel=parallel)
