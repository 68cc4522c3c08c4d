"""The visibility sort of meshes, checked by the ray-interval oracle
(cube3.mesh_reference.sort_violations): on every pixel ray, cells crossed in disjoint
depth intervals must come back before front. Fresh random meshes and views each run.
Both methods are checked on every mesh: "nns" (the paper's sort of all cells) and
"adjacency" (shared faces order neighbours, the paper's tests the boundary pairs);
Device.sort_cells picks one ("auto")."""
import numpy as np
import pytest

import mesh_cases as mc
from cube3 import Camera, Device, _core
from cube3.device import _core_camera
from cube3.mesh_reference import centroid_order, sort_violations

METHODS = ["nns", "adjacency"]


@pytest.fixture(scope="module")
def dev():
    return Device()


def sort_with(dev, mesh, cam, method):
    if method == "auto":
        return dev.sort_cells(mesh, cam), dev.mesh_stats()["sort"]
    ids, st = _core.mesh.visibility_sort(dev._core, mesh._core, _core_camera(cam), method)
    assert st["method"] == method
    return ids, dict(st)


def check_sort(dev, mesh, cam, seed, what, method="auto", rays=40):
    ids, st = sort_with(dev, mesh, cam, method)
    info = f"{what}, method {method}, seed {seed}, camera {cam}"
    assert ids.dtype == np.int64
    assert np.array_equal(np.sort(ids), np.arange(mesh.n_cells)), f"not every cell id once: {info}"
    assert st["cycles"] == 0, f"cycles in an acyclic mesh: {st} ({info})"
    n, examples = sort_violations(mesh, cam, ids, rays, rays)
    assert n == 0, f"{n} oracle violations, e.g. (front, back, ray) {examples}: {info}"
    return st


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("parallel", [False, True])
def test_delaunay_tetrahedra_have_no_violations(dev, parallel, method):
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 300))
    st = check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "delaunay", method)
    # The statistics add up: every candidate pair was decided by one test or failed.
    assert st["candidate_pairs"] == sum(st[k] for k in (
        "decided_x", "decided_y", "decided_back_plane", "decided_front_plane", "decided_edges", "failed"))
    if method == "nns":
        assert st["decided_back_plane"] > 0 and st["moved"] > 0
    else:
        # Every shared face was oriented; only cells on the hull were tested in pairs.
        assert st["interior_faces"] > st["cells"] and 0 < st["tested_cells"] < st["cells"]


def test_auto_method(dev):
    """A conforming mesh is sorted through its shared faces, separate boxes by NNS."""
    rng, _ = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 300))
    dev.sort_cells(mesh, mc.random_camera(rng, mesh.bounds, False))
    assert dev.mesh_stats()["sort"]["method"] == "adjacency"
    mesh = dev.load_mesh(mc.centroid_trap(rng))
    dev.sort_cells(mesh, mc.random_camera(rng, mesh.bounds, False))
    assert dev.mesh_stats()["sort"]["method"] == "nns"
    with pytest.raises(ValueError, match="method"):
        _core.mesh.visibility_sort(dev._core, mesh._core, _core_camera(Camera()), "centroid")


@pytest.mark.parametrize("method", METHODS)
def test_jittered_grid_denser_rays(dev, method):
    """The benchmark's mesh (5 tetrahedra per jittered cube), 20k tetrahedra, 100^2 rays."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("bench_mesh", Path(__file__).parents[1] / "bench" / "mesh.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(bench.tet_grid(20000, seed=int(rng.integers(1 << 30))), "s")
    for parallel in (False, True):
        check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "jittered grid", method, rays=100)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("parallel", [False, True])
def test_piston_in_cylinder_non_convex_with_cavities(dev, parallel, method):
    """Two bodies (a cylinder wall and a hollow piston inside it), meshed by tetgen."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.piston_in_cylinder(rng, res=20, maxvolume=0.008))
    check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "piston in cylinder", method)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("parallel", [False, True])
def test_gmsh_block_with_cavities(dev, parallel, method):
    """A mesher's mesh (gmsh): spherical and cylindrical cavities, a through hole, many
    boundary faces; exact along 60^2 rays."""
    pytest.importorskip("gmsh")
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.gmsh_block(rng))
    check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "gmsh block", method, rays=60)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("parallel", [False, True])
def test_mixed_cell_types(dev, parallel, method):
    rng, seed = mc.new_rng()
    grid = mc.mixed_cells(rng, 4)
    mesh = dev.load_mesh(grid)
    assert {10, 12, 13, 14} >= set(np.unique(mesh.cell_types).tolist())
    check_sort(dev, mesh, mc.random_camera(rng, mesh.bounds, parallel), seed, "mixed cells", method)


@pytest.mark.parametrize("method", METHODS)
def test_oracle_catches_a_centroid_order(dev, method):
    """Long slabs tilted in depth with small boxes just in front of their far ends:
    the centroid order is wrong there and the oracle says so; the exact order is right."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.centroid_trap(rng))
    for parallel in (False, True):
        cam = Camera(position=(5, 5, 30), focal_point=(5, 5, 0), parallel_projection=parallel, parallel_scale=8)
        bad, _ = sort_violations(mesh, cam, centroid_order(mesh, cam), 40, 40)
        assert bad > 0, f"the trap did not defeat the centroid order (seed {seed})"
        check_sort(dev, mesh, cam, seed, "centroid trap", method)


@pytest.mark.parametrize("method", METHODS)
def test_cells_behind_the_camera_are_returned_first(dev, method):
    rng, _ = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 200))
    cam = Camera(position=(0, 0, 0.2), focal_point=(0, 0, -1))  # inside the mesh
    ids, st = sort_with(dev, mesh, cam, method)
    assert np.array_equal(np.sort(ids), np.arange(mesh.n_cells))
    assert 0 < st["behind_camera"] < mesh.n_cells


@pytest.mark.parametrize("method", METHODS)
def test_a_cycle_is_found_and_broken(dev, method):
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
    ids, st = sort_with(dev, mesh, Camera(position=(0, 0, 10), focal_point=(0, 0, 0), parallel_projection=True), method)
    assert sorted(ids.tolist()) == [0, 1, 2]
    assert st["cycles"] >= 1


@pytest.mark.parametrize("case", ["gmsh", "mixed"])
def test_the_internal_numbering_is_invisible(dev, monkeypatch, case):
    """A mesh whose numbering is not local is renumbered along a space-filling curve when
    it is loaded (docs/mesh.md, "Numbering"); loaded in the file's order
    (CUBE3_MESH_ORDER=input) and renumbered (=morton), of a grid whose points and cells are
    shuffled: the same split, an exact order of the caller's ids from both, the same
    picture of the same order."""
    if case == "gmsh":
        pytest.importorskip("gmsh")
    rng, seed = mc.new_rng()
    grid = mc.shuffled(mc.gmsh_block(rng, h=0.3) if case == "gmsh" else mc.mixed_cells(rng, 4), rng)
    monkeypatch.setenv("CUBE3_MESH_ORDER", "input")
    plain = dev.load_mesh(grid)
    monkeypatch.setenv("CUBE3_MESH_ORDER", "morton")
    mesh = dev.load_mesh(grid)
    for a, b in zip(plain.tetrahedra(), mesh.tetrahedra(), strict=True):
        assert np.array_equal(a, b), f"the split differs (seed {seed})"
    assert np.array_equal(plain.scalars, mesh.scalars)
    cam = mc.random_camera(rng, mesh.bounds)
    ids = {}
    for name, m in (("input", plain), ("renumbered", mesh)):
        check_sort(dev, m, cam, seed, f"{case}, {name}", "auto")
        ids[name] = dev.sort_cells(m, cam)
    for order in ids.values():
        a = dev.render_mesh(plain, cam, 64, 48, order=order)
        b = dev.render_mesh(mesh, cam, 64, 48, order=order)
        assert a[..., 3].max() > 0
        assert np.abs(a - b).max() <= 1e-6, f"seed {seed}"


@pytest.mark.parametrize("case", ["gmsh", "piston"])
def test_reused_buffers_give_a_fresh_sorts_order(dev, monkeypatch, case):
    """The adjacency sort keeps its per-view buffers in the mesh between sorts
    (docs/mesh.md, "Sort"): a run of views of one mesh (perspective, parallel, the eye
    inside the mesh so that cells are behind it) gives, view by view, the order of a sort
    with new buffers (CUBE3_SORT_SCRATCH=fresh), and exact ones."""
    if case == "gmsh":
        pytest.importorskip("gmsh")
    rng, seed = mc.new_rng()
    grid = mc.gmsh_block(rng, h=0.3) if case == "gmsh" else mc.piston_in_cylinder(rng, res=16)
    mesh = dev.load_mesh(grid)
    b = np.asarray(mesh.bounds).reshape(3, 2)
    inside = Camera(position=tuple(b.mean(axis=1)), focal_point=tuple(b[:, 1]))
    cams = [mc.random_camera(rng, mesh.bounds, False), mc.random_camera(rng, mesh.bounds, True), inside]
    cams += cams[:2]
    reused = []
    for cam in cams:
        ids, st = sort_with(dev, mesh, cam, "adjacency")
        reused.append((ids, st["behind_camera"]))
        if cam is not inside:
            check_sort(dev, mesh, cam, seed, f"{case}, reused buffers", "adjacency")
    assert reused[2][1] > 0, f"no cell behind the camera inside the mesh (seed {seed})"
    monkeypatch.setenv("CUBE3_SORT_SCRATCH", "fresh")
    for cam, (ids, _) in zip(cams, reused, strict=True):
        fresh, _ = sort_with(dev, mesh, cam, "adjacency")
        assert np.array_equal(fresh, ids), f"reused buffers changed the order ({case}, seed {seed})"
