"""Camera.framing(azimuth, elevation) and Camera.orbit turn the way vtkCamera.Azimuth and
Elevation turn (positive elevation raises the camera: --elevation -90 is the view from below,
not an upside-down front view), on random angles."""
import numpy as np
import pytest

import cube3

vtk = pytest.importorskip("vtk")


@pytest.mark.parametrize("trial", range(5))
def test_azimuth_and_elevation_are_vtks(trial):
    rng = np.random.default_rng()
    az, el = float(rng.uniform(-180, 180)), float(rng.uniform(-85, 85))
    bounds = (-1.0, 2.0, -0.5, 0.5, 0.0, 3.0)
    start = cube3.Camera.framing(bounds)
    c = vtk.vtkCamera()
    c.SetPosition(*start.position)
    c.SetFocalPoint(*start.focal_point)
    c.SetViewUp(*start.view_up)
    c.Azimuth(az)
    c.Elevation(el)
    c.OrthogonalizeViewUp()
    for ours in (cube3.Camera.framing(bounds, azimuth=az, elevation=el), start.orbit(az, el)):
        np.testing.assert_allclose(ours.position, c.GetPosition(), atol=1e-9)
        np.testing.assert_allclose(ours.view_up, c.GetViewUp(), atol=1e-9)


def test_elevation_90_looks_down():
    cam = cube3.Camera.framing((0, 1, 0, 1, 0, 1), elevation=89.0)
    assert cam.position[1] > cam.focal_point[1] + 1.0, "positive elevation puts the camera above"


@pytest.mark.parametrize("view", [None, "anterior", "posterior", "left", "right", "superior", "inferior"])
@pytest.mark.parametrize("parallel", [False, True])
def test_the_cli_camera_is_vtks_reset_camera_then_azimuth_elevation_roll_zoom(view, parallel):
    """--view, --azimuth, --elevation, --roll, --zoom (cube3_app.options.orbit_camera, what every
    command and the browser viewer use) against a real vtkRenderer.ResetCamera(bounds) and
    vtkCamera.Azimuth / Elevation / OrthogonalizeViewUp / Roll / Zoom, to 1e-9."""
    from cube3.camera import VIEWS
    from cube3_app.options import orbit_camera

    rng = np.random.default_rng()
    az, el, roll = float(rng.uniform(-180, 180)), float(rng.uniform(-80, 80)), float(rng.uniform(-180, 180))
    zoom = float(rng.uniform(0.5, 3.0))
    bounds = (-3.0, 2.0, 1.0, 4.5, -2.0, 7.0)
    ren = vtk.vtkRenderer()
    c = ren.GetActiveCamera()
    back, up = VIEWS[view] if view else ((0, 0, 1), (0, 1, 0))
    c.SetFocalPoint(0, 0, 0)
    c.SetPosition(*back)
    c.SetViewUp(*up)
    c.SetParallelProjection(parallel)
    ren.ResetCamera(*bounds)
    c.Azimuth(az)
    c.Elevation(el)
    c.OrthogonalizeViewUp()
    c.Roll(roll)
    c.Zoom(zoom)
    ours = orbit_camera(bounds, az, el, zoom, parallel, view=view, roll=roll)
    np.testing.assert_allclose(ours.focal_point, c.GetFocalPoint(), atol=1e-9)
    np.testing.assert_allclose(ours.position, c.GetPosition(), atol=1e-9)
    np.testing.assert_allclose(ours.view_up, c.GetViewUp(), atol=1e-9)
    np.testing.assert_allclose(ours.view_angle, c.GetViewAngle(), atol=1e-9)
    if parallel:
        np.testing.assert_allclose(ours.parallel_scale, c.GetParallelScale(), atol=1e-9)
