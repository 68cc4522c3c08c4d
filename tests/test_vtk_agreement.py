"""Camera semantics are VTK's: our engines against vtkFixedPointVolumeRayCastMapper.

The same small smooth volume, camera, transfer function and sample distance go to VTK
(offscreen: the vtk wheel's EGL render window works without an X display) and to the
reference, the fast and the sim engines. VTK composites over a black background, so its
RGB is our premultiplied colour. Bound: PSNR >= 35 dB for composite and MIP.
"""
import numpy as np
import pytest

from cube3 import Camera, Device, TransferFunction
from cube3.reference import psnr, render_reference

vtk = pytest.importorskip("vtk")
pv = pytest.importorskip("pyvista")
pv.OFF_SCREEN = True

BOUND_DB = 35.0
W, H = 48, 40


def smooth_volume(rng, shape=(22, 18, 26)):
    """Three Gaussian blobs, uint16, zero near the faces (no silhouette at the box)."""
    nz, ny, nx = shape
    z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    f = np.zeros(shape)
    for _ in range(3):
        c = rng.uniform(0.35, 0.65, 3) * (nz, ny, nx)
        s = rng.uniform(0.12, 0.2) * min(shape)
        f += np.exp(-((z - c[0]) ** 2 + (y - c[1]) ** 2 + (x - c[2]) ** 2) / (2 * s * s))
    return (f / f.max() * 60000).astype(np.uint16)


def vtk_render(data, spacing, origin, cam: Camera, tf: TransferFunction, lo, hi, mode, dt):
    img = pv.ImageData(dimensions=data.shape[::-1], spacing=spacing, origin=origin)
    img.point_data["v"] = data.ravel(order="C")
    mapper = vtk.vtkFixedPointVolumeRayCastMapper()
    mapper.SetInputData(img)
    mapper.AutoAdjustSampleDistancesOff()
    mapper.LockSampleDistanceToInputSpacingOff()
    mapper.SetImageSampleDistance(1.0)
    mapper.SetSampleDistance(dt)
    (mapper.SetBlendModeToMaximumIntensity if mode == "mip" else mapper.SetBlendModeToComposite)()
    ctf, otf = vtk.vtkColorTransferFunction(), vtk.vtkPiecewiseFunction()
    for x, r, g, b in tf.color:
        ctf.AddRGBPoint(lo + x * (hi - lo), r, g, b)
    for x, a in tf.opacity:
        otf.AddPoint(lo + x * (hi - lo), a)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(ctf)
    prop.SetScalarOpacity(otf)
    prop.SetScalarOpacityUnitDistance(1.0)
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)
    ren = vtk.vtkRenderer()
    ren.SetBackground(0, 0, 0)
    ren.AddVolume(volume)
    c = ren.GetActiveCamera()
    c.SetPosition(*cam.position)
    c.SetFocalPoint(*cam.focal_point)
    c.SetViewUp(*cam.view_up)
    c.SetViewAngle(cam.view_angle)
    c.SetParallelProjection(cam.parallel_projection)
    c.SetParallelScale(cam.parallel_scale)
    ren.ResetCameraClippingRange()
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.SetSize(W, H)
    win.AddRenderer(ren)
    win.Render()
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(win)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()
    grab.Update()
    out = grab.GetOutput()
    from vtk.util.numpy_support import vtk_to_numpy

    rgb = vtk_to_numpy(out.GetPointData().GetScalars()).reshape(H, W, 3)[::-1] / 255.0
    win.Finalize()
    return rgb


@pytest.mark.parametrize("mode", ["composite", "mip"])
@pytest.mark.parametrize("parallel", [False, True])
def test_engines_match_vtk(mode, parallel):
    rng = np.random.default_rng()
    data = smooth_volume(rng)
    spacing = tuple(float(v) for v in rng.uniform(0.8, 1.25, 3))
    origin = tuple(float(v) for v in rng.uniform(-3, 3, 3))
    if mode == "mip":
        tf = TransferFunction(color=[(0, 0, 0, 0), (1, 1, 0.8, 0.6)], opacity=[(0, 1), (1, 1)])
    else:
        tf = TransferFunction(color=[(0, 0.2, 0.4, 1.0), (0.5, 1, 0.5, 0.2), (1, 1, 1, 1)],
                              opacity=[(0, 0), (0.2, 0), (1, 0.3)])
    dev_f, dev_s = Device(engine="fast"), Device(engine="sim")
    vol_f, vol_s = dev_f.load_volume(data, spacing=spacing, origin=origin), dev_s.load_volume(data, spacing=spacing,
                                                                                              origin=origin)
    cam = Camera.framing(vol_f.bounds, azimuth=float(rng.uniform(0, 360)), elevation=float(rng.uniform(-60, 60)),
                         parallel=parallel)
    lo, hi = tf.resolved_range(vol_f.scalar_range)
    dt = 0.5 * min(spacing)
    want = vtk_render(data, spacing, origin, cam, tf, lo, hi, mode, dt)
    kw = dict(mode=mode, transfer_function=tf, sample_distance=dt)
    got = {"reference": render_reference(data, cam, W, H, spacing=spacing, origin=origin, **kw),
           "fast": dev_f.render(vol_f, cam, W, H, **kw), "sim": dev_s.render(vol_s, cam, W, H, **kw)}
    scores = {k: psnr(v[..., :3], want) for k, v in got.items()}
    print(f"{mode} parallel={parallel}: PSNR vs VTK " + ", ".join(f"{k} {v:.1f} dB" for k, v in scores.items()))
    for k, v in scores.items():
        assert v >= BOUND_DB, f"{k} vs VTK {mode} parallel={parallel}: {v:.1f} dB < {BOUND_DB}; camera {cam}"
