"""Initial values for a manipulation NLP from the plan itself: where things should roughly be.

LM is local, so the start matters. Objects stay where they are until picked, ride in the
gripper at the pose they were picked from, and are put at the centre of their new support
with the world yaw they were carried at; relative poses are made consistent with that. A
top grasp is taken about whichever of the block's four yaws the robot reaches best, and each
robot that touches an object at a keyframe starts from the best of a few IK solutions (small
LMs from the home pose and from home turned toward the target), so the start sits on an IK
branch inside the joint limits. The start changes no constraint, only where the search begins.
"""

from __future__ import annotations

import gtsam
import numpy as np

from manip_factors import factors as F
from manip_factors.actions import Parent
from manip_factors.robot import Robot
from manip_factors.scene import Scene, yaw_pose

GRASP_BITE = 0.015  # how deep the TCP starts inside the grasped face
HANDOVER_HEIGHT = 0.35  # handovers start midway between the two bases, this high


def top_grasp(size: tuple[float, float, float]) -> gtsam.Pose3:
    """The block's pose in the TCP frame for a grasp on its top face (upside down, centre ahead)."""
    return gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.array([0.0, 0.0, 0.5 * size[2] - GRASP_BITE]))


def side_grasp(size: tuple[float, float, float]) -> gtsam.Pose3:
    """The block's pose in the TCP frame for a grasp on its -x face (approach along the block's +x)."""
    return gtsam.Pose3(gtsam.Rot3.Ry(-np.pi / 2), np.array([0.0, 0.0, 0.5 * size[0] - GRASP_BITE]))


def handover_pose(scene: Scene, giver: str, taker: str) -> gtsam.Pose3:
    """Upright, midway between the two bases, its x axis pointing away from the taker."""
    g, t = np.array(scene.robot(giver).base[:2]), np.array(scene.robot(taker).base[:2])
    mid = 0.5 * (g + t)
    d = g - t
    return yaw_pose(mid[0], mid[1], HANDOVER_HEIGHT, float(np.arctan2(d[1], d[0])))


def ik(robot: Robot, target: gtsam.Pose3, start: np.ndarray, iterations: int = 50) -> tuple[np.ndarray, float]:
    """LM IK from `start`: the configuration and its error (pose mismatch and joint-limit violation)."""
    kX, kq, kx = 0, 1, 2
    g = gtsam.NonlinearFactorGraph()
    g.push_back(F.pose_diff_gripper_term(kX, kq, kx, robot).factor())
    g.push_back(F.ref_pose_factor(kX, target))
    g.push_back(F.ref_pose_factor(kx, gtsam.Pose3()))
    g.push_back(F.joint_limit_term(kq, robot).factor())
    v = gtsam.Values()
    v.insert(kX, target)
    v.insert(kq, start)
    v.insert(kx, gtsam.Pose3())
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    result = gtsam.LevenbergMarquardtOptimizer(g, v, params).optimize()
    return result.atVector(kq), g.error(result)


def ik_seeds(robot: Robot, target: gtsam.Pose3, home: np.ndarray) -> list[np.ndarray]:
    """IK starts: the home pose, and home with the base joint turned toward the target."""
    local = robot.base.transformTo(target.translation())
    turned = home.copy()
    turned[0] = np.clip(np.arctan2(local[1], local[0]), robot.arm.lower[0], robot.arm.upper[0])
    return [home, turned]


def best_ik(robot: Robot, targets: list[gtsam.Pose3], home: np.ndarray) -> tuple[int, np.ndarray, float]:
    """The target (index) the robot reaches best, its configuration and IK error, over every IK seed."""
    best = (np.inf, 0, home)
    for i, target in enumerate(targets):
        for seed in ik_seeds(robot, target, home):
            q, error = ik(robot, target, seed)
            if error < best[0]:
                best = (error, i, q)
    return best[1], best[2], best[0]


def top_grasps(size: tuple[float, float, float]) -> list[gtsam.Pose3]:
    """The top grasp about each of the block's four yaws (fingers on one pair of side faces or the other)."""
    return [gtsam.Pose3(gtsam.Rot3.Yaw(k * np.pi / 2), np.zeros(3)).compose(top_grasp(size)) for k in range(4)]


Poses = dict[str, tuple[gtsam.Pose3, gtsam.Pose3]]  # object -> (absolute, relative) start value


def plan_poses(scene: Scene, frames: list[dict[str, Parent]], robots: dict[str, Robot] | None = None) -> list[Poses]:
    """(absolute, relative) start values of every object at every keyframe; `robots` choose their grasps."""
    out: list[Poses] = []
    for t in range(len(frames)):
        here: Poses = {}
        for o in scene.objects:
            _plan_pose(scene, frames, out, here, t, o.name, robots or {})
        out.append(here)
    return out


def _yaw(pose: gtsam.Pose3) -> float:
    return float(pose.rotation().yaw())


def _plan_pose(
    scene: Scene,
    frames: list[dict[str, Parent]],
    before: list[Poses],
    here: Poses,
    t: int,
    name: str,
    robots: dict[str, Robot],
):
    """Start value of one object at keyframe t (its support first, when it rests on another object)."""
    if name in here:
        return here[name]
    obj, p = scene.object(name), frames[t][name]
    old = frames[t - 1][name] if t > 0 else None
    if t == 0:
        X, x = scene.start_pose(name), scene.start_relative(name)
    elif old == p:
        X, x = before[t - 1][name]
    elif p.kind == "gripper" and old.kind == "gripper":
        X, x = handover_pose(scene, old.name, p.name), side_grasp(obj.size)
    elif p.kind == "gripper":
        X = before[t - 1][name][0]
        grasps = top_grasps(obj.size)
        x = grasps[0]
        if p.name in robots:
            home = robots[p.name].arm.neutral
            x = grasps[best_ik(robots[p.name], [X.compose(g.inverse()) for g in grasps], home)[0]]
    elif p.kind == "table":
        table = scene.table(p.name)
        carried = _yaw(before[t - 1][name][0]) - _yaw(table.pose3)
        x = yaw_pose(0.0, 0.0, 0.5 * (table.size[2] + obj.size[2]), carried)
        X = table.pose3.compose(x)
    else:
        below = _plan_pose(scene, frames, before, here, t, p.name, robots)[0]
        carried = _yaw(before[t - 1][name][0]) - _yaw(below)
        x = yaw_pose(0.0, 0.0, 0.5 * (scene.object(p.name).size[2] + obj.size[2]), carried)
        X = below.compose(x)
    here[name] = (X, x)
    return here[name]


Start = tuple[np.ndarray, float]  # a robot's start configuration and its IK error (0 where it reaches for nothing)


def robot_starts(
    scene: Scene, frames: list[dict[str, Parent]], poses: list[dict], robots: dict[str, Robot], home: np.ndarray
) -> list[dict[str, Start]]:
    """Start configuration of every robot at every keyframe: IK to the block it holds or lets go, else home.

    Each comes with the IK's final error: how far the best start misses the grasp it aims at, the plan's
    own first guess at whether the robot reaches there.
    """
    out = []
    for t, parents in enumerate(frames):
        qs: dict[str, Start] = {}
        for r in robots:
            mine = Parent("gripper", r)
            target = None
            for o, p in parents.items():
                if p == mine:  # holds o at t: X_t = gripper ∘ x_t
                    X, x = poses[t][o]
                    target = X.compose(x.inverse())
                elif t > 0 and frames[t - 1][o] == mine:  # lets go of o at t: X_t = gripper ∘ x_{t-1}
                    target = poses[t][o][0].compose(poses[t - 1][o][1].inverse())
            if t == 0 or target is None:
                qs[r] = (home.copy(), 0.0)
            else:
                _, q, error = best_ik(robots[r], [target], home)
                qs[r] = (q, float(error))
        out.append(qs)
    return out


def home_config(robots: dict[str, Robot]) -> np.ndarray:
    """The configuration every robot starts from (the Panda's neutral pose; zeros for a scene without robots)."""
    return next(iter(robots.values())).arm.neutral if robots else np.zeros(7)


def plan_start(
    scene: Scene, frames: list[dict[str, Parent]], robots: dict[str, Robot]
) -> tuple[list[Poses], list[dict[str, Start]]]:
    """The builder's start values of a plan: every object's poses and every robot's start at every keyframe."""
    poses = plan_poses(scene, frames, robots)
    return poses, robot_starts(scene, frames, poses, robots, home_config(robots))
