"""Manipulation constraints: analytic Jacobians against numerical ones, hinge boundaries, and LM on real graphs."""

from __future__ import annotations

from functools import partial

import gtsam
import numpy as np
import pinocchio as pin
import pytest

from gtsam_fnlp.factors import numerical_jacobians
from manip_factors import constraints as C
from manip_factors import factors as F
from manip_factors.geometry import box, signed_distance_and_gradients
from manip_factors.robot import READY_Q, Robot, _load_arm_model, panda_arm

SEEDS = [0, 1, 2, 3]
ARM = panda_arm()
BOX_A, BOX_B = box([0.2, 0.3, 0.2]), box([0.06, 0.1, 0.3])


def random_pose(rng: np.random.Generator, scale: float = 1.0) -> gtsam.Pose3:
    return gtsam.Pose3.Expmap(rng.normal(size=6) * scale)


def translation(x: float, y: float = 0.0, z: float = 0.0, base: gtsam.Pose3 | None = None) -> gtsam.Pose3:
    pose = gtsam.Pose3(gtsam.Rot3(), np.array([x, y, z]))
    return pose if base is None else base.compose(pose)


def random_q(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(ARM.lower, ARM.upper)


def assert_jacobians(residual, args, atol: float = 1e-6) -> np.ndarray:
    """Analytic Jacobians equal the central-difference ones; returns the error."""
    error, jacobians = residual(*args)
    numeric = numerical_jacobians(residual, args)
    assert len(jacobians) == len(numeric)
    for J, N in zip(jacobians, numeric):
        assert J.shape == N.shape
        np.testing.assert_allclose(J, N, atol=atol, rtol=1e-5)
    return error


def assert_inactive(residual, args) -> None:
    """A satisfied hinge: residual and every Jacobian exactly zero."""
    error, jacobians = residual(*args)
    assert np.all(error == 0.0)
    assert all(np.all(J == 0.0) for J in jacobians)


# --- robot --------------------------------------------------------------------------------


def test_arm_is_seven_joints_with_limits_and_ready_pose_points_down() -> None:
    assert ARM.nq == 7 and ARM.lower.shape == ARM.upper.shape == (7,)
    assert np.all(ARM.lower < ARM.neutral) and np.all(ARM.neutral < ARM.upper)
    G = ARM.gripper_pose(ARM.neutral)
    np.testing.assert_allclose(G.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-9)
    assert 0.2 < G.translation()[0] < 0.5 and G.translation()[2] > 0.3
    assert len(ARM.primitives) == 13 and len(ARM.link_names) == 11  # 39 URDF spheres/cylinders -> 13 capsules


@pytest.mark.parametrize("seed", SEEDS)
def test_gripper_jacobian_is_gtsam_body_jacobian(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = random_q(rng)
    G, J = ARM.gripper_pose_and_jacobian(q)
    assert G.equals(ARM.gripper_pose(q), 1e-12)
    numeric = numerical_jacobians(lambda v: (gtsam.Pose3.Logmap(G.between(ARM.gripper_pose(v))), []), [q])[0]
    np.testing.assert_allclose(J, numeric, atol=1e-6)


@pytest.mark.parametrize("seed", SEEDS[:2])
def test_capsules_sit_where_pinocchio_places_the_urdf_cylinders(seed: int) -> None:
    model, geometry = _load_arm_model()
    data, geom_data = model.createData(), pin.GeometryData(geometry)
    q = random_q(np.random.default_rng(seed))
    pin.updateGeometryPlacements(model, data, geometry, geom_data, q)
    state = ARM.collision_state(q)
    for i, prim in enumerate(ARM.primitives):
        placed = geom_data.oMg[geometry.getGeometryId(prim.name)]
        np.testing.assert_allclose(state.translations[i], placed.translation, atol=1e-12)
        np.testing.assert_allclose(state.rotations[i], placed.rotation, atol=1e-12)
    assert ARM.collision_state(q) is state and ARM.collision_state(q + 1e-9) is not state  # memo keyed on q


# --- PoseDiff -----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_pose_diff_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    P = [random_pose(rng) for _ in range(4)]
    assert_jacobians(partial(C.pose_diff_fixed, parent=P[3]), P[:2])
    assert_jacobians(C.pose_diff_object, P[:3])
    robot = Robot(random_pose(rng, 0.3))
    assert_jacobians(partial(C.pose_diff_gripper, robot=robot), [P[0], random_q(rng), P[1]])


def test_pose_diff_zero_when_consistent() -> None:
    rng = np.random.default_rng(7)
    T, x, Xp = random_pose(rng), random_pose(rng), random_pose(rng)
    robot, q = Robot(random_pose(rng, 0.3)), random_q(rng)
    np.testing.assert_allclose(C.pose_diff_fixed(T.compose(x), x, T)[0], 0, atol=1e-12)
    np.testing.assert_allclose(C.pose_diff_object(Xp.compose(x), Xp, x)[0], 0, atol=1e-12)
    X = robot.base.compose(ARM.gripper_pose(q)).compose(x)
    np.testing.assert_allclose(C.pose_diff_gripper(X, q, x, robot)[0], 0, atol=1e-12)


# --- Grasp, Pos, joint limits ---------------------------------------------------------------

TOP = gtsam.Rot3.Rx(np.pi)  # object z = -TCP z: the palm on the top face
SIDE = gtsam.Rot3.Ry(np.pi / 2)  # TCP z along the object's -x... the palm on a side face
BLOCK = (0.05, 0.04, 0.06)


def grasped(rotation: gtsam.Rot3, depth: float, offset=(0.0, 0.0)) -> gtsam.Pose3:
    """The block's pose in the TCP frame: centre `depth` ahead along the approach, `offset` across."""
    return gtsam.Pose3(rotation, np.array([offset[0], offset[1], depth]))


@pytest.mark.parametrize("seed", SEEDS)
def test_grasp_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    error = assert_jacobians(partial(C.grasp, object_size=BLOCK), [random_pose(rng, 0.1)])
    assert error.shape == (11,)


def test_grasp_satisfied_on_top_and_side_faces_not_bottom() -> None:
    tol_x, tol_y = C.GRASP_TOLERANCE
    lo, hi = C.GRASP_BITE
    for yaw in (0.0, np.pi / 2, np.pi):  # the quarter-turn yaws of a top grasp all satisfy it
        x = grasped(TOP.compose(gtsam.Rot3.Rz(yaw)), BLOCK[2] / 2 - lo - 1e-4, (tol_x - 1e-4, -(tol_y - 1e-4)))
        error, (J,) = C.grasp(x, BLOCK)
        np.testing.assert_allclose(error, 0, atol=1e-12)
        assert np.all(J[6:] == 0.0)  # inactive hinge rows: zero residual and zero Jacobian
    # a side grasp: the approach runs along the block's x axis, so the bite is measured from its x half extent
    side = grasped(gtsam.Rot3.Ry(-np.pi / 2), BLOCK[0] / 2 - 0.02)
    np.testing.assert_allclose(C.grasp(side, BLOCK)[0], 0, atol=1e-12)
    bottom = grasped(gtsam.Rot3(), BLOCK[2] / 2 - 0.02)
    assert C.grasp(bottom, BLOCK)[0][6] == pytest.approx(0.5)  # approach up the block: rejected
    diagonal = grasped(TOP.compose(gtsam.Rot3.Rz(np.pi / 4)), BLOCK[2] / 2 - 0.02)
    assert np.max(np.abs(C.grasp(diagonal, BLOCK)[0][3:6])) > 0.4  # fingers across an edge: rejected
    too_shallow = grasped(TOP, BLOCK[2] / 2 - lo + 2e-3)
    assert C.grasp(too_shallow, BLOCK)[0][7] == pytest.approx(2e-3)
    too_deep = grasped(TOP, BLOCK[2] / 2 - hi - 3e-3)
    assert C.grasp(too_deep, BLOCK)[0][8] == pytest.approx(3e-3)
    off = grasped(TOP.compose(gtsam.Rot3.Rz(0.3)), BLOCK[2] / 2 - 0.02, (tol_x + 1e-3, tol_y + 2e-3))
    error = assert_jacobians(partial(C.grasp, object_size=BLOCK), [off])
    np.testing.assert_allclose(error[9:], [1e-3, 2e-3], atol=1e-12)


SUPPORT, OBJECT = (0.6, 0.4, 0.05), (0.1, 0.1, 0.2)


@pytest.mark.parametrize("seed", SEEDS)
def test_placement_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pos = partial(C.placement, support_size=SUPPORT, object_size=OBJECT)
    assert_jacobians(pos, [random_pose(rng, 0.4)])


def test_placement_boundary() -> None:
    pos = partial(C.placement, support_size=SUPPORT, object_size=OBJECT)
    half = (1 - C.PLACEMENT_INSET) * 0.5 * np.array(SUPPORT[:2])
    z = 0.5 * (SUPPORT[2] + OBJECT[2])
    inside = gtsam.Pose3(gtsam.Rot3.Rz(1.0), np.array([half[0] - 1e-4, -half[1] + 1e-4, z]))
    error, (J,) = pos(inside)
    np.testing.assert_allclose(error, 0, atol=1e-12)
    assert np.all(error[1:3] == 0.0) and np.all(J[1:3] == 0.0)  # hinge rows exactly zero; equalities keep theirs
    outside = gtsam.Pose3(gtsam.Rot3.Rz(1.0), np.array([half[0] + 1e-3, 0.0, z]))
    error = assert_jacobians(pos, [outside])
    np.testing.assert_allclose(error, [0, 1e-3, 0, 0, 0, 0], atol=1e-12)
    tilted = gtsam.Pose3(gtsam.Rot3.Rx(0.2), np.array([0.0, 0.0, z]))
    assert np.linalg.norm(pos(tilted)[0][3:]) > 0.1


def test_joint_limits() -> None:
    lim = partial(C.joint_limits, lower=ARM.lower, upper=ARM.upper)
    assert_inactive(lim, [ARM.neutral])
    assert_inactive(lim, [ARM.upper.copy()])  # on the boundary: satisfied
    rng = np.random.default_rng(0)
    q = ARM.upper + rng.uniform(0.01, 0.1, 7) * rng.choice([-1, 1], 7) * (ARM.upper - ARM.lower)
    error = assert_jacobians(lim, [q])
    assert error.shape == (14,) and np.all(error >= 0) and np.count_nonzero(error) == np.count_nonzero(q > ARM.upper)


# --- signed distance and collision hinges -------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("gap", [0.05, -0.03])
def test_signed_distance_gradients(seed: int, gap: float) -> None:
    rng = np.random.default_rng(seed)
    A = random_pose(rng, 0.5)
    B = A.compose(gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.1), np.array([0.13 + gap, 0.04, 0.02])))
    d, g1, g2 = signed_distance_and_gradients(BOX_A, A, BOX_B, B)
    assert np.sign(d) == np.sign(gap)  # penetration is negative
    distance = lambda P, Q: (np.array([signed_distance_and_gradients(BOX_A, P, BOX_B, Q)[0]]), [])  # noqa: E731
    n1, n2 = numerical_jacobians(distance, [A, B])
    np.testing.assert_allclose(np.stack([g1, g2]), np.vstack([n1, n2]), atol=1e-6)


TILT = gtsam.Rot3.Expmap(np.array([0.1, 0.15, 0.05]))  # generic: a vertex, not an edge or face, makes contact


def test_box_box_collision_boundary_and_jacobians() -> None:
    rng = np.random.default_rng(3)
    A, m = random_pose(rng), C.COLLISION_MARGIN
    contact = 0.5 * (0.2 + 0.06)
    bb = partial(C.box_box_collision, box1=BOX_A, box2=BOX_B)
    assert_inactive(bb, [A, translation(contact + m + 1e-4, 0.05, base=A)])
    assert_inactive(bb, [A, translation(3.0, base=A)])
    for gap in (m - 1e-3, -0.02):  # inside the margin, and penetrating
        near = A.compose(gtsam.Pose3(TILT, np.array([contact + gap, 0.05, 0.03])))
        error = assert_jacobians(bb, [A, near])
        assert error[0] > 0
    np.testing.assert_allclose(bb(A, translation(contact + m - 1e-3, 0.05, base=A))[0], [1e-3], atol=1e-8)
    fixed = partial(C.box_fixed_collision, box=BOX_B, fixed=BOX_A, fixed_pose=A)
    assert_inactive(fixed, [translation(contact + m + 1e-4, base=A)])
    assert (
        assert_jacobians(fixed, [translation(contact - 0.01, 0.05, base=A.compose(gtsam.Pose3(TILT, np.zeros(3))))])[0]
        > 0
    )


def box_near_link(rng: np.random.Generator, robot: Robot, q: np.ndarray) -> gtsam.Pose3:
    """A box pose overlapping a random primitive of the robot at q (off-centre, so no symmetric ties)."""
    state = ARM.collision_state(q)
    i = rng.integers(1, len(ARM.primitives))
    centre = robot.base.transformFrom(state.translations[i]) + rng.normal(size=3) * 0.05
    return gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), centre)


@pytest.mark.parametrize("seed", SEEDS)
def test_robot_box_collision_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    robot, q = Robot(random_pose(rng, 0.3)), random_q(rng)
    rb = partial(C.robot_box_collision, robot=robot, box=BOX_B)
    error = assert_jacobians(rb, [q, box_near_link(rng, robot, q)], atol=1e-5)
    assert error.shape == (11,) and np.any(error > 0)
    assert_inactive(rb, [q, translation(3.0, 3.0, base=robot.base)])
    rf = partial(C.robot_fixed_collision, robot=robot, fixed=BOX_B, fixed_pose=box_near_link(rng, robot, q))
    assert np.any(assert_jacobians(rf, [q], atol=1e-5) > 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_robot_robot_collision_jacobians(seed: int) -> None:
    rng = np.random.default_rng(seed)
    r1 = Robot(random_pose(rng, 0.1))
    r2 = Robot(r1.base.compose(gtsam.Pose3(gtsam.Rot3.Rz(np.pi), np.array([0.5, 0.0, 0.0]))))
    q1, q2 = READY_Q + rng.normal(size=7) * 0.2, READY_Q + rng.normal(size=7) * 0.2
    q1[0], q2[0] = 0.0, 0.0  # both arms reach towards each other
    rr = partial(C.robot_robot_collision, robot1=r1, robot2=r2)
    error = assert_jacobians(rr, [q1, q2], atol=1e-5)
    assert np.any(error > 0)
    far = Robot(translation(3.0, base=r1.base))
    assert_inactive(partial(C.robot_robot_collision, robot1=r1, robot2=far), [q1, q2])


# --- factors in real graphs -----------------------------------------------------------------


def test_every_factor_linearizes_in_a_graph() -> None:
    rng = np.random.default_rng(0)
    robot, table, m = Robot(gtsam.Pose3()), box([1.0, 1.0, 0.05]), C.COLLISION_MARGIN
    X, Xp, x, q, q2 = (
        gtsam.symbol("X", 0),
        gtsam.symbol("X", 1),
        gtsam.symbol("x", 0),
        gtsam.symbol("q", 0),
        gtsam.symbol("q", 1),
    )
    values = gtsam.Values()
    for k in (X, Xp, x):
        values.insert(k, random_pose(rng, 0.3))
    values.insert(q, random_q(rng))
    values.insert(q2, random_q(rng))
    other = Robot(translation(0.5))
    graph = gtsam.NonlinearFactorGraph()
    for f in [
        F.ref_pose_factor(X, gtsam.Pose3()),
        F.ref_config_factor(q, READY_Q),
        F.kin_factor(X, Xp),
        F.equal_factor(Xp, x),
        F.pose_diff_fixed_term(X, x, gtsam.Pose3()).factor(),
        F.pose_diff_object_term(X, Xp, x).factor(),
        F.pose_diff_gripper_term(X, q, x, robot).factor(),
        F.grasp_term(x, BLOCK).factor(),
        F.placement_term(x, SUPPORT, OBJECT).factor(),
        F.joint_limit_term(q, robot).factor(),
        F.box_box_collision_term(X, Xp, BOX_A, BOX_B, m).factor(),
        F.box_fixed_collision_term(X, BOX_B, table, gtsam.Pose3()).factor(),
        F.robot_box_collision_term(q, X, robot, BOX_B).factor(),
        F.robot_fixed_collision_term(q, robot, table, gtsam.Pose3()).factor(),
        F.robot_robot_collision_term(q, q2, robot, other).factor(),
    ]:
        graph.add(f)
    linear = graph.linearize(values)
    assert linear.size() == graph.size() and np.isfinite(graph.error(values))


def solve_ik(target: gtsam.Pose3) -> float:
    """LM on PoseDiff-gripper + Ref(X = target) + Ref(x = identity) + joint limits; the PoseDiff residual."""
    robot = Robot(translation(0.1, -0.2, 0.05))
    X, q, x = gtsam.symbol("X", 0), gtsam.symbol("q", 0), gtsam.symbol("x", 0)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(F.pose_diff_gripper_term(X, q, x, robot).factor())
    graph.add(F.ref_pose_factor(X, robot.base.compose(target)))
    graph.add(F.ref_pose_factor(x, gtsam.Pose3()))
    graph.add(F.joint_limit_term(q, robot).factor())
    values = gtsam.Values()
    values.insert(X, robot.base.compose(target))
    values.insert(q, READY_Q.copy())
    values.insert(x, gtsam.Pose3())
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    return max(float(np.linalg.norm(graph.at(i).unwhitenedError(result))) for i in range(graph.size()))


def test_ik_solves_reachable_and_fails_far_target() -> None:
    rng = np.random.default_rng(5)
    q_target = np.clip(READY_Q + rng.normal(size=7) * 0.3, ARM.lower, ARM.upper)
    assert solve_ik(ARM.gripper_pose(q_target)) < 1e-4
    far = translation(3.0, 0.0, 0.0, base=ARM.gripper_pose(READY_Q))
    assert solve_ik(far) > 1.0


def test_robot_bodies_memo_is_keyed_by_the_base_pose() -> None:
    """Two robots at the same q but different bases share the arm state, never the world-frame bodies."""
    a = Robot(gtsam.Pose3(gtsam.Rot3(), np.array([0.0, 0.0, 0.0])))
    b = Robot(gtsam.Pose3(gtsam.Rot3.Yaw(0.5), np.array([1.0, 0.0, 0.0])))
    q = READY_Q.copy()
    first, second = C.robot_bodies(a, q), C.robot_bodies(b, q)
    assert C.robot_bodies(a, q) is first  # served from the memo
    assert not np.allclose(first.translations, second.translations)
    again = Robot(gtsam.Pose3(b.base))  # a new object with b's base: the same bodies
    assert np.array_equal(C.robot_bodies(again, q).translations, second.translations)
