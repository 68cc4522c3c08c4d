"""Compositing partial images in visibility order, locally and by MPI direct send.

Why direct send: every rank owns a strip of image rows and receives that strip from every
other rank, then composites the fragments front to back with one pass. It works for any
rank count (binary swap needs a power of two), moves (N-1)/N of an image per rank, which
at N <= 64 costs no more than binary swap's log2(N) rounds, and its message count N^2 is
acceptable at that scale; docs/scaling.md models where radix-k would take over.
"""
from __future__ import annotations

import numpy as np

ADDITIVE = ("xray", "depth_cue")


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA: front over back."""
    return front + (1.0 - front[..., 3:4]) * back


def combine(fragments: list, mode: str, extrema: list | None = None) -> np.ndarray:
    """Combine one pixel block's fragments, given front to back.

    composite/first_opaque: the over operator. xray/depth_cue: sums (clamped to 1 at the end).
    mip/minip: `extrema` are the ranks' (u*, ., ., hit) images; each pixel takes the RGBA of
    the rank whose u* wins (ties give equal RGBA since it is a function of u*).
    """
    if mode in ("mip", "minip"):
        assert extrema is not None and len(extrema) == len(fragments)
        u = np.stack([e[..., 0] for e in extrema])
        hit = np.stack([e[..., 3] > 0 for e in extrema])
        fill = -np.inf if mode == "mip" else np.inf
        u = np.where(hit, u, fill)
        pick = np.argmax(u, axis=0) if mode == "mip" else np.argmin(u, axis=0)
        stack = np.stack(fragments)
        out = np.take_along_axis(stack, pick[None, ..., None], axis=0)[0]
        return np.where(hit.any(axis=0)[..., None], out, 0.0).astype(fragments[0].dtype)
    if mode in ADDITIVE:
        # Partial sums are saturated at 1 per brick as for the whole image; exact while the
        # whole-ray sums stay below 1.
        return np.minimum(np.sum(fragments, axis=0), 1.0).astype(fragments[0].dtype)
    acc = fragments[0].astype(np.float64)
    for f in fragments[1:]:
        acc = over(acc, f.astype(np.float64))
    return acc.astype(fragments[0].dtype)


def strips(height: int, nranks: int) -> list[tuple[int, int]]:
    """Row ranges [r0, r1) of the image strip each rank composites."""
    edges = np.linspace(0, height, nranks + 1).round().astype(int)
    return [(int(edges[i]), int(edges[i + 1])) for i in range(nranks)]


def direct_send(comm, image: np.ndarray, order: list[int], mode: str, extremum: np.ndarray | None = None,
                root: int = 0) -> np.ndarray | None:
    """Composite every rank's partial image; the result (on root only) equals combine() of all.

    Each rank sends strip j of its image to rank j (Alltoallv), composites the strip's
    fragments in `order` (front to back), and root gathers the strips (Gatherv).
    """
    from mpi4py import MPI

    n = comm.Get_size()
    h, w, c = image.shape
    rows = strips(h, n)
    payload = image if extremum is None else np.concatenate([image, extremum], axis=2)
    pc = payload.shape[2]
    payload = np.ascontiguousarray(payload, dtype=np.float32)
    counts = [(r1 - r0) * w * pc for r0, r1 in rows]
    displs = [r0 * w * pc for r0, _ in rows]
    mine = rows[comm.Get_rank()]
    mine_count = (mine[1] - mine[0]) * w * pc
    recv = np.empty(n * mine_count, dtype=np.float32)
    comm.Alltoallv([payload, counts, displs, MPI.FLOAT],
                   [recv, [mine_count] * n, [i * mine_count for i in range(n)], MPI.FLOAT])
    pieces = recv.reshape(n, mine[1] - mine[0], w, pc)
    frags = [pieces[r, ..., :c] for r in order]
    ext = [pieces[r, ..., c:] for r in order] if extremum is not None else None
    strip = np.ascontiguousarray(combine(frags, mode, ext), dtype=np.float32)
    out = np.empty((h, w, c), dtype=np.float32) if comm.Get_rank() == root else None
    comm.Gatherv(strip, [out, [(r1 - r0) * w * c for r0, r1 in rows], [r0 * w * c for r0, _ in rows], MPI.FLOAT]
                 if out is not None else None, root=root)
    return out
