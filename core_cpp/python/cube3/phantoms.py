"""Built-in test objects: a 3D Shepp-Logan head in a patient frame (the server's default
dataset, so that turning it shows), plain numpy."""
from __future__ import annotations

import math

import numpy as np

# The ellipsoids of the 3D Shepp-Logan head (Kak & Slaney, as MATLAB's phantom3d): (value added,
# semi-axes a b c, centre x y z, Euler angles phi theta psi in degrees) in a [-1, 1]^3 head frame:
# x the patient's right, y anterior, z superior (the 2D phantom's top, +y, is anterior in an
# axial slice), so the grid is RAS as it stands. The values are chosen for volume rendering,
# not the CT-like originals (an opaque skull of 1.0 around a brain of 0.2 shows an egg): skull
# 0.45, brain 0.15, ventricles 0, the smaller structures 1.0, so that they show through the skull.
SHEPP_LOGAN = (
    (0.45, 0.69, 0.92, 0.81, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),           # skull
    (-0.3, 0.6624, 0.874, 0.78, 0.0, -0.0184, 0.0, 0.0, 0.0, 0.0),   # brain
    (-0.15, 0.11, 0.31, 0.22, 0.22, 0.0, 0.0, -18.0, 0.0, 10.0),      # ventricles
    (-0.15, 0.16, 0.41, 0.28, -0.22, 0.0, 0.0, 18.0, 0.0, 10.0),
    (0.85, 0.21, 0.25, 0.41, 0.0, 0.35, -0.15, 0.0, 0.0, 0.0),        # anterior, below the centre
    (0.85, 0.046, 0.046, 0.05, 0.0, 0.1, 0.25, 0.0, 0.0, 0.0),
    (0.85, 0.046, 0.046, 0.05, 0.0, -0.1, 0.25, 0.0, 0.0, 0.0),
    (0.85, 0.046, 0.023, 0.05, -0.08, -0.605, 0.0, 0.0, 0.0, 0.0),    # three small ones, posterior
    (0.85, 0.023, 0.023, 0.02, 0.0, -0.606, 0.0, 0.0, 0.0, 0.0),
    (0.85, 0.023, 0.046, 0.02, 0.06, -0.605, 0.0, 0.0, 0.0, 0.0),
)
HEAD_SIDE_MM = 200.0  # the phantom's [-1, 1] spans 200 mm, a head's size


def _euler(phi: float, theta: float, psi: float) -> np.ndarray:
    p, t, s = (math.radians(v) for v in (phi, theta, psi))
    cp, sp, ct, st, cs, ss = math.cos(p), math.sin(p), math.cos(t), math.sin(t), math.cos(s), math.sin(s)
    return np.array([[cs * cp - ct * sp * ss, cs * sp + ct * cp * ss, ss * st],
                     [-ss * cp - ct * sp * cs, -ss * sp + ct * cp * cs, cs * st],
                     [st * sp, -st * cp, ct]])


def shepp_logan(n: int = 128) -> np.ndarray:
    """(n, n, n) float32 in 0..1, (nz, ny, nx) in RAS voxel order (x right, y anterior, z superior)."""
    c = np.linspace(-1.0, 1.0, n)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    pts = np.stack([x.ravel(), y.ravel(), z.ravel()])
    out = np.zeros(pts.shape[1])
    for value, a, b, cc, x0, y0, z0, phi, theta, psi in SHEPP_LOGAN:
        q = _euler(phi, theta, psi) @ pts
        inside = ((q[0] - x0) / a) ** 2 + ((q[1] - y0) / b) ** 2 + ((q[2] - z0) / cc) ** 2 <= 1.0
        out[inside] += value
    vol = np.clip(out, 0.0, 1.0).reshape(n, n, n)
    return _smooth(vol).astype(np.float32)


def _smooth(vol: np.ndarray, sigma: float = 0.8) -> np.ndarray:
    """A separable Gaussian blur (sigma in voxels): edges one voxel soft, so renders show
    surfaces, not the voxel staircase of hard-edged ellipsoids."""
    r = max(1, int(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    for axis in range(3):
        vol = np.apply_along_axis(lambda line: np.convolve(line, k, mode="same"), axis, vol)
    return vol


def head_geometry(n: int = 128) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """(spacing, origin) in mm of shepp_logan(n): centred on the world origin, RAS."""
    s = HEAD_SIDE_MM / (n - 1)
    o = -HEAD_SIDE_MM / 2
    return (s, s, s), (o, o, o)
