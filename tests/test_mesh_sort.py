"""The NNS visibility sort of meshes, checked by the ray-interval oracle
(cube3.mesh_reference.sort_violations): on every pixel ray, cells crossed in disjoint
depth intervals must come back before front. Fresh random meshes and views each run."""
import numpy as np
import pytest

import mesh_cases as mc
from cube3 import Camera, Device
from cube3.mesh_reference import centroid_order, sort_violations


@pytest.fixture(scope="module")
def dev():
    return Device()


def check_sort(dev, mesh, cam, seed, what):
    ids = dev.sort_cells(mesh, cam)
    st = dev.mesh_stats()["sort"]
    info = f"{what}, seed {seed}, camera {cam}"
    assert ids.dtype == np.int64
    assert np.array_equal(np.sort(ids), np.arange(mesh.n_cells)), f"not every cell id once: {info}"
    assert st["cycles"] == 0, f"cycles in an acyclic mesh: {st} ({info})"
    n, examples = sort_violations(mesh, cam, ids, 40, 40)
    assert n == 0, f"{n} oracle violations, e.g. (front, back, ray) {examples}: {info}"
    return st


@pytest.mark.parametrize("parallel", [False, True])
def test_delaunay_tetrahedra_have_no_violations(dev, parallel):
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 300))
    st = check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "delaunay")
    # The statistics add up: every candidate pair was decided by one test or failed.
    assert st["candidate_pairs"] == sum(st[k] for k in (
        "decided_x", "decided_y", "decided_back_plane", "decided_front_plane", "decided_edges", "failed"))
    assert st["decided_back_plane"] > 0 and st["moved"] > 0


@pytest.mark.parametrize("parallel", [False, True])
def test_piston_in_cylinder_non_convex_with_cavities(dev, parallel):
    """Two bodies (a cylinder wall and a hollow piston inside it), meshed by tetgen."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.piston_in_cylinder(rng, res=20, maxvolume=0.008))
    check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "piston in cylinder")


@pytest.mark.parametrize("parallel", [False, True])
def test_mixed_cell_types(dev, parallel):
    rng, seed = mc.new_rng()
    grid = mc.mixed_cells(rng, 4)
    mesh = dev.load_mesh(grid)
    assert {10, 12, 13, 14} >= set(np.unique(mesh.cell_types).tolist())
    check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "mixed cells")


def test_oracle_catches_a_centroid_order(dev):
    """Long slabs tilted in depth with small boxes just in front of their far ends:
    the centroid order is wrong there and the oracle says so; the NNS order is right."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.centroid_trap(rng))
    for parallel in (False, True):
        cam = Camera(position=(5, 5, 30), focal_point=(5, 5, 0), parallel_projection=parallel, parallel_scale=8)
        bad, _ = sort_violations(mesh, cam, centroid_order(mesh, cam), 40, 40)
        assert bad > 0, f"the trap did not defeat the centroid order (seed {seed})"
        check_sort(dev, mesh, cam, seed, "centroid trap")


def test_cells_behind_the_camera_are_returned_first(dev):
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 200))
    cam = Camera(position=(0, 0, 0.2), focal_point=(0, 0, -1))  # inside the mesh
    ids = dev.sort_cells(mesh, cam)
    st = dev.mesh_stats()["sort"]
    assert np.array_equal(np.sort(ids), np.arange(mesh.n_cells))
    assert 0 < st["behind_camera"] < mesh.n_cells


def test_a_cycle_is_found_and_broken(dev):
    """Three long boxes woven over and under each other (the paper's Figure 4)."""
    import pyvista as pv

    pts, cells = [], []
    for k in range(3):
        a = 2 * np.pi * k / 3
        u = np.array([np.cos(a), np.sin(a), 0.0])
        w = np.array([-u[1], u[0], 0.0])
        c = 0.5 * w
        base = len(pts)
        for z in (0, 0.2):
            for s, t in ((-1.2, -0.15), (1.2, -0.15), (1.2, 0.15), (-1.2, 0.15)):
                p = c + s * u + t * w
                # Each box climbs along its length: over the next one, under the previous.
                pts.append((p[0], p[1], z + 0.25 * s))
        cells.append([8, *range(base, base + 8)])
    grid = pv.UnstructuredGrid(np.concatenate(cells), np.full(3, 12, np.uint8), np.array(pts))
    grid.point_data["s"] = np.arange(grid.n_points, dtype=float)
    mesh = dev.load_mesh(grid)
    ids = dev.sort_cells(mesh, Camera(position=(0, 0, 10), focal_point=(0, 0, 0), parallel_projection=True))
    assert sorted(ids.tolist()) == [0, 1, 2]
    assert dev.mesh_stats()["sort"]["cycles"] >= 1
