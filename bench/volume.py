"""`cube3 bench volume`: the fast engine against VTK's vtkFixedPointVolumeRayCastMapper.

Both run in this process on the same volume, view, transfer function, sample distance
and image size, alternating view by view so that a change of the machine's load hits both
(VTK offscreen through pyvista, with automatic sample-distance adjustment off, so both
sample the whole image every frame). Per row it prints the median ms per
frame over the orbit views, fps, our speed-up over VTK and the PSNR between the two
images (RGB, premultiplied over black), and 'ref dB', the PSNR (RGBA) of ours against the
float64 reference (cube3.reference, docs/conventions.md) on the first view at a small image
(--ref-size, default 64^2; the reference is the correctness anchor, VTK's images differ from
it by design: its own sampling, gradient and opacity correction). A scaling table shows how our cost grows with
volume size, image size and threads; a 4D-update row times writing one slab of 16
cross-sections then rendering. JSON goes to bench/results/.

    cube3 bench volume            the full run (256^3 and 512^3, 512^2 images, 8 views)
    cube3 bench volume --quick    a small run (128^3, 256^2 images, 2 views)
"""
from __future__ import annotations

import argparse
import functools
import json
import os
import resource
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cube3 import Camera, Device, TransferFunction, reference
from cube3.reference import psnr, render_reference

MODES = ("composite", "shaded", "mip", "minip", "xray")
RESULTS = Path(__file__).resolve().parent / "results"


# ----------------------------------------------------------------------------- data
def dense_volume(n: int) -> np.ndarray:
    """Smooth uint16 field with no empty space: every voxel has opacity > 0."""
    x = np.linspace(0, 1, n, dtype=np.float32)
    out = np.empty((n, n, n), np.uint16)
    for z0 in range(0, n, 32):
        z = x[z0:z0 + 32, None, None]
        f = (0.5 + 0.22 * np.sin(9.0 * x[None, None, :] + 2.0 * z) * np.cos(7.0 * x[None, :, None])
             + 0.2 * np.sin(11.0 * z + 5.0 * x[None, :, None] * x[None, None, :]))
        out[z0:z0 + 32] = (np.clip(f, 0, 1) * 60000 + 2000).astype(np.uint16)
    return out


def sparse_volume(n: int, seed: int = 7) -> np.ndarray:
    """Blobs (spheres with a radial profile) in zeros: about 3% of the voxels are non-zero."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, n, n), np.uint16)
    for _ in range(14):
        c = rng.uniform(0.15, 0.85, 3) * n
        r = rng.uniform(0.04, 0.09) * n
        lo = np.maximum(np.floor(c - r).astype(int), 0)
        hi = np.minimum(np.ceil(c + r).astype(int) + 1, n)
        zz, yy, xx = np.ogrid[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]]
        d = np.sqrt((xx - c[0]) ** 2 + (yy - c[1]) ** 2 + (zz - c[2]) ** 2) / r
        v = np.where(d < 1, (1 - d ** 2) * rng.uniform(20000, 65000), 0).astype(np.uint16)
        sub = out[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]]
        np.maximum(sub, v, out=sub)
    return out


def unit_grid(make: Callable[[int], np.ndarray], n: int):
    """(volume, spacing, origin) of a bench volume on the unit grid at the origin."""
    return make(n), (1.0, 1.0, 1.0), (0.0, 0.0, 0.0)


def frog_volume():
    """pyvista's bundled frog_tissues.vti (label volume), or None if not in the wheel."""
    try:
        from pyvista import examples

        path = Path(examples.__file__).parent / "frog_tissues.vti"
        if not path.exists():
            return None
        import pyvista as pv

        img = pv.read(str(path))
        nx, ny, nz = img.dimensions
        arr = np.asarray(img.point_data.active_scalars).reshape(nz, ny, nx)
        if arr.dtype not in (np.uint8, np.uint16, np.float32):
            arr = arr.astype(np.uint16 if arr.max() > 255 else np.uint8)
        return np.ascontiguousarray(arr), tuple(float(s) for s in img.spacing), tuple(float(o) for o in img.origin)
    except Exception as e:  # the benchmark goes on without it, and says so
        print(f"frog_tissues not available: {e}", file=sys.stderr)
        return None


def transfer_function(kind: str) -> TransferFunction:
    if kind == "dense":  # semi-transparent everywhere
        return TransferFunction(color=[(0, 0.1, 0.2, 0.8), (0.5, 0.9, 0.6, 0.2), (1, 1, 1, 0.9)],
                                opacity=[(0, 0.004), (0.6, 0.03), (1, 0.08)])
    if kind == "sparse":  # zero is empty
        return TransferFunction(color=[(0, 0, 0, 0), (0.3, 0.9, 0.3, 0.1), (1, 1, 0.9, 0.7)],
                                opacity=[(0, 0), (0.02, 0), (0.3, 0.05), (1, 0.3)])
    # labels: background 0 empty, tissues semi-transparent
    return TransferFunction(color=[(0, 0, 0, 0), (0.1, 0.9, 0.5, 0.4), (0.5, 0.3, 0.8, 0.6), (1, 1, 1, 0.3)],
                            opacity=[(0, 0), (0.03, 0), (0.05, 0.1), (1, 0.3)])


def views(bounds, n: int):
    return [Camera.framing(bounds, azimuth=15 + 360.0 * i / n, elevation=25.0 * np.sin(2 * np.pi * i / n) + 10)
            for i in range(n)]


# ----------------------------------------------------------------------------- VTK
class VtkRenderer:
    """vtkFixedPointVolumeRayCastMapper offscreen, with our camera, TF and sample distance."""

    def __init__(self, data, spacing, origin, size: int, threads: int):
        import pyvista as pv
        import vtk

        self.vtk = vtk
        img = pv.ImageData(dimensions=data.shape[::-1], spacing=spacing, origin=origin)
        img.point_data["v"] = data.ravel(order="C")
        self.pl = pv.Plotter(off_screen=True, window_size=[size, size], lighting="none")
        self.pl.add_light(pv.Light(light_type="headlight"))
        self.pl.set_background("black")
        self.mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        self.mapper.SetInputData(img)
        self.mapper.SetNumberOfThreads(threads)
        self.mapper.AutoAdjustSampleDistancesOff()
        self.mapper.LockSampleDistanceToInputSpacingOff()
        self.mapper.SetImageSampleDistance(1.0)
        self.prop = vtk.vtkVolumeProperty()
        self.prop.SetInterpolationTypeToLinear()
        self.volume = vtk.vtkVolume()
        self.volume.SetMapper(self.mapper)
        self.volume.SetProperty(self.prop)
        self.pl.renderer.AddVolume(self.volume)
        self.size = size

    def configure(self, tf: TransferFunction, lo: float, hi: float, mode: str, dt: float):
        vtk = self.vtk
        ctf, otf = vtk.vtkColorTransferFunction(), vtk.vtkPiecewiseFunction()
        for x, r, g, b in tf.color:
            ctf.AddRGBPoint(lo + x * (hi - lo), r, g, b)
        for x, a in tf.opacity:
            otf.AddPoint(lo + x * (hi - lo), a)
        self.prop.SetColor(ctf)
        self.prop.SetScalarOpacity(otf)
        self.prop.SetScalarOpacityUnitDistance(1.0)
        self.prop.SetShade(1 if mode == "shaded" else 0)
        self.prop.SetAmbient(0.1), self.prop.SetDiffuse(0.7), self.prop.SetSpecular(0.2), self.prop.SetSpecularPower(10)
        m = self.mapper
        {"composite": m.SetBlendModeToComposite, "shaded": m.SetBlendModeToComposite,
         "mip": m.SetBlendModeToMaximumIntensity, "minip": m.SetBlendModeToMinimumIntensity,
         "xray": m.SetBlendModeToAdditive}[mode]()
        m.SetSampleDistance(dt)

    def render(self, cam: Camera):
        c = self.pl.camera
        c.position, c.focal_point, c.up = cam.position, cam.focal_point, cam.view_up
        c.view_angle = cam.view_angle
        self.pl.renderer.ResetCameraClippingRange()
        window = self.pl.ren_win
        assert window is not None, "the plotter is open"
        t = time.perf_counter()
        window.Render()
        return time.perf_counter() - t

    def image(self) -> np.ndarray:
        return np.asarray(self.pl.screenshot(return_img=True), np.float64)[..., :3] / 255.0

    def close(self):
        self.pl.close()


# ----------------------------------------------------------------------------- reference
class _Normalised:
    """(v - lo) / (hi - lo) in float64 for the voxels indexed, without a float64 copy of the volume."""

    def __init__(self, data, lo, hi):
        self.data, self.lo, self.scale = data, float(lo), 1.0 / (float(hi) - float(lo))

    def __getitem__(self, idx):
        return (self.data[idx].astype(np.float64) - self.lo) * self.scale


class _LazyField(reference.Field):
    """cube3.reference.Field with the same arithmetic per sample, but converting only the voxels
    a sample reads (the reference's float64 copy of a 512^3 volume is 1 GB)."""

    def __init__(self, data, spacing, origin, lo, hi):
        super().__init__(np.zeros((1, 1, 1), data.dtype), spacing, origin, lo, hi)
        self.u = _Normalised(data, lo, hi)
        self.n = np.array(data.shape[::-1])


def psnr_vs_reference(dev, vol, data, spacing, origin, cam, size, kw, dt):
    """PSNR (RGBA) of ours against the float64 reference (cube3.reference) at a size x size image."""
    img = dev.render(vol, cam, size, size, **kw)
    ref = render_reference(data, cam, size, size, spacing=spacing, origin=origin, scalar_range=vol.scalar_range,
                           sample_distance=dt, field=_LazyField, **kw)
    return psnr(img, ref)


# ----------------------------------------------------------------------------- runs
def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def run_ours(dev, vol, cams, size, tf, mode):
    kw = dict(mode="composite" if mode == "shaded" else mode, transfer_function=tf, shading=mode == "shaded")
    t = time.perf_counter()
    dev.render(vol, cams[0], size, size, **kw)  # warm-up: builds the brick grid if needed
    first = time.perf_counter() - t
    times, imgs = [], []
    for cam in cams:
        t = time.perf_counter()
        img = dev.render(vol, cam, size, size, **kw)
        times.append(time.perf_counter() - t)
        imgs.append(img)
    return first, times, imgs, dev.stats()


def bench_dataset(name, data, spacing, origin, tf, args, rows, vtk_ok):
    dev = Device(engine="fast", threads=args.threads)
    vol = dev.load_volume(data, spacing=spacing, origin=origin)
    cams = views(vol.bounds, args.views)
    lo, hi = tf.resolved_range(vol.scalar_range)
    dt = float(min(spacing))
    vr = None
    if vtk_ok:
        try:
            vr = VtkRenderer(data, spacing, origin, args.size, args.threads)
        except Exception as e:
            print(f"VTK unavailable: {e}", file=sys.stderr)
    for mode in args.modes:
        rss0 = rss_mb()
        kw = dict(mode="composite" if mode == "shaded" else mode, transfer_function=tf, shading=mode == "shaded")
        t = time.perf_counter()
        dev.render(vol, cams[0], args.size, args.size, **kw)  # warm-up: builds the brick grid if needed
        first = time.perf_counter() - t
        if vr is not None:
            vr.configure(tf, lo, hi, mode, dt)
            vr.render(cams[0])  # warm-up (VTK builds its gradient and min-max tables here)
        # Ours and VTK alternate view by view, so that a change of the machine's load hits both.
        times, vt, ps = [], [], []
        for cam in cams:
            t = time.perf_counter()
            img = dev.render(vol, cam, args.size, args.size, **kw)
            times.append(time.perf_counter() - t)
            if vr is not None:
                vt.append(vr.render(cam))
                ps.append(psnr(img[..., :3].astype(np.float64), vr.image()))
        stats = dev.stats()
        engine_mb = rss_mb() - rss0
        row = {"dataset": name, "shape": list(data.shape), "dtype": str(data.dtype), "mode": mode,
               "image": args.size, "threads": args.threads, "views": len(cams),
               "ours_ms": 1e3 * statistics.median(times), "ours_first_ms": 1e3 * first,
               "samples": stats.get("samples"), "simd_lanes": stats.get("simd_lanes"),
               "rss_growth_mb": engine_mb, "engine_mb": stats.get("engine_bytes", 0) / 2**20,
               "volume_mb": data.nbytes / 2**20}
        if args.ref_size:
            row["psnr_vs_reference_db"] = psnr_vs_reference(dev, vol, data, spacing, origin, cams[0], args.ref_size,
                                                            kw, dt)
        if vr is not None:
            row["vtk_ms"] = 1e3 * statistics.median(vt)
            row["speedup"] = row["vtk_ms"] / row["ours_ms"]
            row["psnr_vs_vtk_db"] = float(np.median(ps))
        rows.append(row)
        print_row(row)
    if vr is not None:
        vr.close()
    eng = max(r["engine_mb"] for r in rows if r["dataset"] == name)
    print(f"{'':<14}memory beyond the volume: engine tables {eng:.1f} MB = "
          f"{100 * eng / (data.nbytes / 2**20):.2f}% of the {data.nbytes / 2**20:.0f} MB volume")
    return dev, vol, cams


HEADER = (f"{'dataset':<14}{'mode':<10}{'ours ms':>9}{'fps':>7}{'VTK ms':>9}{'VTK fps':>8}{'x VTK':>7}{'PSNR dB':>9}"
          f"{'ref dB':>8}")


def print_row(r):
    v = r.get("vtk_ms")
    ref = r.get("psnr_vs_reference_db")
    print(f"{r['dataset']:<14}{r['mode']:<10}{r['ours_ms']:>9.1f}{1e3 / r['ours_ms']:>7.1f}"
          + (f"{v:>9.1f}{1e3 / v:>8.1f}{r['speedup']:>7.2f}{r['psnr_vs_vtk_db']:>9.1f}" if v
             else f"{'-':>9}{'-':>8}{'-':>7}{'-':>9}")
          + (f"{ref:>8.1f}" if ref is not None else f"{'-':>8}"),
          flush=True)


def update_row(dev, vol, data, cams, size, tf):
    """4D: write 16 cross-sections, commit, render; against rendering the same state again."""
    kw = dict(transfer_function=tf)
    dev.render(vol, cams[0], size, size, **kw)
    nz = data.shape[0]
    z0 = nz // 2 - 8
    slab = np.ascontiguousarray(data[z0:z0 + 16][::-1])
    copy, first, again, rebuilt = [], [], [], []
    for i in range(4):
        t = time.perf_counter()
        vol.write_slab(z0, slab if i % 2 == 0 else data[z0:z0 + 16])
        vol.commit()
        t1 = time.perf_counter()
        dev.render(vol, cams[0], size, size, **kw)  # rebuilds the dirty bricks
        t2 = time.perf_counter()
        rebuilt.append(dev.stats().get("bricks_rebuilt"))
        dev.render(vol, cams[0], size, size, **kw)  # same state, nothing to rebuild
        t3 = time.perf_counter()
        copy.append(t1 - t)
        first.append(t2 - t1)
        again.append(t3 - t2)
    return {"write_commit_ms": 1e3 * statistics.median(copy), "render_after_update_ms": 1e3 * statistics.median(first),
            "render_same_state_ms": 1e3 * statistics.median(again), "bricks_rebuilt": rebuilt[-1],
            "bricks": dev.stats().get("bricks")}


def scaling(args):
    """Ms per frame at 1, 2 and the machine's count of threads, with each one's speed-up over 1 thread."""
    sizes = (64, 128) if args.quick else (64, 128, 256, 512)
    images = (256, 512) if args.quick else (256, 512, 1024)
    threads = sorted({1, 2, os.cpu_count() or 1})
    out = []
    print(f"\nscaling (ours, dense, composite, median of {min(args.views, 2)} views, ms/frame "
          f"and speed-up over 1 thread)")
    print(f"{'volume':>8}{'image':>7}" + "".join(f"{f'{t} thr':>10}" + ("" if t == 1 else f"{'x':>7}")
                                              for t in threads))
    tf = transfer_function("dense")
    for n in sizes:
        data = dense_volume(n)
        devs = {t: Device(threads=t) for t in threads}
        vols = {t: devs[t].load_volume(data) for t in threads}
        cams = views(vols[1].bounds, min(args.views, 2))
        for im in images:
            line = f"{n:>7}^{im:>6}^"
            one = None
            for t in threads:
                _, times, _, _ = run_ours(devs[t], vols[t], cams, im, tf, "composite")
                ms = 1e3 * statistics.median(times)
                one = one or ms
                out.append({"volume": n, "image": im, "threads": t, "ms": ms, "speedup_vs_1_thread": one / ms})
                line += f"{ms:>10.1f}" + ("" if t == 1 else f"{one / ms:>7.2f}")
            print(line, flush=True)
        del devs, vols, data
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="cube3 bench volume", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="small run: 128^3, 256^2 images, 2 views")
    p.add_argument("--size", type=int, help="image side (default 512; quick 256)")
    p.add_argument("--views", type=int, help="orbit views (default 8; quick 2)")
    p.add_argument("--threads", type=int, default=2, help="threads for ours and VTK (default 2)")
    p.add_argument("--volumes", default=None, help="comma list of synthetic sides (default 256,512; quick 128)")
    p.add_argument("--modes", default=",".join(MODES), help=f"comma list of {MODES}")
    p.add_argument("--no-vtk", action="store_true", help="ours only")
    p.add_argument("--ref-size", type=int, default=None,
                   help="image side of the per-row check against the float64 reference, first view "
                        "(PSNR in 'ref dB'; default 64, quick 32; 0 skips it)")
    p.add_argument("--no-frog", action="store_true", help="skip frog_tissues")
    p.add_argument("--no-scaling", action="store_true", help="skip the scaling table")
    p.add_argument("--out", help="JSON path (default bench/results/volume-<time>.json)")
    args = p.parse_args(argv)
    args.size = args.size or (256 if args.quick else 512)
    args.views = args.views or (2 if args.quick else 8)
    args.ref_size = (32 if args.quick else 64) if args.ref_size is None else args.ref_size
    if args.ref_size < 0:
        p.error("--ref-size must be >= 0")
    args.modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    for m in args.modes:
        if m not in MODES:
            p.error(f"--modes: {m!r} is not one of {MODES}")
    if args.threads < 1 or args.size < 1 or args.views < 1:
        p.error("--threads, --size and --views must be positive")
    sides = [int(s) for s in (args.volumes or ("128" if args.quick else "256,512")).split(",")]

    load = os.getloadavg()
    print(f"cube3 bench volume: image {args.size}^2, {args.views} views, {args.threads} threads, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    print(HEADER)
    rows: list[dict] = []
    updates: dict = {}
    vtk_ok = not args.no_vtk
    datasets: list[tuple[str, Callable[[], Any], str]] = []
    for n in sides:
        datasets.append((f"dense {n}^3", functools.partial(unit_grid, dense_volume, n), "dense"))
        datasets.append((f"sparse {n}^3", functools.partial(unit_grid, sparse_volume, n), "sparse"))
    if not args.no_frog:
        datasets.append(("frog_tissues", frog_volume, "labels"))
    for name, make, kind in datasets:
        got = make()
        if got is None:
            print(f"{name:<14}(not available offline; skipped)")
            continue
        data, spacing, origin = got
        dev, vol, cams = bench_dataset(name, data, spacing, origin, transfer_function(kind), args, rows, vtk_ok)
        if kind == "dense":
            updates[name] = update_row(dev, vol, data, cams, args.size, transfer_function(kind))
        del dev, vol, data
    print("\n4D update (write 16 cross-sections + commit, then render; composite, median of 4):")
    for name, u in updates.items():
        print(f"  {name}: write+commit {u['write_commit_ms']:.1f} ms, first render after it "
              f"{u['render_after_update_ms']:.1f} ms, "
              f"render of the same state again {u['render_same_state_ms']:.1f} ms, "
              f"bricks rebuilt {u['bricks_rebuilt']:.0f} of {u['bricks']:.0f}")
    scale = [] if args.no_scaling else scaling(args)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(f"\npeak RSS of the process (ours + VTK + numpy copies): {peak:.0f} MB; "
          f"load average now {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    result = {"args": dict(vars(args)), "load_before": load, "load_after": os.getloadavg(),
              "rows": rows, "updates": updates, "scaling": scale, "peak_rss_mb": peak, "time": time.time()}
    out = Path(args.out) if args.out else RESULTS / f"volume-{time.strftime('%Y%m%d-%H%M%S')}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
