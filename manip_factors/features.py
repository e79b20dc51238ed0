"""Initial feature vectors z⁰ of manipulation variables (paper §V-B).

z⁰ = [one-hot semantic class (6) | class data, zero-padded | initial value x⁰ | start error | reach error] of fixed
size FEATURE_DIM. The class data is what the variable's unary constraints and its geometry say — never a time
index nor an entity identity, so the GNN generalises to more objects, robots and steps:

| class       | variable                                   | data                                   |
| ----------- | ------------------------------------------ | -------------------------------------- |
| robot       | q[r]@t                                     | base pose (xyz, quaternion wxyz)       |
| rel_ref     | x[o]@0, start pose (Ref)                   | start pose in the world (7)            |
| abs         | X[o]@t                                     | box size (3)                           |
| rel_grasp   | x[o]@t, just grasped (Grasp)               | box size (3)                           |
| rel_place   | x[o]@t, just placed (Pos)                  | box size (3), support size (3), support pose if a table (7) |
| rel_equal   | x[o]@t, parent unchanged (Equal)           | —                                      |

Then INITIAL_DIM entries hold the variable's initial value x⁰, the start LM is given (a pose as
xyz + quaternion wxyz, a configuration's joint angles): the plan's own guess of where each thing is
at each step (`manip_factors.warmstart`), so a message over a robot and an object it must reach sees
both where they stand, one hop apart, not only at the ends of a chain of Equal and Kin constraints.

The start error is how far that start misses: log10(1 + e) of the IK error e with which a robot's x⁰ aims
at the grasp it holds or lets go of at that keyframe (0 where it reaches for nothing, and for objects).
Reach is what a message must otherwise work out from a base pose and an object pose in world
coordinates; the warm start has already tried it, and its miss is invariant to where the scene stands.

The start error aims at one guessed grasp and the support's centre, so it also fires where only that guess is out
of reach, and it sees no obstacle. The reach error (`manip_factors.reach`, `reach_errors(clear=True)`) frees what the
constraint leaves free and keeps what the step must clear: log10(1 + e) of the final error of the step's own small
NLP (joint limits, Grasp on a free grasp, at a release Pos on a free placement, a handover's second arm, and the
collision hinges of the arm and block against the tables and the objects still at their start).
"""

from __future__ import annotations

from typing import Literal

import gtsam
import numpy as np

VarClass = Literal["robot", "rel_ref", "abs", "rel_grasp", "rel_place", "rel_equal"]
CLASSES: tuple[VarClass, ...] = ("robot", "rel_ref", "abs", "rel_grasp", "rel_place", "rel_equal")
DATA_DIM = 13  # the longest class data: rel_place's sizes and support pose
INITIAL_DIM = 7  # x⁰: a pose (7) or a Panda configuration (7 joints)
START_ERROR = 6 + DATA_DIM + INITIAL_DIM  # the column of the start error
REACH_ERROR = START_ERROR + 1  # the column of the reach error
FEATURE_DIM = REACH_ERROR + 1


def pose7(pose: gtsam.Pose3) -> np.ndarray:
    """Translation and unit quaternion (w, x, y, z) of a pose."""
    q = pose.rotation().toQuaternion()
    return np.concatenate([pose.translation(), [q.w(), q.x(), q.y(), q.z()]])


def features(
    cls: VarClass,
    pose: gtsam.Pose3 | None = None,
    size: tuple[float, float, float] | None = None,
    support_size: tuple[float, float, float] | None = None,
    initial: gtsam.Pose3 | np.ndarray | None = None,
    start_error: float = 0.0,
    reach_error: float = 0.0,
) -> np.ndarray:
    """z⁰ of one variable: its class one-hot, then size, support size and pose where given, x⁰, start and reach error."""
    z = np.zeros(FEATURE_DIM)
    z[CLASSES.index(cls)] = 1.0
    data = [np.asarray(v, dtype=np.float64) for v in (size, support_size) if v is not None]
    if pose is not None:
        data.append(pose7(pose))
    flat = np.concatenate(data) if data else np.zeros(0)
    if flat.size > DATA_DIM:
        raise ValueError(f"{cls} data has {flat.size} entries; z⁰ holds {DATA_DIM}")
    z[6 : 6 + flat.size] = flat
    if initial is not None:
        x0 = pose7(initial) if isinstance(initial, gtsam.Pose3) else np.asarray(initial, dtype=np.float64).ravel()
        if x0.size > INITIAL_DIM:
            raise ValueError(f"an initial value of {x0.size} entries; z⁰ holds {INITIAL_DIM}")
        z[6 + DATA_DIM : 6 + DATA_DIM + x0.size] = x0
    for name, error in (("start", start_error), ("reach", reach_error)):
        if not np.isfinite(error) or error < 0:
            raise ValueError(f"a {name} error must be finite and non-negative, got {error}")
    z[START_ERROR] = np.log10(1.0 + start_error)
    z[REACH_ERROR] = np.log10(1.0 + reach_error)
    return z
