"""Boxes as coal shapes, and signed distance between two posed shapes with its pose gradients.

Signed: penetration gives a negative distance (coal's EPA), so a collision hinge keeps a
gradient that pushes bodies apart. Gradients are w.r.t. each body's Pose3 in GTSAM's
convention ([ω, v], right/body perturbation), from the witness points and the normal
(envelope theorem: the witness points are fixed on their bodies to first order).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import gtsam
import numpy as np

_REQUEST = coal.DistanceRequest()
_REQUEST.enable_signed_distance = True


@dataclass(frozen=True)
class Contact:
    """Signed distance d = normal · (point2 - point1), witness points and the unit normal (1 → 2), all in world."""

    distance: float
    point1: np.ndarray
    point2: np.ndarray
    normal: np.ndarray


def box(size: np.ndarray | tuple[float, float, float]) -> coal.Box:
    """A coal box of full side lengths `size` (x, y, z), centred on its frame."""
    sx, sy, sz = (float(s) for s in size)
    return coal.Box(sx, sy, sz)


_RADII: dict[int, tuple[coal.ShapeBase, float]] = {}  # id -> (shape kept alive, radius)


def bounding_radius(shape: coal.ShapeBase) -> float:
    """Radius of a sphere about the shape's origin that contains it (memoised: shapes never change)."""
    hit = _RADII.get(id(shape))
    if hit is None or hit[0] is not shape:
        hit = _RADII[id(shape)] = (shape, _bounding_radius(shape))
    return hit[1]


def _bounding_radius(shape: coal.ShapeBase) -> float:
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, coal.Capsule):
        return float(shape.radius + shape.halfLength)
    if isinstance(shape, coal.Cylinder):
        return float(np.hypot(shape.radius, shape.halfLength))
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide))
    raise TypeError(f"no bounding radius for {type(shape).__name__}")


def _norms(v: np.ndarray) -> np.ndarray:
    """The Euclidean norms of 3-vectors along the last axis, from elementwise operations only.

    No reduction or contraction: an entry's rounding cannot depend on the array's shape, so a broad phase
    over many pairs at once gives each pair the bits that pair alone gets (`kernels.CollisionKernel`).
    """
    s = v * v
    return np.sqrt(s[..., 0] + s[..., 1] + s[..., 2])


def ball_gaps(centres: np.ndarray, radii: np.ndarray, others: np.ndarray, other_radii: np.ndarray) -> np.ndarray:
    """Lower bounds (n, m) on the distance between n balls and m balls: centre distance less both radii.

    Elementwise (`_norms`): entry (i, j) is the same whatever the other balls.
    """
    return _norms(centres[:, None] - others[None]) - radii[:, None] - other_radii[None]


def _in_frames(offsets: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """Offsets (..., 3) in the frames of rotations (..., 3, 3) (broadcast): Rᵀ d, elementwise like `_norms`."""
    products = offsets[..., None] * rotations  # d_i R_ij
    return products[..., 0, :] + products[..., 1, :] + products[..., 2, :]


def _outside(local: np.ndarray, halves: np.ndarray) -> np.ndarray:
    """The distance from box-frame points to boxes of half extents `halves` (broadcast; 0 inside)."""
    return _norms(np.maximum(np.abs(local) - halves, 0.0))


def paired_box_gaps(
    centres: np.ndarray, radii: np.ndarray, rotations: np.ndarray, translations: np.ndarray, halves: np.ndarray
) -> np.ndarray:
    """Ball k against box k, for k = 1..m (m,): the diagonal of `box_gaps` without its off-diagonal work."""
    return _outside(_in_frames(centres - translations, rotations), halves) - radii


def box_gaps(
    centres: np.ndarray, radii: np.ndarray, rotations: np.ndarray, translations: np.ndarray, halves: np.ndarray
) -> np.ndarray:
    """Lower bounds (n, m) on the distance between n balls and m boxes: each centre's distance to each box,
    less its radius (centres (n, 3), radii (n,); boxes' rotations (m, 3, 3), centres (m, 3), half extents (m, 3)).

    Elementwise like `ball_gaps`: entry (i, j) is the same whatever the other balls and boxes.
    """
    local = _in_frames(centres[:, None] - translations[None], rotations[None])
    return _outside(local, halves[None]) - radii[:, None]


def transform(rotation: np.ndarray, translation: np.ndarray) -> coal.Transform3s:
    """A coal transform from a rotation matrix and a translation."""
    return coal.Transform3s(rotation, translation)


def pose_transform(pose: gtsam.Pose3) -> coal.Transform3s:
    """A coal transform equal to a gtsam pose."""
    return coal.Transform3s(pose.rotation().matrix(), pose.translation())


def signed_distance(
    shape1: coal.ShapeBase, tf1: coal.Transform3s, shape2: coal.ShapeBase, tf2: coal.Transform3s
) -> Contact:
    """Signed distance between two posed shapes, with witness points and normal (coal GJK/EPA)."""
    result = coal.DistanceResult()
    d = coal.distance(shape1, tf1, shape2, tf2, _REQUEST, result)
    return Contact(float(d), result.getNearestPoint1(), result.getNearestPoint2(), np.array(result.normal))


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a × b of two 3-vectors; ~30x faster than np.cross on such small inputs."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def point_gradient(
    rotation: np.ndarray, translation: np.ndarray, point: np.ndarray, direction: np.ndarray
) -> np.ndarray:
    """d(direction · p)/dξ for a world point p fixed on a body at (R, t); ξ = [ω, v] body-frame, shape (6,)."""
    lever = rotation.T @ (point - translation)
    m = rotation.T @ direction
    return np.concatenate([cross(lever, m), m])


def signed_distance_and_gradients(
    shape1: coal.ShapeBase, pose1: gtsam.Pose3, shape2: coal.ShapeBase, pose2: gtsam.Pose3
) -> tuple[float, np.ndarray, np.ndarray]:
    """Signed distance between two shapes at gtsam poses and its (6,) gradients w.r.t. each pose."""
    c = signed_distance(shape1, pose_transform(pose1), shape2, pose_transform(pose2))
    R1, t1 = pose1.rotation().matrix(), pose1.translation()
    R2, t2 = pose2.rotation().matrix(), pose2.translation()
    return c.distance, -point_gradient(R1, t1, c.point1, c.normal), point_gradient(R2, t2, c.point2, c.normal)
