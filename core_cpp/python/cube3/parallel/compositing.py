"""Compositing partial images in visibility order, locally and by MPI direct send.

Why direct send: every rank owns a strip of image rows and receives that strip from every
other rank, then composites the fragments front to back with one pass. It works for any
rank count (binary swap needs a power of two), needs one round, and its message count N^2
is acceptable at the scale of a workstation or small cluster; docs/scaling.md models where
radix-k would take over.

Footprints: a brick covers only part of the image (its projected box). Each rank finds the
rectangle of its partial image that holds anything (its footprint), the ranks exchange
those rectangles, and only the part of a footprint inside a strip is sent to that strip's
owner and blended there. Outside its footprint a fragment is zero, which every combine rule
leaves unchanged, so the result is bit-identical to combining the full images while the
bytes moved and the pixels blended per rank fall with the brick's share of the image.
"""
from __future__ import annotations

import numpy as np

ADDITIVE = ("xray", "depth_cue")


def over(front: np.ndarray, back: np.ndarray) -> np.ndarray:
    """Premultiplied RGBA: front over back."""
    return front + (1.0 - front[..., 3:4]) * back


def combine(fragments: list, mode: str, extrema: list | None = None) -> np.ndarray:
    """Combine one pixel block's fragments, given front to back.

    composite/first_opaque: the over operator. xray/depth_cue: sums (clamped to 1 at the end;
    partial sums are saturated per brick as for the whole image: exact while the whole-ray
    sums stay below 1). mip/minip: `extrema` are the ranks' (u*, ., ., hit) images; each pixel
    takes the RGBA of the rank whose u* wins, the front-most of equal ones (their RGBA is
    equal, a function of u*). combine_regions() with every fragment covering the block.
    """
    h, w, c = fragments[0].shape
    if mode in ("mip", "minip"):
        assert extrema is not None and len(extrema) == len(fragments)
        fragments = [np.concatenate([f, e], axis=2) for f, e in zip(fragments, extrema, strict=True)]
    whole = (0, h, 0, w)
    return combine_regions((h, w), [(whole, f) for f in fragments], mode, c)


def strips(height: int, nranks: int) -> list[tuple[int, int]]:
    """Row ranges [r0, r1) of the image strip each rank composites."""
    edges = np.linspace(0, height, nranks + 1).round().astype(int)
    return [(int(edges[i]), int(edges[i + 1])) for i in range(nranks)]


Rect = tuple  # (y0, y1, x0, x1), half-open; empty when y0 >= y1 or x0 >= x1


def footprint(payload: np.ndarray) -> Rect:
    """The smallest rectangle of an (h, w, c) image outside which every value is zero."""
    mask = np.any(payload != 0, axis=2)
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return (0, 0, 0, 0)
    cols = np.flatnonzero(mask.any(axis=0))
    return (int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1)


def clip_rows(rect: Rect, r0: int, r1: int) -> Rect:
    """rect restricted to image rows [r0, r1), in the strip's own row numbering."""
    y0, y1, x0, x1 = rect
    y0, y1 = max(y0, r0), min(y1, r1)
    if y0 >= y1 or x0 >= x1:
        return (0, 0, 0, 0)
    return (y0 - r0, y1 - r0, x0, x1)


def rect_size(rect: Rect) -> int:
    y0, y1, x0, x1 = rect
    return max(0, y1 - y0) * max(0, x1 - x0)


def combine_regions(shape: tuple, pieces: list, mode: str, channels: int) -> np.ndarray:
    """Combine fragments given front to back, each zero outside its rectangle.

    `pieces` are (rect, values), `values` of shape (rect rows, rect columns, channels +
    extremum channels for mip/minip); the result has `shape` + (channels,), in the values'
    dtype. Equal, bit for bit, to combining the zero-padded full fragments: the same
    operations in the same order on every pixel a fragment covers, and outside it the
    identity (over with zero, a sum with zero, an extremum that did not hit).
    """
    h, w = shape
    c = channels
    dtype = pieces[0][1].dtype if pieces else np.dtype(np.float32)
    if mode in ("mip", "minip"):
        out = np.zeros((h, w, c), dtype)
        fill = -np.inf if mode == "mip" else np.inf
        best = np.full((h, w), fill)
        for (y0, y1, x0, x1), v in pieces:
            u = np.where(v[..., c + 3] > 0, v[..., c], fill)
            b = best[y0:y1, x0:x1]
            wins = u > b if mode == "mip" else u < b  # strict: the front-most of equal extrema
            out[y0:y1, x0:x1][wins] = v[..., :c][wins]
            b[wins] = u[wins]
        return out
    if mode in ADDITIVE:
        acc = np.zeros((h, w, c), dtype)
        for (y0, y1, x0, x1), v in pieces:
            acc[y0:y1, x0:x1] += v[..., :c]
        return np.minimum(acc, 1.0)
    acc = np.zeros((h, w, c), np.float64)
    for (y0, y1, x0, x1), v in pieces:
        a = acc[y0:y1, x0:x1]
        a[...] = over(a, v[..., :c].astype(np.float64))
    return acc.astype(dtype)


def direct_send(comm, image: np.ndarray, order: list[int], mode: str, extremum: np.ndarray | None = None,
                root: int = 0) -> np.ndarray | None:
    """Composite every rank's partial image; the result (on root only) equals combine() of all.

    The ranks exchange footprints (allgather), each sends the part of its footprint inside
    strip j to rank j (Alltoallv), composites its strip's pieces in `order` (front to back),
    and root gathers the strips (Gatherv).
    """
    from mpi4py import MPI

    n, me = comm.Get_size(), comm.Get_rank()
    h, w, c = image.shape
    rows = strips(h, n)
    payload = image if extremum is None else np.concatenate([image, extremum], axis=2)
    payload = np.ascontiguousarray(payload, dtype=np.float32)
    pc = payload.shape[2]
    rects = comm.allgather(footprint(payload))
    # What I send: for every strip j, my footprint's rows inside it.
    send_parts, send_counts = [], []
    for r0, r1 in rows:
        y0, y1, x0, x1 = clip_rows(rects[me], r0, r1)
        part = payload[r0 + y0:r0 + y1, x0:x1]
        send_parts.append(part.reshape(-1))
        send_counts.append(part.size)
    sendbuf = np.concatenate(send_parts) if send_parts else np.empty(0, np.float32)
    send_displs = np.concatenate([[0], np.cumsum(send_counts)[:-1]]).astype(int).tolist()
    # What I receive: every rank's footprint inside my strip.
    m0, m1 = rows[me]
    mine = [clip_rows(rects[r], m0, m1) for r in range(n)]
    recv_counts = [rect_size(q) * pc for q in mine]
    recv_displs = np.concatenate([[0], np.cumsum(recv_counts)[:-1]]).astype(int).tolist()
    recv = np.empty(int(sum(recv_counts)), np.float32)
    comm.Alltoallv([sendbuf, send_counts, send_displs, MPI.FLOAT],
                   [recv, recv_counts, recv_displs, MPI.FLOAT])
    pieces = []
    for r in order:
        if recv_counts[r]:
            y0, y1, x0, x1 = mine[r]
            v = recv[recv_displs[r]:recv_displs[r] + recv_counts[r]].reshape(y1 - y0, x1 - x0, pc)
            pieces.append((mine[r], v))
    strip = np.ascontiguousarray(combine_regions((m1 - m0, w), pieces, mode, c), dtype=np.float32)
    out = np.empty((h, w, c), dtype=np.float32) if me == root else None
    comm.Gatherv(strip, [out, [(r1 - r0) * w * c for r0, r1 in rows], [r0 * w * c for r0, _ in rows], MPI.FLOAT]
                 if out is not None else None, root=root)
    return out
