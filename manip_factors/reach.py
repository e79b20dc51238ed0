"""How far a robot is from reaching what it picks or places at a keyframe, with the grasp and placement left free.

The warm start aims each robot at one guessed grasp and one guessed placement (the table's centre), so its IK
miss (z⁰'s start error) is large for many reaches that LM then finds elsewhere on the table or with another grasp
face. This solves the step's own small NLP instead: the robot's joint limits, the Grasp on a free relative pose
and, at a release, the Pos on a free placement on the support, from the warm start. Its final error is a geometric
reach test that knows the constraint's freedom. It reads no time index and no identity, and a rigid motion of the
whole scene leaves it unchanged.
"""

from __future__ import annotations

import gtsam
import numpy as np

from manip_factors import factors as F
from manip_factors.actions import Action, Parent, simulate
from manip_factors.constraints import PLACEMENT_INSET
from manip_factors.robot import Robot
from manip_factors.scene import Scene
from manip_factors.warmstart import Poses, Start, plan_poses, robot_starts

REACH_ITERATIONS = 50  # LM iterations of each step's small NLP, as the warm start's IK


def _solve(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> float:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(REACH_ITERATIONS)
    params.setRelativeErrorTol(0.0)  # GTSAM's defaults stop early on penalty problems (README, *Feasibility*)
    params.setAbsoluteErrorTol(0.0)
    return float(graph.error(gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()))


def pick_error(robot: Robot, rest: gtsam.Pose3, size, q0: np.ndarray, grasp0: gtsam.Pose3) -> float:
    """LM error of grasping a block that rests at `rest` with any grasp the Grasp constraint allows."""
    kX, kq, kg = 0, 1, 2
    g = gtsam.NonlinearFactorGraph()
    g.push_back(F.ref_pose_factor(kX, rest))
    g.push_back(F.pose_diff_gripper_factor(kX, kq, kg, robot))
    g.push_back(F.grasp_factor(kg, size))
    g.push_back(F.joint_limit_factor(kq, robot))
    v = gtsam.Values()
    v.insert(kX, rest)
    v.insert(kq, q0)
    v.insert(kg, grasp0)
    return _solve(g, v)


def nearest_placement(robot: Robot, support: gtsam.Pose3, support_size, size, x0: gtsam.Pose3) -> gtsam.Pose3:
    """`x0` moved to the point of the support's top face (inside its Pos margin) nearest the robot's base."""
    half = (1.0 - PLACEMENT_INSET) * 0.5 * np.asarray(support_size[:2], dtype=np.float64)
    base = support.transformTo(robot.base.translation())
    xy = np.clip(base[:2], -half, half)
    return gtsam.Pose3(x0.rotation(), np.array([xy[0], xy[1], x0.translation()[2]]))


def place_error(
    robot: Robot, support: gtsam.Pose3, support_size, size, q0: np.ndarray, grasp0: gtsam.Pose3,
    X0: gtsam.Pose3, x0: gtsam.Pose3,
) -> float:
    """LM error of putting a held block anywhere Pos allows on a support at `support`, with any grasp.

    Two starts, the smaller error kept: the warm start's placement (the support's centre) and the same moved
    to the support's point nearest the robot, where a far table is in reach if anywhere.
    """
    kX, kq, kg, kx = 0, 1, 2, 3
    g = gtsam.NonlinearFactorGraph()
    g.push_back(F.pose_diff_fixed_factor(kX, kx, support))
    g.push_back(F.placement_factor(kx, support_size, size))
    g.push_back(F.pose_diff_gripper_factor(kX, kq, kg, robot))
    g.push_back(F.grasp_factor(kg, size))
    g.push_back(F.joint_limit_factor(kq, robot))
    best = np.inf
    for x in (x0, nearest_placement(robot, support, support_size, size, x0)):
        v = gtsam.Values()
        v.insert(kX, support.compose(x) if x is not x0 else X0)
        v.insert(kq, q0)
        v.insert(kg, grasp0)
        v.insert(kx, x)
        best = min(best, _solve(g, v))
    return best


def reach_errors(
    scene: Scene, frames: list[dict[str, Parent]], poses: list[Poses], robots: dict[str, Robot],
    starts: list[dict[str, Start]],
) -> list[dict[str, float]]:
    """Per keyframe and robot: the error of its pick or release there (`pick_error`, `place_error`).

    A handover keeps the warm start's IK miss (both grippers move, so there is no fixed target to free); a robot
    that picks or releases nothing at a keyframe gets 0, as its start error does.
    """
    out: list[dict[str, float]] = []
    for t, parents in enumerate(frames):
        here = {r: 0.0 for r in robots}
        for r, robot in robots.items() if t > 0 else ():
            mine = Parent("gripper", r)
            for o, p in parents.items():
                old = frames[t - 1][o]
                if (p == mine) == (old == mine):
                    continue  # r neither picks nor releases o at t
                if p.kind == "gripper" and old.kind == "gripper":
                    here[r] = starts[t][r][1]
                    continue
                size = scene.object(o).size
                q0 = starts[t][r][0]
                if p == mine:
                    here[r] = pick_error(robot, poses[t - 1][o][0], size, q0, poses[t][o][1])
                else:
                    if p.kind == "table":
                        support, support_size = scene.table(p.name).pose3, scene.table(p.name).size
                    else:
                        support, support_size = poses[t][p.name][0], scene.object(p.name).size
                    here[r] = place_error(robot, support, support_size, size, q0, poses[t - 1][o][1],
                                          poses[t][o][0], poses[t][o][1])
        out.append(here)
    return out


def plan_reach(scene: Scene, actions: list[Action]) -> tuple[list[dict[str, Parent]], list[dict[str, Start]], list[dict[str, float]]]:
    """A plan's keyframes, the warm start's robot starts (configuration, IK miss) and the reach errors, as the
    builder makes the start: for measuring one against the other (bench/bench_reach.py)."""
    frames = simulate(scene, actions)
    robots = {r.name: Robot(r.pose3) for r in scene.robots}
    home = next(iter(robots.values())).arm.neutral if robots else np.zeros(7)
    poses = plan_poses(scene, frames, robots)
    starts = robot_starts(scene, frames, poses, robots, home)
    return frames, starts, reach_errors(scene, frames, poses, robots, starts)
