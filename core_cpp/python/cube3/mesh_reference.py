"""Float64 references for meshes: the exact image, and the ray-interval oracle of a sort.

Both cast the pixel rays of docs/conventions.md (cube3.reference.pixel_rays) through the
tetrahedra of the mesh's split (Mesh.tetrahedra(); the field is linear in each), and
are plain numpy, for test-sized meshes and images.

render_mesh_reference: along each ray the scalar is linear in every tetrahedron it
crosses; each such segment is cut where the normalised scalar crosses a point of the
transfer function, so that colour c and opacity a are linear on every piece. The
optical depth of tau = -ln(1 - a) (a capped at 1 - 1e-6, as on the device) is
integrated in closed form, the emission  int tau c exp(-int tau)  by 16-point
Gauss-Legendre on every piece (its integrand is smooth there), and the pieces and
segments are composited front to back. The quadrature error is far below 1e-9.

sort_violations: the ray-interval oracle. For every ray and every convex cell it
crosses, the cell's depth interval; two cells crossed in disjoint intervals must be
ordered back before front.
"""
from __future__ import annotations

import itertools

import numpy as np

from .camera import Camera
from .reference import pixel_rays
from .transfer_function import TransferFunction

A_MAX = 1.0 - 1e-6
_GX, _GW = np.polynomial.legendre.leggauss(16)
_GX = 0.5 * (_GX + 1.0)
_GW = 0.5 * _GW


def _candidates(points, tets, camera: Camera, width: int, height: int):
    """(ray index, tet index) pairs whose pixel bounding boxes overlap (conservative)."""
    d = camera.direction
    right = np.cross(d, camera.view_up)
    right /= np.linalg.norm(right)
    up = np.cross(right, d)
    e = points - np.asarray(camera.position)
    xe, ye, de = e @ right, e @ up, e @ d
    if camera.parallel_projection:
        sx, sy = xe / camera.parallel_scale, ye / camera.parallel_scale
        front = np.ones(len(points), bool)
    else:
        t = np.tan(np.radians(camera.view_angle) / 2.0)
        front = de > 1e-12
        safe = np.where(front, de, 1.0)
        sx, sy = xe / (safe * t), ye / (safe * t)
    aspect = width / height
    col = (sx / aspect + 1.0) * width / 2.0 - 0.5
    row = (1.0 - sy) * height / 2.0 - 0.5
    tc, tr, tf = col[tets], row[tets], front[tets].all(axis=1)
    j0 = np.where(tf, np.floor(tc.min(axis=1)) - 1, 0).clip(0, width - 1).astype(np.int64)
    j1 = np.where(tf, np.ceil(tc.max(axis=1)) + 1, width - 1).clip(0, width - 1).astype(np.int64)
    i0 = np.where(tf, np.floor(tr.min(axis=1)) - 1, 0).clip(0, height - 1).astype(np.int64)
    i1 = np.where(tf, np.ceil(tr.max(axis=1)) + 1, height - 1).clip(0, height - 1).astype(np.int64)
    nx = j1 - j0 + 1
    ny = i1 - i0 + 1
    ok = (tc.max(axis=1) >= -1) & (tc.min(axis=1) <= width) & (tr.max(axis=1) >= -1) & (tr.min(axis=1) <= height)
    ok |= ~tf
    cnt = np.where(ok, nx * ny, 0)
    tet = np.repeat(np.arange(len(tets)), cnt)
    k = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    rr = i0[tet] + k // nx[tet]
    cc = j0[tet] + k % nx[tet]
    return rr * width + cc, tet


def _ray_tet(origins, dirs, points, scalars, tets, rays, tet):
    """Entry/exit t (t >= 0) of rays[i] through tet[i] and the scalar there; rows that miss dropped."""
    P = points[tets[tet]]  # (m, 4, 3)
    o, dv = origins[rays], dirs[rays]
    t0 = np.zeros(len(tet))
    t1 = np.full(len(tet), np.inf)
    faces = ((1, 2, 3, 0), (0, 2, 3, 1), (0, 1, 3, 2), (0, 1, 2, 3))
    hit = np.ones(len(tet), bool)
    for a, b, c, opp in faces:
        n = np.cross(P[:, b] - P[:, a], P[:, c] - P[:, a])
        off = -np.einsum("ij,ij->i", n, P[:, a])
        flip = np.einsum("ij,ij->i", n, P[:, opp]) + off > 0  # make n point outward
        n = np.where(flip[:, None], -n, n)
        off = np.where(flip, -off, off)
        den = np.einsum("ij,ij->i", n, dv)
        num = -(np.einsum("ij,ij->i", n, o) + off)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = num / den
        t0 = np.where(den < 0, np.maximum(t0, tt), t0)
        t1 = np.where(den > 0, np.minimum(t1, tt), t1)
        hit &= ~((den == 0) & (num < 0))
        # A ray inside the face's plane runs along the face, which the cell across it would
        # count too: of the two cells, the one whose outward normal has its first non-zero
        # component positive owns it (the normals of a shared face are opposite).
        first = np.where(n[:, 0] != 0, n[:, 0], np.where(n[:, 1] != 0, n[:, 1], n[:, 2]))
        hit &= ~((den == 0) & (num == 0) & (first < 0))
    hit &= t1 > t0
    # Scalar: linear in the tetrahedron (barycentric gradient).
    M = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]], axis=1)  # (m, 3, 3)
    S = scalars[tets[tet]]
    ds = np.stack([S[:, 1] - S[:, 0], S[:, 2] - S[:, 0], S[:, 3] - S[:, 0]], axis=1)
    det = np.linalg.det(M)
    hit &= np.abs(det) > 1e-300
    keep = np.flatnonzero(hit)
    g = np.linalg.solve(M[keep], ds[keep][..., None])[..., 0]
    base = S[keep, 0] - np.einsum("ij,ij->i", g, P[keep, 0])
    q0 = o[keep] + t0[keep, None] * dv[keep]
    q1 = o[keep] + t1[keep, None] * dv[keep]
    s0 = np.einsum("ij,ij->i", g, q0) + base
    s1 = np.einsum("ij,ij->i", g, q1) + base
    return rays[keep], tet[keep], t0[keep], t1[keep], s0, s1


def ray_segments(mesh, camera: Camera, width: int, height: int, chunk: int = 400_000):
    """All (ray, tet, t0, t1, s0, s1) of the pixel rays through the split's tetrahedra."""
    points, scalars, tets, _ = mesh.tetrahedra()
    origins, dirs = pixel_rays(camera, width, height)
    origins, dirs = origins.reshape(-1, 3), dirs.reshape(-1, 3)
    rays, tet = _candidates(points, tets, camera, width, height)
    parts = [_ray_tet(origins, dirs, points, scalars, tets, rays[i:i + chunk], tet[i:i + chunk])
             for i in range(0, len(rays), chunk)]
    return [np.concatenate(x) for x in zip(*parts, strict=True)] if parts else [np.zeros(0)] * 6


def _piece_depth(wa, wb, lw, frac):
    """Optical depth from the start of a piece (transparency wa to wb, linear; world length lw)
    to a fraction of it, in closed form."""
    w = wa + (wb - wa) * frac
    m = wb - wa
    small = np.abs(m) < 1e-6

    def hw(v):
        return v * np.log(v) - v

    with np.errstate(divide="ignore", invalid="ignore"):
        exact = (hw(wa) - hw(w)) / np.where(small, 1.0, m)
    mid = -np.log(0.5 * (wa + w))
    return lw * np.where(small, mid * frac, exact)


def _segment_optics(L, u0, u1, tf: TransferFunction):
    """Premultiplied emission (n, 3) and transparency (n,) of segments of length L whose
    normalised scalar goes linearly from u0 to u1."""
    xs = np.unique(np.concatenate([tf.color[:, 0], tf.opacity[:, 0], [0.0, 1.0]]))
    du = u1 - u0
    with np.errstate(divide="ignore", invalid="ignore"):
        cut = (xs[None, :] - u0[:, None]) / du[:, None]
    cut = np.where(np.isfinite(cut), cut, 0.0).clip(0.0, 1.0)
    br = np.sort(np.concatenate([np.zeros((len(L), 1)), cut, np.ones((len(L), 1))], axis=1), axis=1)
    emis = np.zeros((len(L), 3))
    trans = np.ones(len(L))
    for k in range(br.shape[1] - 1):
        xa, xb = br[:, k], br[:, k + 1]
        h = xb - xa
        ua = np.clip(u0 + xa * du, 0, 1)
        ub = np.clip(u0 + xb * du, 0, 1)
        wa = 1.0 - np.minimum(tf.eval(ua)[1], A_MAX)
        wb = 1.0 - np.minimum(tf.eval(ub)[1], A_MAX)
        lw = L * h  # world length of the piece
        e = np.zeros((len(L), 3))
        for gx, gw in zip(_GX, _GW, strict=True):
            u = np.clip(u0 + (xa + gx * h) * du, 0, 1)
            rgb, a = tf.eval(u)
            tau = -np.log1p(-np.minimum(a, A_MAX))
            e += (gw * lw * tau * np.exp(-_piece_depth(wa, wb, lw, gx)))[:, None] * rgb
        emis += trans[:, None] * e
        trans = trans * np.exp(-_piece_depth(wa, wb, lw, 1.0))
    return emis, trans


def render_mesh_reference(mesh, camera: Camera, width: int, height: int,
                          transfer_function: TransferFunction | None = None) -> np.ndarray:
    """The exact image: (height, width, 4) float64 premultiplied RGBA."""
    tf = transfer_function if transfer_function is not None else TransferFunction()
    lo, hi = tf.resolved_range(mesh.scalar_range)
    rays, _, t0, t1, s0, s1 = ray_segments(mesh, camera, width, height)
    img = np.zeros((height * width, 4))
    if len(rays) == 0:
        return img.reshape(height, width, 4)
    emis, trans = _segment_optics(t1 - t0, (s0 - lo) / (hi - lo), (s1 - lo) / (hi - lo), tf)
    order = np.lexsort((t0, rays))
    rays, emis, trans = rays[order], emis[order], trans[order]
    logt = np.log(np.maximum(trans, 1e-300))
    csum = np.cumsum(logt)
    start = np.r_[0, np.flatnonzero(np.diff(rays)) + 1]
    first = np.repeat(start, np.diff(np.r_[start, len(rays)]))
    before = csum - logt - (csum[first] - logt[first])  # log transparency in front of each segment
    w = np.exp(before)
    np.add.at(img[:, :3], rays, w[:, None] * emis)
    np.add.at(img[:, 3], rays, w * (1.0 - trans))
    return img.reshape(height, width, 4)


def cell_intervals(mesh, camera: Camera, width: int, height: int):
    """(ray, cell, t0, t1): the depth interval of every convex cell on every pixel ray."""
    _, _, _, offs = mesh.tetrahedra()
    rays, tet, t0, t1, _, _ = ray_segments(mesh, camera, width, height)
    cell = np.searchsorted(offs, tet, side="right") - 1
    key = rays.astype(np.int64) * (len(offs) + 1) + cell
    uk, inv = np.unique(key, return_inverse=True)
    a = np.full(len(uk), np.inf)
    b = np.full(len(uk), -np.inf)
    np.minimum.at(a, inv, t0)
    np.maximum.at(b, inv, t1)
    return uk // (len(offs) + 1), uk % (len(offs) + 1), a, b


def sort_violations(mesh, camera: Camera, order, width: int = 48, height: int = 48, eps: float | None = None):
    """The ray-interval oracle: pairs (front cell, back cell, ray) where the front cell,
    crossed by the ray wholly before the back one (by more than eps), comes first in
    the back-to-front `order`. Returns (count, up to 10 examples)."""
    order = np.asarray(order)
    pos = np.full(mesh.n_cells, -1, np.int64)
    pos[order] = np.arange(len(order))
    b = mesh.bounds
    if eps is None:
        eps = 1e-7 * float(np.linalg.norm([b[1] - b[0], b[3] - b[2], b[5] - b[4]]))
    rays, cells, t0, t1 = cell_intervals(mesh, camera, width, height)
    count = 0
    examples: list[tuple[int, int, int]] = []
    bounds = np.r_[0, np.flatnonzero(np.diff(rays)) + 1, len(rays)]
    for s, e in itertools.pairwise(bounds):
        c, a, z = cells[s:e], t0[s:e], t1[s:e]
        bad = (z[:, None] < a[None, :] - eps) & (pos[c][:, None] < pos[c][None, :])
        n = int(bad.sum())
        if n:
            count += n
            for i, j in np.argwhere(bad)[: max(0, 10 - len(examples))]:
                examples.append((int(c[i]), int(c[j]), int(rays[s])))
    return count, examples


def centroid_order(mesh, camera: Camera) -> np.ndarray:
    """Back to front by cell-centre depth along the view direction (vtkCellCenterDepthSort's rule)."""
    points, _, tets, offs = mesh.tetrahedra()
    cent = np.zeros((mesh.n_cells, 3))
    # Cell centre: the mean of its tetrahedra's centroids (the centroid, for a tetrahedron).
    counts = np.diff(offs)
    tc = points[tets].mean(axis=1)
    np.add.at(cent, np.repeat(np.arange(mesh.n_cells), counts), tc)
    cent /= counts[:, None]
    if camera.parallel_projection:
        depth = (cent - np.asarray(camera.position)) @ camera.direction
    else:
        depth = np.linalg.norm(cent - np.asarray(camera.position), axis=1)
    return np.argsort(-depth, kind="stable")
