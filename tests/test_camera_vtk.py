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
