"""The float64 reference ray caster: docs/conventions.md as obvious numpy code.

It is the oracle every engine is tested against, so it favours clarity over speed:
all rays advance together one sample at a time. Fine for test-sized volumes and images.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from .camera import Camera
from .device import MODES, Shading, check_volume_array, parse_clip_planes
from .orientation import direction_matrix, is_identity, rigid_and_shear
from .transfer_function import TransferFunction


def pixel_rays(camera: Camera, width: int, height: int):
    """Origins and unit directions, each (height, width, 3), of VTK's camera."""
    d = camera.direction
    right = np.cross(d, camera.view_up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    j = np.arange(width) + 0.5
    i = np.arange(height) + 0.5
    sx = (2.0 * j / width - 1.0) * (width / height)
    sy = 1.0 - 2.0 * i / height
    SX, SY = np.meshgrid(sx, sy)
    offs = SX[..., None] * right + SY[..., None] * up
    if camera.parallel_projection:
        origins = np.asarray(camera.position) + camera.parallel_scale * offs
        dirs = np.broadcast_to(d, origins.shape).copy()
    else:
        t = np.tan(np.radians(camera.view_angle) / 2.0)
        dirs = d + t * offs
        dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
        origins = np.broadcast_to(np.asarray(camera.position, dtype=np.float64), dirs.shape).copy()
    return origins, dirs


def box_interval(origins, dirs, lo, hi, tol=0.0):
    """Entry and exit t of each ray through the closed box [lo, hi] (t0 > t1 where missed).

    A ray parallel to a face is inside when within tol of it (pixel centres exactly on a face).
    A ray that misses an edge or a corner by a gap t0 - t1 <= min(max_a tol_a / |d_a|,
    1e-6 (1 + |t0|)) grazes it: t1 = t0, one sample there. This is the engines' rule, word for
    word (cube3::intersect_box, core_cpp/src/view/camera.cpp, which every C++ caster uses); without
    it a ray passing 1e-7 of a voxel outside an edge had one full sample in every engine and none
    here (tests/test_reference_agreement.py::test_ray_grazing_an_edge_has_the_engines_sample)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (lo - origins) / dirs  # divided, as intersect_box does (not times 1 / d: one rounding)
        tb = (hi - origins) / dirs
    tmin = np.minimum(ta, tb)
    tmax = np.maximum(ta, tb)
    # Axis-parallel rays: inside the slab means unbounded, outside means missed.
    par = dirs == 0
    inside = (origins >= lo - tol) & (origins <= hi + tol)
    tmin = np.where(par, np.where(inside, -np.inf, np.inf), tmin)
    tmax = np.where(par, np.where(inside, np.inf, -np.inf), tmax)
    t0, t1 = tmin.max(axis=-1), tmax.min(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        limit = (np.broadcast_to(tol, np.shape(dirs)) / np.maximum(np.abs(dirs), 1e-300)).max(axis=-1)
        gap = t0 - t1
        graze = np.isfinite(gap) & (gap > 0) & (gap <= np.minimum(limit, 1e-6 * (1.0 + np.abs(t0))))
    return t0, np.where(graze, t0, t1)


class Samples(Protocol):
    """What Field reads its normalised voxels from: indexed like a (nz, ny, nx) float64 array."""

    def __getitem__(self, index) -> np.ndarray: ...


class Field:
    """Tri-linear field of (v - lo) / (hi - lo) over a (nz, ny, nx) array, clamped to the box."""

    def __init__(self, data: np.ndarray, spacing, origin, lo: float, hi: float):
        self.u: Samples = (data.astype(np.float64) - lo) / (hi - lo)
        self.spacing = np.asarray(spacing, dtype=np.float64)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.n = np.array(data.shape[::-1])  # (nx, ny, nz)

    def __call__(self, p: np.ndarray) -> np.ndarray:
        g = (p - self.origin) / self.spacing
        g = np.clip(g, 0.0, self.n - 1)
        i0 = np.minimum(np.floor(g).astype(np.int64), np.maximum(self.n - 2, 0))
        f = g - i0
        i1 = np.minimum(i0 + 1, self.n - 1)
        out = np.zeros(f.shape[:-1])
        for dx in (0, 1):
            wx = f[..., 0] if dx else 1.0 - f[..., 0]
            ix = i1[..., 0] if dx else i0[..., 0]
            for dy in (0, 1):
                wy = f[..., 1] if dy else 1.0 - f[..., 1]
                iy = i1[..., 1] if dy else i0[..., 1]
                for dz in (0, 1):
                    wz = f[..., 2] if dz else 1.0 - f[..., 2]
                    iz = i1[..., 2] if dz else i0[..., 2]
                    out = out + wx * wy * wz * self.u[iz, iy, ix]
        return out

    def gradient(self, p: np.ndarray) -> np.ndarray:
        g = np.empty(p.shape)
        for a in range(3):
            e = np.zeros(3)
            e[a] = self.spacing[a]
            g[..., a] = (self(p + e) - self(p - e)) / (2.0 * self.spacing[a])
        return g


def _table2d(tf: TransferFunction, u, gn):
    t = tf.table2d
    ng, nv = t.shape[:2]
    fv = np.clip(u, 0, 1) * (nv - 1)
    fg = np.clip(gn, 0, 1) * (ng - 1)
    v0 = np.minimum(fv.astype(np.int64), nv - 2)
    g0 = np.minimum(fg.astype(np.int64), ng - 2)
    wv = (fv - v0)[..., None]
    wg = (fg - g0)[..., None]
    a0 = t[g0, v0] * (1 - wv) + t[g0, v0 + 1] * wv
    a1 = t[g0 + 1, v0] * (1 - wv) + t[g0 + 1, v0 + 1] * wv
    out = a0 * (1 - wg) + a1 * wg
    return out[..., :3], out[..., 3]


def render_reference(data: np.ndarray, camera: Camera, width: int, height: int, *, spacing=(1, 1, 1),
                     origin=(0, 0, 0), mode: str = "composite", transfer_function: TransferFunction | None = None,
                     scalar_range=None, shading: bool | Shading = False, clip_planes=(),
                     sample_distance: float | None = None, depth_cue_weight: float = 0.99,
                     opaque_threshold: float = 0.5, sample_box=None, region=None,
                     output: str = "rgba", field: type[Field] = Field, direction=None) -> np.ndarray:
    """Render (height, width, 4) float64 premultiplied RGBA exactly as docs/conventions.md says.

    sample_box = (lo, hi) places the samples as for a volume filling that box (default: this
    data's box), and region = (lo, hi) keeps only samples with lo <= p < hi: together they
    render one brick of a larger volume on the whole volume's sample lattice (sort-last).
    output="extremum" (mip/minip only) returns (u*, u*, u*, 1) where a ray has samples, so
    partial images of bricks can be combined by max/min before the transfer function.
    direction: the volume's 3x3 direction matrix (cube3.orientation; voxel (i, j, k) at
    origin + direction @ (spacing * (i, j, k)), its axes at right angles or not): each world ray
    is mapped by the inverse of that affine map into the volume's grid frame, where the volume
    is axis-aligned with this spacing (sample_box and region are in that frame); samples stay
    dt apart in world distance, gradients are mapped back to world space for shading.
    """
    if output not in ("rgba", "extremum") or (output == "extremum" and mode not in ("mip", "minip")):
        raise ValueError(f"output = {output!r} must be 'rgba', or 'extremum' with mode mip/minip")
    data = check_volume_array(data)
    if mode not in MODES:
        raise ValueError(f"mode = {mode!r} is not one of {MODES}")
    tf = transfer_function or TransferFunction()
    if scalar_range is None:
        scalar_range = (float(data.min()), float(data.max()))
    lo, hi = tf.resolved_range(scalar_range)
    sh = shading if isinstance(shading, Shading) else (Shading() if shading else None)
    spacing = np.asarray(spacing, dtype=np.float64)
    origin = np.asarray(origin, dtype=np.float64)
    # An oriented volume is sampled in its grid frame: world point p is M p there, M = D^-1 with
    # D's unit columns (D^T when D is orthonormal), so its origin there is M origin. Rays keep
    # their world parameter t (directions M d are not unit), so samples stay dt apart in world
    # distance; a grid-frame gradient g is the world gradient M^T g.
    M = N = None
    if not is_identity(direction):
        q, r = rigid_and_shear(direction_matrix(direction))
        M = q.T if r is None else np.linalg.solve(r, q.T)
        N = M if r is None else np.linalg.inv(M).T  # maps plane normals: M^-T
        origin = M @ origin
    f = field(data, spacing, origin, lo, hi)  # a subclass may read the voxels lazily (cube3_bench.volume)

    def gradient(p):
        g = f.gradient(p)
        return g if M is None else g @ M

    dt = float(sample_distance) if sample_distance else float(spacing.min())
    planes = parse_clip_planes(clip_planes)

    o, d = pixel_rays(camera, width, height)
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    L = -camera.direction
    if M is not None:  # each world ray and clip plane into the volume's grid frame (row vectors)
        o, d = o @ M.T, d @ M.T
        planes = [(M @ np.asarray(po), N @ np.asarray(pn)) for po, pn in planes]
    box_lo, box_hi = origin, origin + spacing * (np.array(data.shape[::-1]) - 1)
    if sample_box is not None:
        box_lo, box_hi = (np.asarray(b, dtype=np.float64) for b in sample_box)
    t0, t1 = box_interval(o, d, box_lo, box_hi, tol=1e-6 * spacing)
    t0 = np.maximum(t0, 0.0)
    hit = t1 >= t0
    nsamp = np.zeros(len(t0), dtype=np.int64)
    nsamp[hit] = np.floor((t1[hit] - t0[hit]) / dt + 1e-9).astype(np.int64) + 1

    n = o.shape[0]
    C = np.zeros((n, 3))
    A = np.zeros(n)
    best = np.full(n, np.nan)
    done = np.zeros(n, dtype=bool)
    for k in range(int(nsamp.max()) if n else 0):
        active = (k < nsamp) & ~done
        if not active.any():
            break
        idx = np.nonzero(active)[0]
        p = o[idx] + (t0[idx] + k * dt)[:, None] * d[idx]
        keep = np.ones(len(idx), dtype=bool)
        for po, pn in planes:
            keep &= (p - po) @ np.asarray(pn) >= 0
        if region is not None:
            keep &= np.all((p >= region[0]) & (p < region[1]), axis=1)
        idx, p = idx[keep], p[keep]
        if not len(idx):
            continue
        u = np.clip(f(p), 0.0, 1.0)
        if mode in ("mip", "minip"):
            cur = best[idx]
            better = np.isnan(cur) | ((u > cur) if mode == "mip" else (u < cur))
            best[idx] = np.where(better, u, cur)
            continue
        if tf.table2d is not None:
            rgb, a = _table2d(tf, u, np.linalg.norm(gradient(p), axis=-1) / tf.gradient_max)
        else:
            rgb, a = tf.eval(u)
        if mode == "first_opaque":
            sel = a >= opaque_threshold
            idx, p, rgb = idx[sel], p[sel], rgb[sel]
            if sh is not None and len(idx):
                rgb = _shade(gradient(p), rgb, L, sh)
            C[idx] = rgb
            A[idx] = 1.0
            done[idx] = True
            continue
        alpha = 1.0 - (1.0 - a) ** dt
        if mode == "composite":
            if sh is not None:
                rgb = _shade(gradient(p), rgb, L, sh)
            w = (1.0 - A[idx]) * alpha
            C[idx] += w[:, None] * rgb
            A[idx] += w
        else:
            w = np.ones(len(idx)) if mode == "xray" else depth_cue_weight ** (k * dt)
            C[idx] += (w * alpha)[:, None] * rgb
            A[idx] += w * alpha
    if output == "extremum":
        ok = ~np.isnan(best)
        C[ok] = best[ok, None]
        A[ok] = 1.0
    elif mode in ("mip", "minip"):
        ok = ~np.isnan(best)
        rgb, a = tf.eval(best[ok])
        C[ok] = rgb * a[:, None]
        A[ok] = a
    out = np.concatenate([np.minimum(C, 1.0), np.minimum(A, 1.0)[:, None]], axis=1)
    return out.reshape(height, width, 4)


def _shade(g, rgb, L, sh: Shading):
    """Headlight Phong of colours rgb at samples whose world gradients are g (light L, world)."""
    gm = np.linalg.norm(g, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        nl = np.abs((g @ L) / gm)
    nl = np.where(gm > 0, nl, 0.0)
    spec = np.where(gm > 0, nl ** sh.specular_power, 0.0)
    return np.clip(rgb * (sh.ambient + sh.diffuse * nl)[:, None] + (sh.specular * spec)[:, None], 0.0, 1.0)


def psnr(a: np.ndarray, b: np.ndarray, peak: float = 1.0) -> float:
    """PSNR in dB between two images (inf when equal)."""
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(peak * peak / mse)
