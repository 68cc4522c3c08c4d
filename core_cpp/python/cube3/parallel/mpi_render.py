"""Rendering a volume over bricks: in one process (render_local) or one brick per MPI rank.

Every brick is rendered on the whole volume's sample lattice (sample_box = the full box)
and keeps only the samples it owns (region), so the composited image equals the
single-process image: exactly for mip/minip, to float rounding for composite.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .. import orientation
from .bricking import BrickTree, decompose
from .compositing import combine, direct_send


def full_box(shape, origin, spacing):
    o = np.asarray(origin, dtype=np.float64)
    return o, o + np.asarray(spacing, dtype=np.float64) * (np.array(shape[::-1]) - 1)


def reference_renderer(data, spacing, origin, camera, width, height, **kw):
    """Renderers take a brick's data, spacing and origin and render it (kw: render_reference's,
    direction the brick's shear for a sheared grid: render_brick)."""
    from ..reference import render_reference

    return render_reference(data, camera, width, height, spacing=spacing, origin=origin, **kw).astype(np.float32)


def device_renderer(device):
    """A renderer that puts each brick on `device` (a cube3.Device)."""

    def render(data, spacing, origin, camera, width, height, scalar_range=None, direction=None, **kw):
        vol = device.load_volume(data, spacing=spacing, origin=origin, scalar_range=scalar_range, direction=direction)
        return device.render(vol, camera, width, height, **kw)

    return render


def render_brick(renderer, data, brick, tree: BrickTree, shape, camera, width, height, *, mode="composite",
                 scalar_range, shear=None, **kw):
    """One brick's partial image (and, for mip/minip, its extremum image).

    The tree's boxes are in the volume's grid frame. shear: for a sheared grid, R of
    orientation.rigid_and_shear (the camera is in the frame Q^T world): each brick is then a
    volume of direction R there, its origin R times its grid-frame origin."""
    origin, spacing = tree.origin, tree.spacing
    box = full_box(shape, origin, spacing)
    region = brick.world_region(origin, spacing)
    args = dict(mode=mode, scalar_range=scalar_range, sample_box=box, region=region, **kw)
    b_origin = brick.world_origin(origin, spacing)
    if shear is not None:
        r = np.asarray(shear, dtype=np.float64).reshape(3, 3)
        b_origin = tuple(float(v) for v in r @ np.asarray(b_origin, dtype=np.float64))
        args["direction"] = r
    img = renderer(data, tuple(spacing), b_origin, camera, width, height, **args)
    ext = None
    if mode in ("mip", "minip"):
        ext = renderer(data, tuple(spacing), b_origin, camera, width, height, output="extremum", **args)
    return img, ext


def render_local(data: np.ndarray, nranks: int, camera, width: int, height: int, *, spacing=(1, 1, 1),
                 origin=(0, 0, 0), renderer=reference_renderer, mode="composite", scalar_range=None, shear=None,
                 **kw):
    """All bricks in this process, composited as the MPI path does (for tests and --mpi 1);
    origin in the grid frame and shear as render_brick's."""
    tree = decompose(data.shape, nranks, origin, spacing)
    if scalar_range is None:
        scalar_range = (float(data.min()), float(data.max()))
    parts = {}
    for b in tree.bricks:
        parts[b.rank] = render_brick(renderer, np.ascontiguousarray(data[b.slices()]), b, tree, data.shape, camera,
                                     width, height, mode=mode, scalar_range=scalar_range, shear=shear, **kw)
    order = tree.front_to_back(camera, orientation.unshear(shear))
    frags = [parts[r][0] for r in order]
    ext = [parts[r][1] for r in order] if mode in ("mip", "minip") else None
    return combine(frags, mode, ext)


def render_mpi(comm, load_brick, shape, camera, width, height, *, spacing=(1, 1, 1), origin=(0, 0, 0),
               renderer=None, mode="composite", scalar_range=None, shear=None, **kw):
    """Collective: each rank loads only its brick (load_brick(slices) -> array) and renders it;
    returns the final image on rank 0 (None elsewhere) and this rank's timings."""
    import time

    from mpi4py import MPI

    if renderer is None:
        from ..device import Device

        renderer = device_renderer(Device(threads=1))
    tree = decompose(shape, comm.Get_size(), origin, spacing)
    brick = tree.bricks[comm.Get_rank()]
    t = time.perf_counter()
    data = np.ascontiguousarray(load_brick(brick.slices()))
    t_load = time.perf_counter() - t
    if scalar_range is None:  # the whole volume's range, from every rank's piece
        lo = comm.allreduce(float(data.min()), op=MPI.MIN)
        hi = comm.allreduce(float(data.max()), op=MPI.MAX)
        scalar_range = (lo, hi)
    t = time.perf_counter()
    img, ext = render_brick(renderer, data, brick, tree, shape, camera, width, height, mode=mode,
                            scalar_range=scalar_range, shear=shear, **kw)
    t_render = time.perf_counter() - t
    comm.Barrier()
    t = time.perf_counter()
    out = direct_send(comm, img, tree.front_to_back(camera, orientation.unshear(shear)), mode, ext)
    t_comp = time.perf_counter() - t
    return out, {"load_s": t_load, "render_s": t_render, "composite_s": t_comp, "held_voxels": brick.held_voxels}


def brick_loader(path: str, *, dims=None, dtype=None, offset: int = 0):
    """(shape, load(slices)) for a file, reading only the brick where the format allows it:
    .npy and raw files are memory-mapped, zarr / OME-Zarr arrays are sliced chunk-wise; any
    other format is read whole (cube3.io) on each rank."""
    import os

    p = os.fspath(path)
    if p.endswith(".npy"):
        arr = np.load(p, mmap_mode="r")
        return arr.shape, lambda s: np.array(arr[s])
    if dims is not None:
        nx, ny, nz = (int(v) for v in dims)
        arr = np.memmap(p, dtype=np.dtype(dtype or "uint16"), mode="r", offset=offset, shape=(nz, ny, nx))
        return arr.shape, lambda s: np.array(arr[s])
    if p.rstrip("/").endswith(".zarr") or (os.path.isdir(p) and os.path.exists(os.path.join(p, "zarr.json"))):
        import zarr

        root = zarr.open(p, mode="r")
        node = root if isinstance(root, zarr.Array) else root["0"]
        if not isinstance(node, zarr.Array):
            raise ValueError(f"{p}: '0' is a zarr group, not an array")
        za: Any = node  # the zarr array, then (indexed) a numpy array
        while za.ndim > 3:  # OME-Zarr (t, c, z, y, x): the first time point and channel
            za = za[0]
        return tuple(za.shape), lambda s: np.asarray(za[s])
    from ..io import read_volume

    data, _, _ = read_volume(p)
    return data.shape, lambda s: data[s]


def main(argv=None) -> int:
    """Entry point run by mpirun on every rank (see `cube3 render FILE --mpi N`)."""
    import argparse
    import json

    from mpi4py import MPI

    from ..camera import Camera
    from ..transfer_function import TransferFunction

    ap = argparse.ArgumentParser(prog="python -m cube3.parallel.mpi_render")
    ap.add_argument("input")
    ap.add_argument("-o", "--output", required=True, help=".npy (float RGBA) or an image file")
    ap.add_argument("--dims", type=int, nargs=3, metavar=("NX", "NY", "NZ"))
    ap.add_argument("--dtype", default=None, help="raw files: numpy dtype (e.g. '<u2')")
    ap.add_argument("--offset", type=int, default=0, help="raw files: header bytes")
    ap.add_argument("--spacing", type=float, nargs=3, default=(1.0, 1.0, 1.0))
    ap.add_argument("--mode", default="composite")
    ap.add_argument("--size", default="256x256")
    ap.add_argument("--azimuth", type=float, default=30.0)
    ap.add_argument("--elevation", type=float, default=20.0)
    ap.add_argument("--shading", action="store_true")
    ap.add_argument("--opacity", type=float, default=0.3, help="opacity per unit distance at the top of the range")
    ap.add_argument("--renderer", choices=["device", "reference"], default="device")
    ap.add_argument("--spec", help="JSON file with the resolved render (camera, transfer_function, mode, "
                                   "width, height, shading, sample_distance), as `cube3 render --mpi` writes it")
    ap.add_argument("--timings", help="write per-rank timings (JSON) here")
    args = ap.parse_args(argv)
    comm = MPI.COMM_WORLD
    shape, load = brick_loader(args.input, dims=args.dims, dtype=args.dtype, offset=args.offset)
    renderer = reference_renderer if args.renderer == "reference" else None
    if args.spec:
        with open(args.spec) as f:
            spec = json.load(f)
        cam = Camera(**spec["camera"])
        t = spec.get("transfer_function", {})
        tf = TransferFunction(color=t.get("color", TransferFunction().color),
                              opacity=t.get("opacity", ((0, 0), (1, 1))), range=t.get("range"))
        w, h = int(spec["width"]), int(spec["height"])
        spacing, origin = tuple(spec.get("spacing", args.spacing)), tuple(spec.get("origin", (0, 0, 0)))
        kw = {k: spec[k] for k in ("shading", "sample_distance", "gradient", "depth_cue_weight",
                                   "opaque_threshold") if k in spec}
        if isinstance(kw.get("shading"), dict):
            from ..device import Shading

            kw["shading"] = Shading(**kw["shading"])
        out, timing = render_mpi(comm, load, shape, cam, w, h, spacing=spacing, origin=origin, renderer=renderer,
                                 mode=spec.get("mode", "composite"), scalar_range=spec.get("scalar_range"),
                                 transfer_function=tf, shear=spec.get("shear"), **kw)
    else:
        w, h = (int(v) for v in args.size.lower().split("x"))
        spacing = tuple(args.spacing)
        nz, ny, nx = shape
        bounds = (0, spacing[0] * (nx - 1), 0, spacing[1] * (ny - 1), 0, spacing[2] * (nz - 1))
        cam = Camera.framing(bounds, azimuth=args.azimuth, elevation=args.elevation)
        if args.mode in ("mip", "minip"):
            tf = TransferFunction.grey_ramp()
        else:
            tf = TransferFunction(color=[(0, 0.1, 0.2, 0.8), (0.5, 0.9, 0.5, 0.1), (1, 1, 1, 1)],
                                  opacity=[(0, 0), (1, args.opacity)])
        out, timing = render_mpi(comm, load, shape, cam, w, h, spacing=spacing, renderer=renderer, mode=args.mode,
                                 transfer_function=tf, shading=args.shading)
    timings = comm.gather(timing, root=0)
    if comm.Get_rank() == 0:
        if args.output.endswith(".npy"):
            np.save(args.output, out)
        else:
            from ..image_io import write_image

            write_image(args.output, out)
        if args.timings:
            with open(args.timings, "w") as f:
                json.dump({"ranks": comm.Get_size(), "per_rank": timings}, f, indent=1)
        print(f"mpi: {comm.Get_size()} ranks wrote {args.output}", flush=True)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())


def run_mpirun(nranks: int, input_path: str, output: str, spec: dict, *, extra_args=(), timeout=None) -> None:
    """Run the render above on `nranks` local MPI ranks (mpirun), writing `output`."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    import tempfile

    mpirun = shutil.which("mpirun")
    if mpirun is None:
        raise RuntimeError("--mpi needs OpenMPI's mpirun (Debian: apt-get install openmpi-bin libopenmpi-dev)")
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(spec, f)
        spec_path = f.name
    try:
        cmd = [mpirun, "-n", str(int(nranks)), "--oversubscribe"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.append("--allow-run-as-root")
        cmd += [sys.executable, "-m", "cube3.parallel.mpi_render", os.fspath(input_path), "-o", os.fspath(output),
                "--spec", spec_path, *extra_args]
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if r.returncode != 0:
            raise RuntimeError(f"mpirun -n {nranks} failed ({r.returncode}):\n{r.stdout}{r.stderr}")
    finally:
        os.unlink(spec_path)
