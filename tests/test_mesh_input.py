"""Bad mesh input gets a clear error or its documented handling (cube3/mesh.py), never a crash."""
import numpy as np
import pytest
import pyvista as pv

import mesh_cases as mc
from cube3 import Camera, Device, TransferFunction
from cube3.mesh import MeshError


@pytest.fixture(scope="module")
def dev():
    return Device()


def one_tet(points=None, ctype=10):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]) if points is None else np.asarray(points, float)
    g = pv.UnstructuredGrid(np.r_[4, 0, 1, 2, 3], np.array([ctype], np.uint8), pts)
    g.point_data["s"] = np.arange(4, dtype=float)
    return g


def test_unsupported_cell_type(dev):
    tri = pv.UnstructuredGrid(np.r_[3, 0, 1, 2], np.array([5], np.uint8), np.eye(3))
    tri.point_data["s"] = np.zeros(3)
    with pytest.raises(MeshError, match="unsupported VTK cell type 5"):
        dev.load_mesh(tri)


def test_missing_or_wrong_scalars(dev):
    g = one_tet()
    with pytest.raises(MeshError, match=r"no point array 'density'.*point arrays: \['s'\]"):
        dev.load_mesh(g, scalars="density")
    g.cell_data["c"] = [1.0]
    with pytest.raises(MeshError, match="cell array"):
        dev.load_mesh(g, scalars="c")
    g.point_data["v"] = np.zeros((4, 3))
    with pytest.raises(MeshError, match="3 components"):
        dev.load_mesh(g, scalars="v")
    bare = pv.UnstructuredGrid(np.r_[4, 0, 1, 2, 3], np.array([10], np.uint8), np.eye(4)[:, :3])
    with pytest.raises(MeshError, match="no point scalars"):
        dev.load_mesh(bare)
    with pytest.raises(TypeError, match="scalars must be the name"):
        dev.load_mesh(one_tet(), scalars=3)


def test_nan_points_and_scalars(dev):
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, np.nan, 0], [0, 0, 1.0]])
    with pytest.raises(MeshError, match="point 2 is not finite"):
        dev.load_mesh(one_tet(pts))
    g = one_tet()
    g.point_data["s"] = [0, 1, np.inf, 2]
    with pytest.raises(MeshError, match="not finite at point 2"):
        dev.load_mesh(g)


def test_not_a_mesh(dev, tmp_path):
    with pytest.raises(TypeError, match="pyvista UnstructuredGrid"):
        dev.load_mesh(np.zeros((4, 3)))
    with pytest.raises(MeshError, match="surface"):
        dev.load_mesh(pv.Sphere())
    with pytest.raises(MeshError, match="no such file"):
        dev.load_mesh(tmp_path / "missing.vtu")
    empty = pv.UnstructuredGrid()
    with pytest.raises(MeshError, match="no cells"):
        dev.load_mesh(empty)


def test_files_that_are_not_meshes_never_reach_vtk(dev, tmp_path):
    """A damaged .nrrd header (this one made vtkNrrdReader segfault) or an image file given as a
    mesh is refused by name, before any VTK reader opens it."""
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"NRRD0004\ndimension:\t3\ntype: uint8\n\n")
    with pytest.raises(MeshError, match=r"bad.nrrd: not a .vtu file"):
        dev.load_mesh(bad)
    image = tmp_path / "image.vtk"
    pv.ImageData(dimensions=(3, 3, 3)).save(image)
    with pytest.raises(MeshError, match="without UNSTRUCTURED_GRID"):
        dev.load_mesh(image)


def test_a_file_round_trip(dev, tmp_path):
    rng, _ = mc.new_rng()
    g = mc.mixed_cells(rng, 2)
    for name in ("m.vtu", "m.vtk"):
        g.save(tmp_path / name)
        m = dev.load_mesh(tmp_path / name, scalars="s")
        assert m.n_cells == g.n_cells and m.scalars_name == "s"


def test_array_named_with_bytes_that_are_not_utf8(dev, tmp_path):
    path = tmp_path / "m.vtk"
    one_tet().save(path, binary=True)
    raw = bytearray(path.read_bytes())
    at = raw.index(b"SCALARS s ") + len(b"SCALARS ")
    raw[at] = 0xFF
    path.write_bytes(bytes(raw))
    m = dev.load_mesh(path)
    assert m.n_cells == 1 and m.scalars_name == "\ufffd"
    assert dev.load_mesh(path, scalars="\ufffd").n_cells == 1


def test_voxels_are_read_as_hexahedra(dev):
    img = pv.ImageData(dimensions=(3, 3, 3))
    img.point_data["s"] = np.arange(27, dtype=float)
    m = dev.load_mesh(img)  # cast to voxels (VTK type 11), reordered as hexahedra
    assert m.n_cells == 8 and set(m.cell_types.tolist()) == {12} and m.n_inverted == 0


def test_degenerate_and_inverted_cells_are_handled(dev):
    """Inverted cells render like the right way round; zero-volume ones render nothing."""
    rng, _ = mc.new_rng()
    g = mc.delaunay(rng, 60)
    cam = Camera.framing(g.bounds, azimuth=20, elevation=10)
    tf = TransferFunction(opacity=[(0, 0.7), (1, 0.7)])
    ref = dev.render_mesh(dev.load_mesh(g), cam, 32, 32, transfer_function=tf)
    conn = np.asarray(g.cell_connectivity).reshape(-1, 4).copy()
    conn[:, [1, 2]] = conn[:, [2, 1]]  # every tetrahedron inside out
    inv = pv.UnstructuredGrid(np.c_[np.full(len(conn), 4), conn].ravel(), g.celltypes, g.points)
    inv.point_data["s"] = g.point_data["s"]
    m = dev.load_mesh(inv)
    assert m.n_inverted == m.n_cells
    assert np.abs(dev.render_mesh(m, cam, 32, 32, transfer_function=tf) - ref).max() < 1e-5
    flat = dev.load_mesh(one_tet([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]))
    assert flat.n_degenerate == 1
    img = dev.render_mesh(flat, Camera(position=(0.3, 0.3, 3), focal_point=(0.3, 0.3, 0)), 16, 16)
    assert np.abs(img).max() == 0
    assert dev.sort_cells(flat, Camera()).tolist() == [0]


def test_bad_render_and_sort_arguments(dev):
    m = dev.load_mesh(one_tet())
    cam = Camera()
    with pytest.raises(TypeError, match="mesh must be a cube3 Mesh"):
        dev.sort_cells(one_tet(), cam)
    with pytest.raises(TypeError, match=r"camera must be a cube3\.Camera"):
        dev.render_mesh(m, "camera", 8, 8)
    with pytest.raises(ValueError, match="width"):
        dev.render_mesh(m, cam, 0, 8)
    with pytest.raises(ValueError, match="repeated cell id 0"):
        dev.render_mesh(m, cam, 8, 8, order=[0, 0])
    with pytest.raises(ValueError, match="bad or repeated cell id 7"):
        dev.render_mesh(m, cam, 8, 8, order=[7])
