"""Initial values for a manipulation NLP from the plan itself: where things should roughly be.

LM is local, so the start matters. Objects stay where they are until picked, ride in the
gripper at the pose they were picked from, and are put at the centre of their new support;
relative poses are made consistent with that; each robot that touches an object at a
keyframe starts from an IK solution for its grasp (a small LM from the home pose). The
start changes no constraint, only where the search begins.
"""

from __future__ import annotations

import gtsam
import numpy as np

from manip_factors import factors as F
from manip_factors.actions import Parent
from manip_factors.robot import Robot
from manip_factors.scene import Scene, yaw_pose

GRASP_CLEARANCE = 0.012  # the TCP sits this far below the top face of a grasped block


def grasp_depth(height: float) -> float:
    """Depth of a grasped block's centre along the TCP approach axis."""
    return 0.5 * height - GRASP_CLEARANCE


def grasp_pose(height: float) -> gtsam.Pose3:
    """A canonical top grasp: the block's pose in the TCP frame (upside down, centre ahead)."""
    return gtsam.Pose3(gtsam.Rot3.Rx(np.pi), np.array([0.0, 0.0, grasp_depth(height)]))


def ik(robot: Robot, target: gtsam.Pose3, start: np.ndarray, iterations: int = 50) -> np.ndarray:
    """A joint configuration whose world TCP pose is near `target` (the closest LM finds)."""
    kX, kq, kx = 0, 1, 2
    g = gtsam.NonlinearFactorGraph()
    g.push_back(F.pose_diff_gripper_factor(kX, kq, kx, robot))
    g.push_back(F.ref_pose_factor(kX, target))
    g.push_back(F.ref_pose_factor(kx, gtsam.Pose3()))
    g.push_back(F.joint_limit_factor(kq, robot))
    v = gtsam.Values()
    v.insert(kX, target)
    v.insert(kq, start)
    v.insert(kx, gtsam.Pose3())
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(iterations)
    return gtsam.LevenbergMarquardtOptimizer(g, v, params).optimize().atVector(kq)


def plan_poses(scene: Scene, frames: list[dict[str, Parent]]) -> list[dict[str, tuple[gtsam.Pose3, gtsam.Pose3]]]:
    """(absolute, relative) start values of every object at every keyframe."""
    out: list[dict[str, tuple[gtsam.Pose3, gtsam.Pose3]]] = []
    for t, parents in enumerate(frames):
        here: dict[str, tuple[gtsam.Pose3, gtsam.Pose3]] = {}

        def resolve(name: str) -> tuple[gtsam.Pose3, gtsam.Pose3]:
            if name in here:
                return here[name]
            obj, p = scene.object(name), parents[name]
            unchanged = t > 0 and frames[t - 1][name] == p
            if t == 0:
                X, x = scene.start_pose(name), scene.start_relative(name)
            elif p.kind == "gripper":
                X, x = out[t - 1][name][0], grasp_pose(obj.size[2])
            elif unchanged and p.kind == "table":
                X, x = out[t - 1][name]
            elif p.kind == "table":
                table = scene.table(p.name)
                x = yaw_pose(0.0, 0.0, 0.5 * (table.size[2] + obj.size[2]), 0.0)
                X = table.pose3.compose(x)
            else:
                below = resolve(p.name)[0]
                x = yaw_pose(0.0, 0.0, 0.5 * (scene.object(p.name).size[2] + obj.size[2]), 0.0)
                X = below.compose(x)
            here[name] = (X, x)
            return here[name]

        for o in scene.objects:
            resolve(o.name)
        out.append(here)
    return out


def robot_starts(
    scene: Scene, frames: list[dict[str, Parent]], poses: list[dict], robots: dict[str, Robot], home: np.ndarray
) -> list[dict[str, np.ndarray]]:
    """Start configuration of every robot at every keyframe: IK to what it touches, else home."""
    out = []
    for t, parents in enumerate(frames):
        qs = {}
        for r in robots:
            touched = [o for o, p in parents.items() if p == Parent("gripper", r)]
            if t > 0:
                touched += [o for o, p in frames[t - 1].items() if p == Parent("gripper", r) and parents[o] != p]
            if t == 0 or not touched:
                qs[r] = home.copy()
                continue
            X = poses[t][touched[0]][0]
            target = X.compose(grasp_pose(scene.object(touched[0]).size[2]).inverse())
            qs[r] = ik(robots[r], target, home)
        out.append(qs)
    return out
