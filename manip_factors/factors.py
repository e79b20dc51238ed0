"""GTSAM factors of the manipulation Factored-NLP: thin wrappers around `manip_factors.constraints`.

Where the math is GTSAM's own (Ref priors, Kin and Equal identities) the factor is a built-in
C++ one (`*_factor`); the rest are the core's `Term`s (`*_term`): `term.factor()` is one checked
`CustomFactor`, and a solve stacks the terms of a keyframe into one (`gtsam_fnlp.batch`). Every
constraint is a penalty with the same isotropic noise `SIGMA` unless told otherwise.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import coal
import gtsam
import numpy as np

from gtsam_fnlp.factors import Kernel, Reader, Residual, Term, read_pose3, read_vector
from manip_factors import constraints as C
from manip_factors.kernels import COLLISIONS
from manip_factors.robot import Robot

SIGMA = 1e-3  # the one penalty weight of every manipulation constraint
Variable = tuple[int, Reader, int]  # (key, reader, tangent dim)


def noise(rows: int, sigma: float = SIGMA) -> gtsam.noiseModel.Isotropic:
    """Isotropic penalty noise of `rows` rows."""
    return gtsam.noiseModel.Isotropic.Sigma(rows, sigma)


def _pose(key: int) -> Variable:
    return key, read_pose3, 6


def _config(key: int, robot: Robot) -> Variable:
    return key, read_vector, robot.arm.nq


def _term(
    name: str, variables: Sequence[Variable], residual: Residual, rows: int, sigma: float, kernel: Kernel | None = None
) -> Term:
    """A term over (key, reader, dim) variables."""
    keys, readers, dims = zip(*variables)
    return Term(name, keys, readers, dims, residual, noise(rows, sigma), kernel)


def ref_pose_factor(key: int, pose: gtsam.Pose3, sigma: float = SIGMA) -> gtsam.PriorFactorPose3:
    """Ref on a pose (built-in prior)."""
    return gtsam.PriorFactorPose3(key, pose, noise(6, sigma))


def ref_config_factor(key: int, q: np.ndarray, sigma: float = SIGMA) -> gtsam.PriorFactorVector:
    """Ref on a robot configuration (built-in prior)."""
    return gtsam.PriorFactorVector(key, np.asarray(q, dtype=np.float64), noise(len(q), sigma))


def identity_factor(key_a: int, key_b: int, sigma: float = SIGMA) -> gtsam.BetweenFactorPose3:
    """Two poses are equal (built-in Between with identity measurement)."""
    return gtsam.BetweenFactorPose3(key_a, key_b, gtsam.Pose3(), noise(6, sigma))


kin_factor = identity_factor  # Kin: X_t = X_{t-1}, the absolute pose is continuous across a switch
equal_factor = identity_factor  # Equal: x_t = x_{t-1} while the parent does not change


def pose_diff_fixed_term(key_X: int, key_x: int, parent: gtsam.Pose3, sigma: float = SIGMA) -> Term:
    """PoseDiff X = T ∘ x with a fixed parent T."""
    return _term("PoseDiff[fixed]", [_pose(key_X), _pose(key_x)], partial(C.pose_diff_fixed, parent=parent), 6, sigma)


def pose_diff_object_term(key_X: int, key_parent: int, key_x: int, sigma: float = SIGMA) -> Term:
    """PoseDiff X = X_parent ∘ x with an object parent."""
    return _term("PoseDiff[object]", [_pose(key_X), _pose(key_parent), _pose(key_x)], C.pose_diff_object, 6, sigma)


def pose_diff_gripper_term(key_X: int, key_q: int, key_x: int, robot: Robot, sigma: float = SIGMA) -> Term:
    """PoseDiff X = base ∘ FK(q) ∘ x with a robot's gripper as parent."""
    residual = partial(C.pose_diff_gripper, robot=robot)
    return _term("PoseDiff[gripper]", [_pose(key_X), _config(key_q, robot), _pose(key_x)], residual, 6, sigma)


def grasp_term(key_x: int, object_size: Sequence[float], sigma: float = SIGMA) -> Term:
    """Grasp on the block's pose relative to the gripper: palm on its top or a side face."""
    residual = partial(C.grasp, object_size=tuple(object_size))
    return _term("Grasp", [_pose(key_x)], residual, 11, sigma)


def placement_term(
    key_x: int, support_size: Sequence[float], object_size: Sequence[float], sigma: float = SIGMA
) -> Term:
    """Pos: the object's pose relative to its support lies on the support's top face, upright."""
    residual = partial(C.placement, support_size=support_size, object_size=object_size)
    return _term("Pos", [_pose(key_x)], residual, 6, sigma)


def joint_limit_term(key_q: int, robot: Robot, sigma: float = SIGMA) -> Term:
    """Joint limits of a robot's configuration (hinges)."""
    residual = partial(C.joint_limits, lower=robot.arm.lower, upper=robot.arm.upper)
    return _term("JointLimits", [_config(key_q, robot)], residual, 2 * robot.arm.nq, sigma)


def box_box_collision_term(
    key_1: int, key_2: int, box_1: coal.Box, box_2: coal.Box, margin: float = C.COLLISION_MARGIN, sigma: float = SIGMA
) -> Term:
    """Collision hinge between two movable boxes."""
    residual = partial(C.box_box_collision, box1=box_1, box2=box_2, margin=margin)
    return _term("Collision[box-box]", [_pose(key_1), _pose(key_2)], residual, 1, sigma, COLLISIONS)


def box_fixed_collision_term(
    key_X: int,
    box: coal.Box,
    fixed: coal.Box,
    fixed_pose: gtsam.Pose3,
    margin: float = C.COLLISION_MARGIN,
    sigma: float = SIGMA,
) -> Term:
    """Collision hinge between a movable box and a fixed one."""
    residual = partial(C.box_fixed_collision, box=box, fixed=fixed, fixed_pose=fixed_pose, margin=margin)
    return _term("Collision[box-fixed]", [_pose(key_X)], residual, 1, sigma, COLLISIONS)


def robot_box_collision_term(
    key_q: int, key_X: int, robot: Robot, box: coal.Box, margin: float = C.COLLISION_MARGIN, sigma: float = SIGMA
) -> Term:
    """Collision hinges between each link of a robot and a movable box."""
    residual = partial(C.robot_box_collision, robot=robot, box=box, margin=margin)
    variables = [_config(key_q, robot), _pose(key_X)]
    return _term("Collision[robot-box]", variables, residual, len(robot.arm.link_names), sigma, COLLISIONS)


def robot_fixed_collision_term(
    key_q: int,
    robot: Robot,
    fixed: coal.Box,
    fixed_pose: gtsam.Pose3,
    margin: float = C.COLLISION_MARGIN,
    sigma: float = SIGMA,
) -> Term:
    """Collision hinges between each link of a robot and a fixed box."""
    residual = partial(C.robot_fixed_collision, robot=robot, fixed=fixed, fixed_pose=fixed_pose, margin=margin)
    variables = [_config(key_q, robot)]
    return _term("Collision[robot-fixed]", variables, residual, len(robot.arm.link_names), sigma, COLLISIONS)


def robot_robot_collision_term(
    key_q1: int, key_q2: int, robot_1: Robot, robot_2: Robot, margin: float = C.COLLISION_MARGIN, sigma: float = SIGMA
) -> Term:
    """Collision hinges between each link of robot 1 and the whole of robot 2."""
    residual = partial(C.robot_robot_collision, robot1=robot_1, robot2=robot_2, margin=margin)
    return _term(
        "Collision[robot-robot]",
        [_config(key_q1, robot_1), _config(key_q2, robot_2)],
        residual,
        len(robot_1.arm.link_names),
        sigma,
        COLLISIONS,
    )
