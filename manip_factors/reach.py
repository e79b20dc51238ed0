"""How far a robot is from reaching what it picks or places at a keyframe, with the grasp and placement left free.

The warm start aims each robot at one guessed grasp and one guessed placement (the table's centre), so its IK
miss (z⁰'s start error) is large for many reaches that LM then finds elsewhere on the table or with another grasp
face. This solves the step's own small NLP instead: the robot's joint limits, the Grasp on a free relative pose
and, at a release, the Pos on a free placement on the support, from the warm start. Its final error is a geometric
reach test that knows the constraint's freedom. It reads no time index and no identity, and a rigid motion of the
whole scene leaves it unchanged. The clear reach error (`reach_errors(clear=True)`) adds the collision hinges of the
arm and the block against the tables and the objects still at their start, which a free-space reach cannot see.
A step that the warm start's grasp does not reach is solved again from the grasp's other faces, as the labeller's
verification tries them (`restarts.grasp_turns`), so a pick that another face solves reads as reached.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextvars import ContextVar

import coal
import gtsam
import numpy as np

from gtsam_fnlp.batch import TermBatch
from gtsam_fnlp.factors import Term
from manip_factors import factors as F
from manip_factors.actions import Parent
from manip_factors.constraints import PLACEMENT_INSET
from manip_factors.geometry import box
from manip_factors.restarts import QUARTER_TURNS, quarter_turned
from manip_factors.robot import Robot
from manip_factors.scene import Scene
from manip_factors.warmstart import Poses, Start

REACH_ITERATIONS = 50  # LM iterations of each step's small NLP, as the warm start's IK
REACHED = 1e-2  # an LM error at or below this reaches the target (a residual of ~1e-4 in the constraint's units)
K_X, K_Q, K_G, K_PLACED = 0, 1, 2, 3  # keys of the small NLP: the block's pose, the arm, the grasp, the placement
K_Q2, K_G2 = 4, 5  # a handover's second arm and its grasp
Fixed = tuple[coal.ShapeBase, gtsam.Pose3]  # a body and its world pose, held still in the small NLP
Clear = tuple[list[Fixed], list[Fixed]]  # what the arm and what the block must clear (`obstacles`)


def switched(frames: list[dict[str, Parent]], t: int, robot: str) -> list[str]:
    """The objects `robot` picks or releases at keyframe t (none at t = 0)."""
    if t == 0:
        return []
    mine = Parent("gripper", robot)
    return [o for o, p in frames[t].items() if (p == mine) != (frames[t - 1][o] == mine)]


def _holding(robot: Robot, size) -> list[Term]:
    """The block at K_X held by the gripper of the arm at K_Q, grasped as K_G says, within the joint limits."""
    return [F.pose_diff_gripper_term(K_X, K_Q, K_G, robot), F.grasp_term(K_G, size), F.joint_limit_term(K_Q, robot)]


def obstacles(scene: Scene, frames: list[dict[str, Parent]], poses: list[Poses], t: int, obj: str) -> Clear:
    """What the arm and what the block `obj` it picks or releases at t must clear there: (for the arm, for the block).

    The tables, and the objects still at their start pose at t; the block's own support before and after t is left
    out of its list, as the NLP leaves out pairs in contact. An object that has moved is left out: in a gripper it
    moves with its robot, and once placed it may be anywhere its support allows, not where the warm start put it.
    """
    contacts = {frames[t][obj], frames[t - 1][obj]}
    tables = [(box(tab.size), tab.pose3, Parent("table", tab.name)) for tab in scene.tables]
    resting = [
        (box(o.size), poses[t][o.name][0], Parent("object", o.name))
        for o in scene.objects
        if o.name != obj and not _moved(frames, o.name, t)
    ]
    bodies = tables + resting
    return [(s, X) for s, X, _ in bodies], [(s, X) for s, X, p in bodies if p not in contacts]


def _clearance(robot: Robot, size, clear: Clear | None, arms: tuple[tuple[int, Robot], ...] = ()) -> list[Term]:
    """The collision hinges of the arm at K_Q (and of `arms`, (key, robot) pairs) and the block at K_X against the
    fixed bodies of `clear` (None: none)."""
    if clear is None:
        return []
    terms = [
        F.robot_fixed_collision_term(key, arm, shape, pose)
        for shape, pose in clear[0]
        for key, arm in ((K_Q, robot), *arms)
    ]
    return terms + [F.box_fixed_collision_term(K_X, box(size), shape, pose) for shape, pose in clear[1]]


_SOLVES: ContextVar[list[int] | None] = ContextVar("reach_solves", default=None)  # counts `_optimize` runs


def _optimize(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Values:
    counter = _SOLVES.get()
    if counter is not None:
        counter[0] += 1
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(REACH_ITERATIONS)
    params.setRelativeErrorTol(0.0)  # GTSAM's defaults stop early on penalty problems (docs/design.md, *Solve*)
    params.setAbsoluteErrorTol(0.0)
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


def _small_nlp(terms: list[Term], *factors: gtsam.NonlinearFactor) -> gtsam.NonlinearFactorGraph:
    """A step's small NLP: its terms in one batch (one callback per evaluation), then built-in `factors`."""
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(TermBatch(terms).factor())
    for factor in factors:
        graph.push_back(factor)
    return graph


def _solve(graph: gtsam.NonlinearFactorGraph, *start: tuple[int, object]) -> float:
    """LM's final error on `graph` from the (key, value) pairs of `start`."""
    values = gtsam.Values()
    for key, value in start:
        values.insert(key, value)
    return float(graph.error(_optimize(graph, values)))


def _faces(grasp0: gtsam.Pose3) -> list[gtsam.Pose3]:
    """The warm start's grasp, then its other faces about the block's z (`restarts.quarter_turned`)."""
    return [grasp0] + [quarter_turned(grasp0, n) for n in QUARTER_TURNS]


def _least(errors: Iterator[float]) -> float:
    """The smallest of `errors`, drawn only until one reaches (`REACHED`): a reachable step costs one solve."""
    best = float("inf")
    for error in errors:
        best = min(best, error)
        if best <= REACHED:
            break
    return best


def pick_error(
    robot: Robot, rest: gtsam.Pose3, size, q0: np.ndarray, grasp0: gtsam.Pose3, clear: Clear | None = None
) -> float:
    """LM error of grasping a block that rests at `rest` with any grasp the Grasp constraint allows (clear of the
    fixed bodies of `clear`, where given: `obstacles`).

    From the warm start's grasp, then from its other faces (`_faces`) while none reaches: beside an obstacle the
    warm start's face can leave LM stuck where another face is clear.
    """
    g = _small_nlp(_holding(robot, size) + _clearance(robot, size, clear), F.ref_pose_factor(K_X, rest))
    return _least(_solve(g, (K_X, rest), (K_Q, q0), (K_G, grasp)) for grasp in _faces(grasp0))


def nearest_placement(robot: Robot, support: gtsam.Pose3, support_size, x0: gtsam.Pose3) -> gtsam.Pose3:
    """`x0` moved to the point of the support's top face (inside its Pos margin) nearest the robot's base."""
    half = (1.0 - PLACEMENT_INSET) * 0.5 * np.asarray(support_size[:2], dtype=np.float64)
    base = support.transformTo(robot.base.translation())
    xy = np.clip(base[:2], -half, half)
    return gtsam.Pose3(x0.rotation(), np.array([xy[0], xy[1], x0.translation()[2]]))


def place_error(
    robot: Robot,
    support: gtsam.Pose3,
    support_size,
    size,
    q0: np.ndarray,
    grasp0: gtsam.Pose3,
    x0: gtsam.Pose3,
    clear: Clear | None = None,
) -> float:
    """LM error of putting a held block anywhere Pos allows on a support at `support`, with any grasp.

    Starts, the smallest error kept: the warm start's placement `x0` (the support's centre) and the same moved
    to the support's point nearest the robot, where a far table is in reach if anywhere; each with the warm
    start's grasp and then its other faces, while none reaches.
    """
    placed = [F.pose_diff_fixed_term(K_X, K_PLACED, support), F.placement_term(K_PLACED, support_size, size)]
    g = _small_nlp(_holding(robot, size) + placed + _clearance(robot, size, clear))
    return _least(
        _solve(g, (K_X, support.compose(x)), (K_Q, q0), (K_G, grasp), (K_PLACED, x))
        for grasp in _faces(grasp0)
        for x in (x0, nearest_placement(robot, support, support_size, x0))
    )


def handover_error(
    taker: Robot,
    giver: Robot,
    size,
    q0: np.ndarray,
    grasp0: gtsam.Pose3,
    q0_giver: np.ndarray,
    grasp0_giver: gtsam.Pose3,
    X0: gtsam.Pose3,
    clear: Clear | None = None,
) -> float:
    """LM error of both grippers holding the block at once, anywhere, each with any grasp (clear of the fixed bodies
    of `clear`, where given).

    The arms' hinge against each other is left out: from the warm start, where both hands reach for one pose, LM
    stalls on it in most handovers that the whole NLP solves (34 of the 48 in the first 40 held-out Train plans), so
    with it the error would say more about the start than about the reach.
    """
    giving = [
        F.pose_diff_gripper_term(K_X, K_Q2, K_G2, giver),
        F.grasp_term(K_G2, size),
        F.joint_limit_term(K_Q2, giver),
    ]
    g = _small_nlp(_holding(taker, size) + giving + _clearance(taker, size, clear, ((K_Q2, giver),)))
    grasps = [(grasp, grasp0_giver) for grasp in _faces(grasp0)] + [(grasp0, g2) for g2 in _faces(grasp0_giver)[1:]]
    return _least(
        _solve(g, (K_X, X0), (K_Q, q0), (K_G, grasp), (K_Q2, q0_giver), (K_G2, grasp2)) for grasp, grasp2 in grasps
    )


def _moved(frames: list[dict[str, Parent]], obj: str, t: int) -> bool:
    """Whether `obj` has left its start pose at or before keyframe t."""
    return any(frames[s][obj] != frames[0][obj] for s in range(t + 1))


def reach_errors(
    scene: Scene,
    frames: list[dict[str, Parent]],
    poses: list[Poses],
    robots: dict[str, Robot],
    starts: list[dict[str, Start]],
    clear: bool = False,
) -> list[dict[str, float]]:
    """Per keyframe and robot: the error of its pick or release there (`pick_error`, `place_error`).

    A handover keeps the warm start's IK miss (both grippers move, so there is no fixed target to free); a robot
    that picks or releases nothing at a keyframe gets 0, as its start error does.

    With `clear`, each is done clear of the tables and the resting objects (`obstacles`); a block that the plan has
    moved before is picked up anywhere on its support, as a release puts it (where it was put is free); and a
    handover is its own small NLP, both arms holding the block anywhere (`handover_error`), the same for both.
    """

    def support(parent: Parent, t: int) -> tuple[gtsam.Pose3, tuple[float, float, float]]:
        if parent.kind == "table":
            return scene.table(parent.name).pose3, scene.table(parent.name).size
        return poses[t][parent.name][0], scene.object(parent.name).size  # a block, where the warm start put it

    out: list[dict[str, float]] = []
    handovers: dict[tuple[int, str], float] = {}  # (keyframe, block) -> its error, solved once for both arms
    for t, parents in enumerate(frames):
        here = {r: 0.0 for r in robots}
        for r, robot in robots.items():
            for o in switched(frames, t, r):
                p, old = parents[o], frames[t - 1][o]
                q0, size = starts[t][r][0], scene.object(o).size
                fixed = obstacles(scene, frames, poses, t, o) if clear else None
                if p.kind == "gripper" and old.kind == "gripper" and clear:
                    taker, giver = p.name, old.name
                    if (t, o) not in handovers:
                        handovers[t, o] = handover_error(
                            robots[taker],
                            robots[giver],
                            size,
                            starts[t][taker][0],
                            poses[t][o][1],
                            starts[t][giver][0],
                            poses[t - 1][o][1],
                            poses[t][o][0],
                            fixed,
                        )
                    here[r] = handovers[t, o]
                elif p.kind == "gripper" and old.kind == "gripper":
                    here[r] = starts[t][r][1]
                elif p.kind == "gripper" and clear and _moved(frames, o, t - 1):
                    # r picks o up where the plan put it, which may be anywhere its support allows
                    here[r] = place_error(
                        robot, *support(old, t - 1), size, q0, poses[t][o][1], poses[t - 1][o][1], fixed
                    )
                elif p.kind == "gripper":  # r picks o up where it rests
                    here[r] = pick_error(robot, poses[t - 1][o][0], size, q0, poses[t][o][1], fixed)
                else:  # onto a table or another block
                    here[r] = place_error(robot, *support(p, t), size, q0, poses[t - 1][o][1], poses[t][o][1], fixed)
        out.append(here)
    return out


def counted_reach_errors(
    scene: Scene,
    frames: list[dict[str, Parent]],
    poses: list[Poses],
    robots: dict[str, Robot],
    starts: list[dict[str, Start]],
    clear: bool = False,
) -> tuple[list[dict[str, float]], dict[str, float]]:
    """`reach_errors` and what it cost: its small NLPs' LM solves and its seconds, which a method that reads the
    column pays (`fnlp bench` charges them to the GNN's methods)."""
    token = _SOLVES.set([0])
    start = time.perf_counter()
    try:
        errors = reach_errors(scene, frames, poses, robots, starts, clear)
        solves = _SOLVES.get()[0]
    finally:
        _SOLVES.reset(token)
    return errors, {"solves": solves, "seconds": time.perf_counter() - start}
