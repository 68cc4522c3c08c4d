"""Oriented volumes: a direction matrix beside origin and spacing, as ITK and vtkImageData keep.

A voxel at index (i, j, k) sits at world point   p = origin + D @ (spacing * (i, j, k)),
D a 3x3 matrix whose columns are the unit world directions of the x, y and z index axes: a
rotation, a rotation and a mirror when det D < 0, or, for a sheared grid (a CT gantry tilt, a
sheared NIfTI sform), axes that do not meet at right angles. World space is RAS for patient
data, as in 3D Slicer: +x towards the patient's right, +y anterior, +z superior; readers
convert LPS formats (DICOM, NRRD in an LPS space, MetaImage) to it (docs/conventions.md).

The device renders an oriented volume without resampling. D = Q R (QR, R upper triangular with
a positive diagonal): the camera is taken into the volume's own frame by Q^T, a rigid motion
that keeps every distance (a mirrored Q mirrors the image back); in that frame the volume is
axis-aligned unless R is not the identity, and then the engines map every ray by R^-1 into the
volume's grid frame (RenderParams.unshear), with samples still a world distance apart and
normals mapped back by R^-T. The float64 reference maps each world ray straight into index
space (cube3.reference), so the two are tested against each other.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .camera import Camera

IDENTITY = np.eye(3)
ORTHONORMAL_TOL = 1e-4  # largest |D^T D - I| entry taken as orthonormal (files store directions in ~7 digits)
MIN_AXIS_ANGLE = 15.0  # degrees: axes closer than this (or to each other's plane) are refused as degenerate

# The patient frame of world space, for data that has one (cube3.io's VolumeFile.patient_frame).
PATIENT_FRAME = "RAS"


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def direction_matrix(value, name: str = "direction") -> np.ndarray:
    """A checked direction: 9 numbers (row-major) or a 3x3 with unit columns (float64).

    Axes at right angles to ORTHONORMAL_TOL are returned as the nearest exactly orthonormal
    matrix, so rendering with it is a rigid motion. Other axes (a sheared grid) are kept as
    given, unless two of them meet at less than MIN_AXIS_ANGLE degrees or one is that close to
    the plane of the other two (a degenerate grid): refused naming the angle. Axes of other
    than unit length are refused too (the voxel size belongs in spacing).
    """
    if value is None:
        return IDENTITY.copy()
    try:
        d = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not 9 numbers") from None
    if d.size != 9:
        raise ValueError(f"{name} has {d.size} numbers; a direction matrix has 9 (3x3, row-major)")
    d = d.reshape(3, 3)
    if not np.all(np.isfinite(d)):
        raise ValueError(f"{name} = {d.tolist()} is not finite")
    lengths = np.linalg.norm(d, axis=0)
    for a in range(3):
        if abs(lengths[a] - 1.0) > ORTHONORMAL_TOL:
            raise ValueError(f"{name}: the direction of axis {'xyz'[a]} {tuple(d[:, a].tolist())} has length "
                             f"{lengths[a]:.6g}, not 1 (the voxel size belongs in spacing)")
    gram = d.T @ d
    if np.max(np.abs(gram - IDENTITY)) <= ORTHONORMAL_TOL:
        u, _, vt = np.linalg.svd(d)
        return u @ vt
    d = d / lengths
    for a, b in ((0, 1), (0, 2), (1, 2)):
        angle = _angle(d[:, a], d[:, b])
        if min(angle, 180.0 - angle) < MIN_AXIS_ANGLE:
            raise ValueError(f"{name}: axes {'xyz'[a]} and {'xyz'[b]} meet at {angle:.3f} degrees: a grid this "
                             f"sheared (under {MIN_AXIS_ANGLE:g} degrees) is degenerate")
    for a in range(3):
        b, c = (x for x in range(3) if x != a)
        normal = np.cross(d[:, b], d[:, c])
        tilt = 90.0 - _angle(d[:, a], normal)
        if abs(tilt) < MIN_AXIS_ANGLE:
            raise ValueError(f"{name}: axis {'xyz'[a]} is {abs(tilt):.3f} degrees from the plane of axes "
                             f"{'xyz'[b]} and {'xyz'[c]}: a grid this sheared (under {MIN_AXIS_ANGLE:g} degrees) "
                             "is degenerate")
    return d


def is_sheared(direction) -> bool:
    """Whether a direction's axes are not at right angles (direction_matrix keeps those as given)."""
    if direction is None:
        return False
    d = np.asarray(direction, dtype=np.float64).reshape(3, 3)
    return bool(np.max(np.abs(d.T @ d - IDENTITY)) > 1e-12)


def rigid_and_shear(direction) -> tuple[np.ndarray, np.ndarray | None]:
    """D = Q R: the rigid part Q (orthonormal, det +-1) and R (upper triangular, positive
    diagonal, unit columns), or (D, None) when D is orthonormal already."""
    d = np.asarray(IDENTITY if direction is None else direction, dtype=np.float64).reshape(3, 3)
    if not is_sheared(d):
        return d, None
    if np.all(np.tril(d, -1) == 0) and np.all(np.diag(d) > 0):  # R already (an MPI rank's brick): exact
        return IDENTITY.copy(), d
    q, r = np.linalg.qr(d)
    signs = np.sign(np.diag(r))
    return q * signs, r * signs[:, None]


def unshear(direction) -> tuple[float, ...] | None:
    """RenderParams.unshear of a sheared direction (R^-1, 9 numbers row-major), else None."""
    _, r = rigid_and_shear(direction)
    return None if r is None else as_tuple(np.linalg.inv(r))


def split_affine(matrix, name: str = "affine") -> tuple[tuple[float, float, float], np.ndarray]:
    """Spacing (the column lengths) and direction (the unit columns) of a 3x3 index-to-world
    matrix (the upper-left block of a NIfTI affine, NRRD's space directions as columns)."""
    m = np.asarray(matrix, dtype=np.float64).reshape(3, 3)
    lengths = np.linalg.norm(m, axis=0)
    if not np.all(np.isfinite(m)) or not np.all(lengths > 0):
        raise ValueError(f"{name} {m.tolist()} has an axis of zero or non-finite length")
    return (float(lengths[0]), float(lengths[1]), float(lengths[2])), direction_matrix(m / lengths, name)


def is_identity(direction) -> bool:
    return direction is None or bool(np.array_equal(np.asarray(direction, dtype=np.float64).reshape(3, 3), IDENTITY))


def as_tuple(direction) -> tuple[float, ...]:
    """The 9 numbers of a direction, row-major (the wire's and the JSON's form)."""
    return tuple(float(v) for v in np.asarray(direction, dtype=np.float64).reshape(9))


def world_bounds(shape, spacing, origin, direction=None) -> tuple[float, ...]:
    """(xmin, xmax, ymin, ymax, zmin, zmax) in world space of the voxel centres' box, shape
    (nz, ny, nx); for an oriented volume the axis-aligned box around its eight corners."""
    nz, ny, nx = shape
    extent = np.array([spacing[0] * (nx - 1), spacing[1] * (ny - 1), spacing[2] * (nz - 1)], dtype=np.float64)
    o = np.asarray(origin, dtype=np.float64)
    if is_identity(direction):
        hi = o + extent
        return (o[0], hi[0], o[1], hi[1], o[2], hi[2])
    d = np.asarray(direction, dtype=np.float64).reshape(3, 3)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64) * extent
    pts = o + corners @ d.T
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), float(lo[2]), float(hi[2]))


def to_volume_frame(direction) -> np.ndarray:
    """The rigid map from world space into the volume's own frame: Q^T (D^T when D is
    orthonormal; there the volume is axis-aligned, else sheared by R, rigid_and_shear)."""
    return rigid_and_shear(direction)[0].T


def grid_origin(origin, direction) -> tuple[float, float, float]:
    """The volume's origin in its grid frame, where its axes are the coordinate axes: Q^T origin
    mapped by R^-1 (the core volume's origin; the volume frame's when D is orthonormal)."""
    q, r = rigid_and_shear(direction)
    p = q.T @ np.asarray(origin, dtype=np.float64)
    if r is not None:
        p = np.linalg.solve(r, p)
    return (float(p[0]), float(p[1]), float(p[2]))


def camera_in_volume_frame(camera: Camera, direction) -> tuple[Camera, bool]:
    """The camera as the volume's own frame sees it, and whether the image must be mirrored
    left-right (a direction with det -1 turns the camera's right vector round)."""
    m = to_volume_frame(direction)
    moved = replace(camera, position=tuple(m @ np.asarray(camera.position)),
                    focal_point=tuple(m @ np.asarray(camera.focal_point)),
                    view_up=tuple(m @ np.asarray(camera.view_up)))
    return moved, bool(np.linalg.det(m) < 0)


def point_in_volume_frame(point, direction) -> tuple[float, float, float]:
    p = to_volume_frame(direction) @ np.asarray(point, dtype=np.float64)
    return (float(p[0]), float(p[1]), float(p[2]))


def planes_in_volume_frame(planes, direction) -> list[tuple[tuple, tuple]]:
    """Clip planes given as (origin, normal) in world space, moved into the volume's frame."""
    return [(point_in_volume_frame(o, direction), point_in_volume_frame(n, direction)) for o, n in planes]


def mirror(image: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(image[:, ::-1])


def view_in_volume_frame(direction, camera: Camera, clip_planes) -> tuple[Camera, list[tuple[tuple, tuple]], bool]:
    """What a render of an oriented volume asks of the axis-aligned renderer: the camera and the
    clip planes (parsed (origin, normal) pairs) in the volume's frame, and whether to mirror the
    image it returns (orientation.mirror)."""
    cam, mirrored = camera_in_volume_frame(camera, direction)
    return cam, planes_in_volume_frame(clip_planes, direction), mirrored


def anatomical_labels(direction, patient_frame: str | None) -> str:
    """The three letters of the anatomical directions the index axes x, y, z point to most
    ("RAS", "LPI", ...), or "" without a patient frame (for messages and the viewer)."""
    if not patient_frame:
        return ""
    d = np.asarray(IDENTITY if direction is None else direction, dtype=np.float64).reshape(3, 3)
    out = ""
    for a in range(3):
        col = d[:, a]
        k = int(np.argmax(np.abs(col)))
        out += ("RAS" if col[k] > 0 else "LPI")[k]
    return out
