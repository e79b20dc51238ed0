"""The manipulation constraints' math as pure functions `(variables..., params) -> (error, [J_1..J_n])`.

Jacobians are analytic, w.r.t. each variable's tangent in GTSAM's convention (Pose3: [ω, v],
right perturbation; q: additive). Pose algebra uses gtsam's own Jacobian-returning methods.
Inequalities have the core's `hinge` semantics: zero residual and zero Jacobian when satisfied.
Kin and Equal are plain identities between two Pose3s: they are `gtsam.BetweenFactorPose3`
in `manip_factors.factors` and have no Python math here.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import coal
import gtsam
import numpy as np

from gtsam_fnlp.factors import hinge
from manip_factors.geometry import (
    Contact,
    ball_gaps,
    bounding_radius,
    box_gaps,
    point_gradient,
    signed_distance,
    signed_distance_and_gradients,
    transform,
)
from manip_factors.robot import Robot

Result = tuple[np.ndarray, list[np.ndarray]]
Row = tuple[float, ...]
GRASP_TOLERANCE = (0.02, 0.01)  # |centre| bound along the finger pads (TCP x) and the opening axis (TCP y)
GRASP_BITE = (0.008, 0.03)  # how deep the TCP sits inside the grasped face, min and max
PLACEMENT_INSET = 0.1  # the object's centre stays within (1 - inset) of the support's half extents
COLLISION_MARGIN = 0.01  # signed distance every pair of bodies must keep
# A pair whose lower bound on its distance is below margin + BROAD_PHASE_SLACK gets its exact distance: the
# slack covers the exact solver's own tolerance, so a pair the broad phase drops has no active hinge.
BROAD_PHASE_SLACK = 1e-6
_ZERO_ROW: Row = (0.0,) * 6


def _between_log(X: gtsam.Pose3, P: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e = Logmap(X⁻¹ P) and its Jacobians w.r.t. X and P: the 'X equals P' residual of PoseDiff.

    d(X⁻¹ P)/dP is the identity, so the Jacobian w.r.t. P is Logmap's own.
    """
    H_X, H_log = np.zeros((6, 6)), np.zeros((6, 6))
    e = gtsam.Pose3.Logmap(X.between(P, H_X), H_log)
    return e, H_log @ H_X, H_log


def _compose(A: gtsam.Pose3, B: gtsam.Pose3) -> tuple[gtsam.Pose3, np.ndarray]:
    """A ∘ B and its Jacobian w.r.t. A; the one w.r.t. B is the identity."""
    H_A = np.zeros((6, 6))
    return A.compose(B, H_A), H_A


def pose_diff_fixed(X: gtsam.Pose3, x: gtsam.Pose3, parent: gtsam.Pose3) -> Result:
    """PoseDiff with a fixed parent T (a table): X = T ∘ x; 6 rows over (X, x)."""
    e, J_X, J_P = _between_log(X, parent.compose(x))
    return e, [J_X, J_P]


def pose_diff_object(X: gtsam.Pose3, X_parent: gtsam.Pose3, x: gtsam.Pose3) -> Result:
    """PoseDiff with an object parent: X = X_parent ∘ x; 6 rows over (X, X_parent, x)."""
    P, H_parent = _compose(X_parent, x)
    e, J_X, J_P = _between_log(X, P)
    return e, [J_X, J_P @ H_parent, J_P]


def pose_diff_gripper(X: gtsam.Pose3, q: np.ndarray, x: gtsam.Pose3, robot: Robot) -> Result:
    """PoseDiff with a gripper parent: X = base ∘ FK(q) ∘ x; 6 rows over (X, q, x)."""
    G, J_G = robot.arm.gripper_pose_and_jacobian(q)
    P, H_G = _compose(robot.base.compose(G), x)  # d(base ∘ G)/dG is the identity
    e, J_X, J_P = _between_log(X, P)
    return e, [J_X, J_P @ H_G @ J_G, J_P]


# Grasp and Pos run on every LM evaluation on 3-vectors: their math is plain Python floats from one
# `Pose3.matrix()`, with one array built per output, as numpy's per-call cost dwarfs arrays this small.


def _frame(x: gtsam.Pose3) -> tuple[list[float], list[list[float]]]:
    """x's translation p and rotation rows R as floats; d p/dx (right perturbation) is [0 | R]."""
    M = x.matrix().tolist()
    return [M[0][3], M[1][3], M[2][3]], [M[0][:3], M[1][:3], M[2][:3]]


def _stack(rows: Sequence[Row]) -> np.ndarray:
    """Jacobian rows of 6 floats as one (len(rows), 6) array, filled straight from the floats."""
    n = len(rows)
    return np.fromiter(itertools.chain.from_iterable(rows), np.float64, 6 * n).reshape(n, 6)


def _hinged(g: float, row: Row) -> tuple[float, Row]:
    """`hinge` on one row: (g, row) where g > 0, else a zero row (g * 0.0, as `hinge`'s mask gives)."""
    return (g, row) if g > 0.0 else (g * 0.0, _ZERO_ROW)


def _inside(p: list[float], R: list[list[float]], half: Sequence[float]) -> list[tuple[float, Row]]:
    """Hinge rows max(|p_i| - half_i, 0) for the first len(half) coordinates of p (a box region).

    Row i's Jacobian is sign(p_i) d p_i/dx = ±[0 | R_i]; it is only kept where p_i is outside, so p_i ≠ 0.
    """
    rows = []
    for p_i, R_i, h_i in zip(p, R, half):
        side = R_i if p_i > 0.0 else [-r for r in R_i]
        rows.append(_hinged(abs(p_i) - h_i, (0.0, 0.0, 0.0, *side)))
    return rows


def _pairwise_products(v: list[float]) -> tuple[list[float], list[Row]]:
    """Rows v_x v_y, v_y v_z, v_z v_x (all zero iff the unit vector v is a principal axis) and their Jacobian.

    v is a TCP axis seen from the object, so dv/dx = [[v]× | 0]; d(v_i v_j) = v_j dv_i + v_i dv_j.
    """
    v0, v1, v2 = v
    rows = [
        (v0 * v2, -(v1 * v2), v1 * v1 - v0 * v0, 0.0, 0.0, 0.0),
        (v2 * v2 - v1 * v1, v1 * v0, -(v2 * v0), 0.0, 0.0, 0.0),
        (-(v0 * v1), v0 * v0 - v2 * v2, v2 * v1, 0.0, 0.0, 0.0),
    ]
    return [v0 * v1, v1 * v2, v2 * v0], rows


def _approach_and_bite(
    p: list[float], R: list[list[float]], a: list[float], size: Sequence[float], bite: Sequence[float]
) -> list[tuple[float, Row]]:
    """The approach and bite hinges of `grasp`: a_z <= 1/2 and bite_min <= h_a - p_z <= bite_max (3 rows).

    h_a = ½ Σ a_i² s_i; with da/dx = [[a]× | 0], dh_a/dx = [(a ∘ s) × a | 0].
    """
    a0, a1, a2 = a
    c0, c1, c2 = a0 * size[0], a1 * size[1], a2 * size[2]
    h = 0.5 * (a0 * a0 * size[0] + a1 * a1 * size[1] + a2 * a2 * size[2])
    J_h = (c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0)
    R2 = R[2]
    return [
        _hinged(a2 - 0.5, (-a1, a0, 0.0, 0.0, 0.0, 0.0)),
        _hinged(p[2] - (h - bite[0]), (-J_h[0], -J_h[1], -J_h[2], *R2)),
        _hinged((h - bite[1]) - p[2], (*J_h, -R2[0], -R2[1], -R2[2])),
    ]


def grasp(
    x: gtsam.Pose3,
    object_size: Sequence[float],
    tolerance: Sequence[float] = GRASP_TOLERANCE,
    bite: Sequence[float] = GRASP_BITE,
) -> Result:
    """Grasp on x = the block's pose in the TCP frame (z: approach, y: finger opening); 11 rows.

    The palm faces one of the block's faces — its top or a side, never its bottom — and the
    fingers close on two opposite faces: the approach axis and the opening axis, seen from the
    block, are both principal axes (pairwise products vanish, 3 + 3 rows) and the approach does
    not point up the block (hinge a_z <= 1/2). The block's centre lies between the pads (hinges
    |p_x| <= tol_x, |p_y| <= tol_y) and the fingers bite [bite_min, bite_max] into it along the
    approach (2 hinges on p_z against the half extent h_a = ½ Σ a_i² s_i along the approach a).
    A block held from the top can thus be taken from a side in a handover, and placed upright.
    """
    p, R = _frame(x)
    a, b = R[2], R[1]  # the TCP's z and y axes in the block's frame: R^T e_z, R^T e_y
    e_a, J_a = _pairwise_products(a)
    e_b, J_b = _pairwise_products(b)
    hinges = _approach_and_bite(p, R, a, object_size, bite) + _inside(p, R, tolerance)
    errors, rows = zip(*hinges)
    return np.array(e_a + e_b + list(errors)), [_stack(J_a + J_b + list(rows))]


def placement(
    x: gtsam.Pose3, support_size: Sequence[float], object_size: Sequence[float], inset: float = PLACEMENT_INSET
) -> Result:
    """Pos on x = the object's pose in its support's (centred) frame: on the top face, inside it, upright.

    Rows: p_z = (h_support + h_object)/2; hinges |p_x|, |p_y| <= (1 - inset) half extents;
    object z = support z (3 rows). Yaw is free.
    """
    p, R = _frame(x)
    scale = (1.0 - inset) * 0.5
    (e_x, J_x), (e_y, J_y) = _inside(p, R, (scale * support_size[0], scale * support_size[1]))
    height = 0.5 * (support_size[2] + object_size[2])
    (R00, R01, R02), (R10, R11, R12), (R20, R21, R22) = R
    # the object's z axis R e_z, against the support's: d(R e_z)/dx = [-R [e_z]× | 0]
    errors = [p[2] - height, e_x, e_y, R02, R12, R22 - 1.0]
    rows = [
        (0.0, 0.0, 0.0, R20, R21, R22),
        J_x,
        J_y,
        (-R01, R00, 0.0, 0.0, 0.0, 0.0),
        (-R11, R10, 0.0, 0.0, 0.0, 0.0),
        (-R21, R20, 0.0, 0.0, 0.0, 0.0),
    ]
    return np.array(errors), [_stack(rows)]


@functools.cache
def _limit_jacobian(n: int) -> np.ndarray:
    """[-I; I], the Jacobian of [lower - q; q - upper] for n joints (shared, read-only)."""
    eye = np.eye(n)
    J = np.vstack([-eye, eye])
    J.setflags(write=False)
    return J


def joint_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> Result:
    """Hinges lower <= q <= upper: 2n rows [max(lower - q, 0); max(q - upper, 0)]."""
    return hinge(np.concatenate((lower - q, q - upper)), [_limit_jacobian(q.shape[0])])


@dataclass(frozen=True)
class Bodies:
    """Posed collision primitives of one side of a collision constraint, in world coordinates.

    `group[i]` is primitive i's row (rows are grouped by link); `gradient(i, p, n)` is d(n · p)/d(variable)
    for a world point p fixed on primitive i (None when the side is fixed, dim 0). `half` is the half
    extents of a side that is one box, for a tighter broad phase.
    """

    shapes: Sequence[coal.ShapeBase]
    rotations: np.ndarray
    translations: np.ndarray
    radius: np.ndarray
    group: np.ndarray
    gradient: Callable[[int, np.ndarray, np.ndarray], np.ndarray] | None
    dim: int
    rows: int
    half: np.ndarray | None = None

    def transform(self, i: int) -> coal.Transform3s:
        return transform(self.rotations[i], self.translations[i])


def box_bodies(shape: coal.Box, pose: gtsam.Pose3, variable: bool = True) -> Bodies:
    """A box at a pose; its gradient is w.r.t. the pose's tangent when it is a variable."""
    R, t = pose.rotation().matrix(), pose.translation()
    grad = (lambda i, p, n: point_gradient(R, t, p, n)) if variable else None
    radius = np.array([bounding_radius(shape)])
    half = np.asarray(shape.halfSide, dtype=np.float64)
    return Bodies([shape], R[None], t[None], radius, np.zeros(1, int), grad, 6 if variable else 0, 1, half)


def robot_bodies(robot: Robot, q: np.ndarray) -> Bodies:
    """A robot's collision primitives at q, grouped by link; gradient w.r.t. q.

    Memoised with the arm's state at q, per robot: every collision factor of q_t shares it.
    """
    state = robot.arm.collision_state(q)
    bodies = state.placed.get(robot.base_key)
    if bodies is None:
        bodies = state.placed[robot.base_key] = _placed_bodies(robot, state)
    return bodies


def _placed_bodies(robot: Robot, state) -> Bodies:
    """The arm's primitives at `state`, moved to the world by the robot's base."""
    arm = robot.arm
    Rb, tb = robot.base.rotation().matrix(), robot.base.translation()

    def grad(i: int, p: np.ndarray, n: np.ndarray) -> np.ndarray:
        return arm.point_gradient(state, i, Rb.T @ (p - tb), Rb.T @ n)

    R, t = Rb @ state.rotations, state.translations @ Rb.T + tb
    return Bodies(arm.shapes, R, t, arm.primitive_radius, arm.primitive_link, grad, arm.nq, len(arm.link_names))


def _closest_per_row(a: Bodies, b: Bodies, pairs: Sequence[tuple[int, int]]) -> dict[int, tuple[int, int, Contact]]:
    """For each row of side a, its candidate pair (i, j) of smallest signed distance, with the contact."""
    best: dict[int, tuple[int, int, Contact]] = {}
    groups = a.group.tolist()
    for i, j in pairs:
        c = signed_distance(a.shapes[i], a.transform(i), b.shapes[j], b.transform(j))
        r = groups[i]
        if r not in best or c.distance < best[r][2].distance:
            best[r] = (i, j, c)
    return best


def broad_phase_gaps(a: Bodies, b: Bodies) -> np.ndarray:
    """Lower bounds (a's primitives, b's) on each pair's distance: their balls' gap and, where side b is one box,
    each ball's gap to that box."""
    gap = ball_gaps(a.translations, a.radius, b.translations, b.radius)
    if b.half is not None:
        gap = np.maximum(gap, box_gaps(a.translations, a.radius, b.rotations, b.translations, b.half[None]))
    return gap


def near_pairs(gap: np.ndarray, margin: float) -> list[list[int]]:
    """The pairs (i, j), row-major, whose lower bound gap[i, j] is below margin + slack: those coal measures."""
    return np.argwhere(gap < margin + BROAD_PHASE_SLACK).tolist()


def collision(a: Bodies, b: Bodies, margin: float = COLLISION_MARGIN) -> Result:
    """Hinges max(margin - d_g, 0), one row per group g of side a, d_g = min signed distance to side b.

    Pairs already `margin` apart by a lower bound on their distance (`broad_phase_gaps`) never reach coal:
    their rows are inactive.
    """
    return collision_rows(a, b, near_pairs(broad_phase_gaps(a, b), margin), margin)


def collision_rows(a: Bodies, b: Bodies, candidates: Sequence[Sequence[int]], margin: float) -> Result:
    """`collision`'s hinges from its candidate pairs (i, j) alone, every other pair being `margin` apart.

    A kernel that has the pairs' lower bounds already passes their `near_pairs` here: the same rows, one broad phase.
    """
    if not candidates:  # the common case: every row inactive, no exact distance needed
        return _inactive(a.rows, [side.dim for side in (a, b) if side.dim])
    g, J_a, J_b = np.zeros(a.rows), np.zeros((a.rows, a.dim)), np.zeros((a.rows, b.dim))
    for r, (i, j, c) in _closest_per_row(a, b, candidates).items():
        g[r] = margin - c.distance
        if g[r] > 0.0:  # residual margin - d with d = n · (p2 - p1): dd/da = -n · δp1, dd/db = n · δp2
            if a.gradient is not None:
                J_a[r] = a.gradient(i, c.point1, c.normal)
            if b.gradient is not None:
                J_b[r] = -b.gradient(j, c.point2, c.normal)
    return hinge(g, [J for J, side in ((J_a, a), (J_b, b)) if side.dim])


def _apart(c1: np.ndarray, r1: float, c2: np.ndarray, r2: float, margin: float) -> bool:
    """Two bounding balls are already `margin` apart: the hinge is inactive, no exact distance needed."""
    offset = c1 - c2
    return float(np.sqrt(offset @ offset)) - r1 - r2 >= margin


def _inactive(rows: int, dims: Sequence[int]) -> Result:
    return np.zeros(rows), [np.zeros((rows, d)) for d in dims]


def _box_pair(
    X1: gtsam.Pose3, box1: coal.Box, X2: gtsam.Pose3, box2: coal.Box, margin: float, variables: int
) -> Result:
    """max(margin - d, 0) between two boxes, with Jacobians w.r.t. the first `variables` of their poses."""
    if _apart(X1.translation(), bounding_radius(box1), X2.translation(), bounding_radius(box2), margin):
        return _inactive(1, (6,) * variables)
    d, g1, g2 = signed_distance_and_gradients(box1, X1, box2, X2)
    return hinge(np.array([margin - d]), [-g1[None], -g2[None]][:variables])


def box_box_collision(
    X1: gtsam.Pose3, X2: gtsam.Pose3, box1: coal.Box, box2: coal.Box, margin: float = COLLISION_MARGIN
) -> Result:
    """Two movable boxes keep `margin` apart: 1 row over (X1, X2)."""
    return _box_pair(X1, box1, X2, box2, margin, 2)


def box_fixed_collision(
    X: gtsam.Pose3, box: coal.Box, fixed: coal.Box, fixed_pose: gtsam.Pose3, margin: float = COLLISION_MARGIN
) -> Result:
    """A movable box keeps `margin` from a fixed one (a table, an obstacle): 1 row over X."""
    return _box_pair(X, box, fixed_pose, fixed, margin, 1)


def reach_apart(robot: Robot, centre: np.ndarray, shape: coal.Box, margin: float) -> bool:
    """The robot's reach ball is `margin` from the ball of a box centred at `centre`: no link's hinge acts."""
    return _apart(robot.base.translation(), robot.arm.reach, centre, bounding_radius(shape), margin)


def robots_apart(robot1: Robot, robot2: Robot, margin: float) -> bool:
    """Two robots' reach balls are `margin` apart: no link's hinge acts, whatever their configurations."""
    return _apart(robot1.base.translation(), robot1.arm.reach, robot2.base.translation(), robot2.arm.reach, margin)


def robot_box_collision(
    q: np.ndarray, X: gtsam.Pose3, robot: Robot, box: coal.Box, margin: float = COLLISION_MARGIN
) -> Result:
    """Each robot link keeps `margin` from a movable box: one row per link over (q, X)."""
    if reach_apart(robot, X.translation(), box, margin):
        return _inactive(len(robot.arm.link_names), (robot.arm.nq, 6))
    return collision(robot_bodies(robot, q), box_bodies(box, X), margin)


def robot_fixed_collision(
    q: np.ndarray, robot: Robot, fixed: coal.Box, fixed_pose: gtsam.Pose3, margin: float = COLLISION_MARGIN
) -> Result:
    """Each robot link keeps `margin` from a fixed box: one row per link over q."""
    if reach_apart(robot, fixed_pose.translation(), fixed, margin):
        return _inactive(len(robot.arm.link_names), (robot.arm.nq,))
    return collision(robot_bodies(robot, q), box_bodies(fixed, fixed_pose, variable=False), margin)


def robot_robot_collision(
    q1: np.ndarray, q2: np.ndarray, robot1: Robot, robot2: Robot, margin: float = COLLISION_MARGIN
) -> Result:
    """Each link of robot 1 keeps `margin` from all of robot 2: one row per link of robot 1 over (q1, q2)."""
    if robots_apart(robot1, robot2, margin):
        return _inactive(len(robot1.arm.link_names), (robot1.arm.nq, robot2.arm.nq))
    return collision(robot_bodies(robot1, q1), robot_bodies(robot2, q2), margin)
