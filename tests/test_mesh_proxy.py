"""The mesh's level of detail for interactive frames (cube3.mesh_proxy): its field on a regular
grid, ray-cast, against the projected tetrahedra of the same mesh, view and transfer function.
Fresh random meshes (a mesher's block with cavities, two bodies with a gap), fields, views and
transfer functions each run; the bounds are stated in each test."""
import numpy as np
import pytest

import mesh_cases as mc
from cube3 import Camera, Device, TransferFunction
from cube3.mesh_proxy import MeshProxy, grid_for
from cube3.presets import bands
from cube3.reference import psnr


@pytest.fixture(scope="module")
def dev():
    return Device()


def evaluate(tf: TransferFunction, scalar_range, values):
    """(opacity, rgb) of data values under tf, as the device's tables define it: the normalised
    scalar clamped to [0, 1], piecewise linear between the points, constant beyond the ends."""
    lo, hi = tf.resolved_range(scalar_range)
    u = np.clip((np.asarray(values, float) - lo) / (hi - lo), 0, 1)
    a = np.interp(u, tf.opacity[:, 0], tf.opacity[:, 1])
    rgb = np.stack([np.interp(u, tf.color[:, 0], tf.color[:, c]) for c in (1, 2, 3)], axis=-1)
    return a, rgb


def random_tf(rng, extent):
    xs = np.sort(rng.uniform(0, 1, int(rng.integers(2, 6))))
    xs[0] = min(xs[0], 0.3)
    op = [(float(x), float(rng.uniform(0, 1))) for x in np.unique(xs)]
    col = [(float(x), *rng.uniform(0, 1, 3)) for x in np.unique(rng.uniform(0, 1, 3))]
    span = rng.uniform(0.5, 1.5)
    return TransferFunction(color=col, opacity=op, range=(float(-span), float(span * 4)))


@pytest.mark.parametrize("make", [mc.gmsh_block, mc.piston_in_cylinder])
def test_the_proxy_looks_like_the_projected_tetrahedra(dev, make):
    """The default mesh look (bands) and a random camera: a 96-point proxy's frame within 28 dB
    PSNR of the exact projected tetrahedra (measured 31.9-41.4 dB over six runs; the thin walls
    of the piston and its cylinder are 3-4 grid cells thick, so the rind at the boundary is most
    of the difference), and transparent wherever the mesh does not cover (3 pixels from its silhouette)."""
    rng, seed = mc.new_rng()
    grid = make(rng)
    mesh = dev.load_mesh(grid)
    proxy = MeshProxy(dev, mesh, side=96)
    b = mesh.bounds
    tf = bands(np.array(mesh.scalar_range), float(np.linalg.norm(np.subtract(b[1::2], b[0::2]))))
    cam = Camera.framing(b, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)))
    exact = dev.render_mesh(mesh, cam, 96, 96, transfer_function=tf)
    lod = proxy.render(dev, cam, 96, 96, transfer_function=tf)
    assert psnr(lod, exact) >= 28, f"seed {seed}: {psnr(lod, exact):.1f} dB"
    # away from the silhouette (3 pixels: a grid cell of rind seen edge-on), nothing
    covered = np.pad(exact[..., 3] > 0, 3)
    near = np.zeros_like(covered)
    for dy in range(-3, 4):
        for dx in range(-3, 4):
            near |= np.roll(covered, (dy, dx), axis=(0, 1))
    empty = ~near[3:-3, 3:-3]
    assert empty.any() and lod[..., 3][empty].max() < 0.01, f"seed {seed}"


def test_the_proxy_transfer_function_is_the_meshes_on_the_fields_values(dev):
    """On every value the field takes the proxy's transfer function gives exactly the mesh's
    (random functions over random ranges, wider or narrower than the field's); the outside
    value and everything up to halfway to the field's minimum is fully transparent."""
    rng, seed = mc.new_rng()
    mesh = dev.load_mesh(mc.delaunay(rng, 120))
    proxy = MeshProxy(dev, mesh, side=16)
    fmin, fmax = mesh.scalar_range
    for _ in range(20):
        tf = random_tf(rng, 1.0) if rng.uniform() < 0.7 else TransferFunction(
            color=[(0, 0, 0, 1), (1, 1, 0, 0)], opacity=[(0, float(rng.uniform(0.1, 1))), (1, 0.2)])
        ptf = proxy.transfer_function(tf)
        values = np.r_[fmin, fmax, rng.uniform(fmin, fmax, 200)]
        a_mesh, rgb_mesh = evaluate(tf, mesh.scalar_range, values)
        a_proxy, rgb_proxy = evaluate(ptf, proxy.volume.scalar_range, values)
        np.testing.assert_allclose(a_proxy, a_mesh, atol=1e-9, err_msg=f"seed {seed}")
        np.testing.assert_allclose(rgb_proxy, rgb_mesh, atol=1e-9, err_msg=f"seed {seed}")
        gap = np.linspace(proxy.outside, (proxy.outside + fmin) / 2, 20)
        assert np.all(evaluate(ptf, proxy.volume.scalar_range, gap)[0] == 0), f"seed {seed}"
    with pytest.raises(ValueError, match="table2d is not supported for meshes"):
        proxy.transfer_function(TransferFunction(table2d=np.zeros((2, 2, 4), np.float32)))


def test_the_grid_is_isotropic_and_covers_the_bounds():
    dims, origin, spacing = grid_for((0, 2, -1, 0, 5, 5.5), 1_000_000)
    assert dims[0] == 150 and spacing == (2 / 149,) * 3 and origin == (0.0, -1.0, 5.0)
    assert dims[1] == 75 and dims[2] == 38
    assert grid_for((0, 1, 0, 1, 0, 1), 10)[0] == (32, 32, 32)  # never coarser than 32 points
    assert grid_for((0, 1, 0, 1, 0, 1), 10**9)[0] == (192, 192, 192)  # nor finer than 192
    with pytest.raises(ValueError, match="no extent"):
        grid_for((1, 1, 2, 2, 3, 3), 100)
