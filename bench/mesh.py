"""`cube3 bench mesh`: the mesh sort and projected tetrahedra against VTK.

Meshes of 100k to 1.5M tetrahedra (a jittered grid of cubes, 5 tetrahedra each, with a
smooth point scalar) and a mesher's mesh with cavities at ~150k and ~1.6M tetrahedra (gmsh:
a block with spherical and cylindrical cavities and a through hole, bench/gmsh_meshes.py,
generated once and cached in ~/.cache/cube3/gmsh-meshes or $CUBE3_CACHE_DIR), one
perspective view, one transfer function (linear colour, constant opacity per unit
distance), 512^2 images, all in this process:

- sort: our exact sort (Device.sort_cells) against vtkCellCenterDepthSort (a full
  traversal of its back-to-front batches), and their ratio (target <= 1.5): medians of
  the sorts after the first one of the mesh; the first ones are shown apart (ours
  builds the mesh's face adjacency then, VTK its cell centres);
- render: our projected tetrahedra with a given order, and sort + render, against
  vtkProjectedTetrahedraMapper and vtkUnstructuredGridVolumeRayCastMapper (offscreen,
  same camera, same colours and extinction: those mappers read the opacity value as
  extinction per unit distance, so they get tau = -ln(1 - a)), the speed-up
  over the projected-tetrahedra mapper (target >= 10), and the PSNR of our image
  against the VTK ray caster's (RGB over black); on the small meshes also
  vtkUnstructuredGridVolumeZSweepMapper as a second image reference;
- the sort's statistics (pairs decided by each test, cycles).

Times are medians over --repeat runs (VTK's mappers: their second render, the first
one builds their data). The machine's load average is printed and stored: on a shared
machine wall times grow with it, so compare the ratios of one run.

    cube3 bench mesh            100k, 250k, 500k, 1M, 1.5M tetrahedra; gmsh 150k, 1.6M
    cube3 bench mesh --quick    100k and 1M, gmsh 150k and 1.6M, fewer repeats, ray
                                caster and z-sweep on the small meshes only
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path

import numpy as np

from cube3 import Camera, Device, TransferFunction
from cube3.reference import psnr

RESULTS = Path(__file__).resolve().parent / "results"
COLOR = ((0.0, 0.95, 0.6, 0.1), (1.0, 0.1, 0.3, 0.95))


def tet_grid(n_tets: int, seed: int = 0):
    """About n_tets tetrahedra: m^3 jittered cubes of 5 tetrahedra, and a scalar 's'."""
    import pyvista as pv

    m = max(2, round((n_tets / 5) ** (1 / 3)))
    grid = pv.ImageData(dimensions=(m + 1,) * 3, spacing=(1.0 / m,) * 3).cast_to_unstructured_grid().triangulate()
    rng = np.random.default_rng(seed)
    pts = np.asarray(grid.points).copy()
    inner = np.all((pts > 1e-9) & (pts < 1 - 1e-9), axis=1)
    base = pts.copy()
    pts[inner] += rng.uniform(-0.2 / m, 0.2 / m, (int(inner.sum()), 3))
    # The jitter may turn a thin tetrahedron inside out (cells overlapping: not a mesh,
    # and no sort can be exact on it); put the points of such ones back, until none is.
    tets = np.asarray(grid.cells).reshape(-1, 5)[:, 1:]
    while True:
        p = pts[tets]
        vol = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
        bad = np.unique(tets[vol <= 1e-3 / m**3])
        if len(bad) == 0:
            break
        pts[bad] = base[bad]
    grid.points = pts
    grid.point_data["s"] = np.sin(6 * pts[:, 0]) * np.cos(5 * pts[:, 1]) + pts[:, 2]
    return grid


def opacity_per_unit() -> float:
    return float(1 - np.exp(-2.0))  # optical depth about 2 across the unit cube


def vtk_sort_ms(grid, cam: Camera, repeat: int):
    """(ms of the first sort, which computes the cell centres; median ms of the next ones)."""
    import vtk

    sorter = vtk.vtkCellCenterDepthSort()
    sorter.SetInput(grid)
    c = vtk.vtkCamera()
    c.SetPosition(cam.position), c.SetFocalPoint(cam.focal_point), c.SetViewUp(cam.view_up)
    c.SetViewAngle(cam.view_angle)
    sorter.SetCamera(c)
    sorter.SetDirectionToBackToFront()
    times = []
    for _ in range(repeat + 1):
        t = time.perf_counter()
        sorter.InitTraversal()
        n = 0
        while (batch := sorter.GetNextCells()) is not None:
            n += batch.GetNumberOfTuples()
        times.append(1e3 * (time.perf_counter() - t))
        assert n == grid.n_cells
    return times[0], statistics.median(times[1:])


def vtk_render(grid, cam: Camera, size: int, mapper_name: str, lo: float, hi: float):
    """(ms of the second render, RGB image float in [0, 1], row 0 at the top)."""
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy

    rw = vtk.vtkRenderWindow()
    rw.SetOffScreenRendering(1)
    rw.SetSize(size, size)
    ren = vtk.vtkRenderer()
    ren.SetBackground(0, 0, 0)
    rw.AddRenderer(ren)
    mapper = getattr(vtk, mapper_name)()
    mapper.SetInputData(grid)
    ctf = vtk.vtkColorTransferFunction()
    for x, r, g, b in COLOR:
        ctf.AddRGBPoint(lo + x * (hi - lo), r, g, b)
    # VTK's unstructured-grid mappers take the opacity value as the extinction per unit
    # distance (alpha = 1 - exp(-a l)); ours is per unit distance as for volumes
    # (alpha = 1 - (1 - a)^l, tau = -ln(1 - a)). Give VTK our tau so both render one field.
    otf = vtk.vtkPiecewiseFunction()
    tau = -np.log1p(-opacity_per_unit())
    otf.AddPoint(lo, tau)
    otf.AddPoint(hi, tau)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(ctf)
    prop.SetScalarOpacity(otf)
    prop.SetScalarOpacityUnitDistance(1.0)
    prop.SetInterpolationTypeToLinear()
    vol = vtk.vtkVolume()
    vol.SetMapper(mapper)
    vol.SetProperty(prop)
    ren.AddVolume(vol)
    c = ren.GetActiveCamera()
    c.SetPosition(cam.position), c.SetFocalPoint(cam.focal_point), c.SetViewUp(cam.view_up)
    c.SetViewAngle(cam.view_angle)
    ren.ResetCameraClippingRange()
    rw.Render()
    t = time.perf_counter()
    rw.Render()
    ms = 1e3 * (time.perf_counter() - t)
    w2i = vtk.vtkWindowToImageFilter()
    w2i.SetInput(rw)
    w2i.SetInputBufferTypeToRGB()
    w2i.ReadFrontBufferOff()
    w2i.Update()
    img = vtk_to_numpy(w2i.GetOutput().GetPointData().GetScalars()).reshape(size, size, 3)[::-1] / 255.0
    rw.Finalize()
    return ms, img


def run_mesh(dev: Device, name: str, grid, args, order: str = "auto") -> dict:
    # Read by load_mesh: the mesh's internal numbering (auto: the mesh's own when it is local).
    if order == "auto":
        os.environ.pop("CUBE3_MESH_ORDER", None)
    else:
        os.environ["CUBE3_MESH_ORDER"] = order
    t = time.perf_counter()
    mesh = dev.load_mesh(grid, "s")
    load_ms = 1e3 * (time.perf_counter() - t)
    cam = Camera.framing(mesh.bounds, azimuth=35, elevation=25, zoom=1.0)
    lo, hi = mesh.scalar_range
    tf = TransferFunction(color=COLOR, opacity=[(0, opacity_per_unit()), (1, opacity_per_unit())])
    row = {"mesh": name, "order": order, "renumbered": mesh.renumbered, "cells": mesh.n_cells, "tets": mesh.n_tets,
           "load_ms": load_ms, "renumber_ms": mesh._core.ms_renumber}
    sort_ms, ids = [], None
    for _ in range(args.repeat + 1):
        t = time.perf_counter()
        ids = dev.sort_cells(mesh, cam)
        sort_ms.append(1e3 * (time.perf_counter() - t))
        if len(sort_ms) == 1:
            row["sort_first_stats"] = dev.mesh_stats()["sort"]
    row["sort_stats"] = dev.mesh_stats()["sort"]
    # The first sort of a mesh builds its face adjacency (once per mesh), as VTK's first
    # computes the cell centres: both are reported apart from the steady-state medians.
    row["sort_first_ms"], row["sort_ms"] = sort_ms[0], statistics.median(sort_ms[1:])
    row["vtk_sort_first_ms"], row["vtk_sort_ms"] = vtk_sort_ms(grid, cam, args.repeat)
    render_ms, both_ms, cpu_ms = [], [], []
    for _ in range(args.repeat):
        t, c = time.perf_counter(), time.process_time()
        img = dev.render_mesh(mesh, cam, args.size, args.size, transfer_function=tf, order=ids)
        render_ms.append(1e3 * (time.perf_counter() - t))
        cpu_ms.append(1e3 * (time.process_time() - c))
        t = time.perf_counter()
        dev.render_mesh(mesh, cam, args.size, args.size, transfer_function=tf)
        both_ms.append(1e3 * (time.perf_counter() - t))
    row["render_stats"] = dev.mesh_stats()["render"]
    row["render_ms"], row["render_cpu_ms"] = statistics.median(render_ms), statistics.median(cpu_ms)
    row["sort_render_ms"] = statistics.median(both_ms)
    row["vtk_pt_ms"], _ = vtk_render(grid, cam, args.size, "vtkProjectedTetrahedraMapper", lo, hi)
    if mesh.n_cells <= args.raycast_max:
        row["vtk_rc_ms"], rc = vtk_render(grid, cam, args.size, "vtkUnstructuredGridVolumeRayCastMapper", lo, hi)
        row["psnr_vs_vtk_rc"] = psnr(img[..., :3], rc)
        row["vtk_zs_ms"], zs = vtk_render(grid, cam, args.size, "vtkUnstructuredGridVolumeZSweepMapper", lo, hi)
        row["psnr_vs_vtk_zs"] = psnr(img[..., :3], zs)
    return row


def meshes(args):
    """(name, grid) of every mesh of the run, built when its turn comes."""
    from cube3_bench.gmsh_meshes import cached_block

    for n in args.sizes:
        yield "grid", lambda n=n: tet_grid(n)
    for n in args.gmsh_sizes:
        yield "gmsh", lambda n=n: cached_block(n)


def stages(r: dict) -> str:
    """The stage times of a row (mesh_stats' ms_*): first sort, steady sort, render."""
    f, s, q = r["sort_first_stats"], r["sort_stats"], r["render_stats"]
    return (f"load {r['load_ms']:.0f} (numbering {r['renumber_ms']:.0f}, renumbered {r['renumbered']}); "
            f"1st sort: adjacency {f['ms_adjacency']:.0f} + rest "
            f"{f['ms_total'] - f['ms_adjacency']:.0f}; sort: tests {s['ms_tests']:.0f} walk {s['ms_walk']:.0f} "
            f"bins {s['ms_bins']:.0f} presort {s['ms_presort']:.0f} faces {s['ms_faces']:.0f} "
            f"({s['tested_cells']} tested cells, {s['candidate_pairs']} pairs, {s['failed']} failed); "
            f"render: setup {q['ms_setup']:.0f} bin {q['ms_bin']:.0f} raster {q['ms_raster']:.0f}")


def fmt(v, spec=".0f"):
    return "-" if v is None else format(v, spec)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cube3 bench mesh", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="100k and 1M tetrahedra, 2 repeats")
    p.add_argument("--sizes", help="comma-separated tetrahedron counts of the grid (default 100k..1.5M; '' for none)")
    p.add_argument("--gmsh-sizes", default="150000,1600000",
                   help="comma-separated tetrahedron counts of the gmsh mesh with cavities (default 150k,1.6M; "
                        "'' for none)")
    p.add_argument("--size", type=int, default=512, help="image side (default 512)")
    p.add_argument("--repeat", type=int, default=None, help="runs per measurement (default 3, quick 2)")
    p.add_argument("--raycast-max", type=int, default=None,
                   help="largest mesh for the (slow) VTK ray caster and z-sweep (default 260k, quick 200k)")
    p.add_argument("--threads", type=int, default=None, help="device threads (default: all cores)")
    p.add_argument("--orders", default="auto",
                   help="comma-separated internal numberings to run every mesh with, one row each, in turn: "
                        "auto (the default: the mesh's own order when it is local, else morton), morton (cells "
                        "along a space-filling curve), input (the mesh's order)")
    p.add_argument("--out", help="JSON path (default bench/results/mesh-<time>.json)")
    args = p.parse_args(argv)
    args.sizes = ([int(float(s)) for s in args.sizes.split(",") if s.strip()] if args.sizes is not None else
                  [100_000, 1_000_000] if args.quick else [100_000, 250_000, 500_000, 1_000_000, 1_500_000])
    args.gmsh_sizes = [int(float(s)) for s in args.gmsh_sizes.split(",") if s.strip()]
    args.orders = [s.strip() for s in args.orders.split(",") if s.strip()]
    if not args.orders or set(args.orders) - {"auto", "morton", "input"}:
        p.error(f"--orders: auto, morton or input, not {args.orders}")
    args.repeat = args.repeat or (2 if args.quick else 3)
    args.raycast_max = args.raycast_max or (200_000 if args.quick else 260_000)
    dev = Device(threads=args.threads)
    load = os.getloadavg()
    print(f"cube3 bench mesh: {args.size}^2 images, {dev.threads} threads, load average "
          f"{' '.join(f'{x:.2f}' for x in load)}")
    rows = []
    head = (f"{'mesh':>4} {'tets':>9} {'sort':>7} {'vtkSort':>7} {'ratio':>5} {'1st':>6} {'vtk1st':>6} "
            f"{'render':>7} {'cpu':>7} {'sort+r':>7} {'vtkPT':>7} {'x PT':>5} {'vtkRC':>7} {'PSNR':>5} "
            f"{'vtkZS':>7} {'PSNRzs':>6}  cycles method order")
    print(head)
    for name, make in meshes(args):
        grid = make()
        for order in args.orders:
            r = run_mesh(dev, name, grid, args, order)
            rows.append(r)
            print(f"{name:>4} {r['tets']:>9} {fmt(r['sort_ms']):>7} {fmt(r['vtk_sort_ms']):>7} "
                  f"{r['sort_ms'] / r['vtk_sort_ms']:>5.2f} {fmt(r['sort_first_ms']):>6} "
                  f"{fmt(r['vtk_sort_first_ms']):>6} "
                  f"{fmt(r['render_ms']):>7} {fmt(r['render_cpu_ms']):>7} "
                  f"{fmt(r['sort_render_ms']):>7} {fmt(r['vtk_pt_ms']):>7} "
                  f"{r['vtk_pt_ms'] / r['sort_render_ms']:>5.1f} "
                  f"{fmt(r.get('vtk_rc_ms')):>7} {fmt(r.get('psnr_vs_vtk_rc'), '.1f'):>5} "
                  f"{fmt(r.get('vtk_zs_ms')):>7} {fmt(r.get('psnr_vs_vtk_zs'), '.1f'):>6}  "
                  f"{r['sort_stats']['cycles']:>6} {r['sort_stats']['method']} {order}", flush=True)
            print(f"     {stages(r)}; load average {os.getloadavg()[0]:.2f}", flush=True)
    print("ms, wall clock (cpu: process CPU time of our render, both threads); sort, vtkSort: medians after "
          "the first sort of the mesh (1st, vtk1st: ours builds the face adjacency, VTK the cell centres); "
          "ratio = sort / vtkSort (target <= 1.5); x PT = vtkPT / (sort + render) (target >= 10); "
          "PSNR, PSNRzs: of our image against the VTK ray caster and z-sweep mapper (RGB over black). "
          f"Load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    result = {"args": vars(args), "threads": dev.threads, "load_before": load, "load_after": os.getloadavg(),
              "rows": rows}
    out = Path(args.out) if args.out else RESULTS / f"mesh-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
