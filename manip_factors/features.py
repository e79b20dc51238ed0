"""Initial feature vectors z⁰ of manipulation variables (paper §V-B).

z⁰ = [one-hot semantic class (6) | class data, zero-padded] of fixed size FEATURE_DIM. The
class data is what the variable's unary constraints and its geometry say — never a time
index nor an entity identity, so the GNN generalises to more objects, robots and steps:

| class       | variable                                   | data                                   |
| ----------- | ------------------------------------------ | -------------------------------------- |
| robot       | q[r]@t                                     | base pose (xyz, quaternion wxyz)       |
| rel_ref     | x[o]@0, start pose (Ref)                   | start pose in the world (7)            |
| abs         | X[o]@t                                     | box size (3)                           |
| rel_grasp   | x[o]@t, just grasped (Grasp)               | box size (3)                           |
| rel_place   | x[o]@t, just placed (Pos)                  | box size (3), support size (3), support pose if a table (7) |
| rel_equal   | x[o]@t, parent unchanged (Equal)           | —                                      |
"""

from __future__ import annotations

from typing import Literal

import gtsam
import numpy as np

VarClass = Literal["robot", "rel_ref", "abs", "rel_grasp", "rel_place", "rel_equal"]
CLASSES: tuple[VarClass, ...] = ("robot", "rel_ref", "abs", "rel_grasp", "rel_place", "rel_equal")
FEATURE_DIM = 6 + 13


def pose7(pose: gtsam.Pose3) -> np.ndarray:
    """Translation and unit quaternion (w, x, y, z) of a pose."""
    q = pose.rotation().toQuaternion()
    return np.concatenate([pose.translation(), [q.w(), q.x(), q.y(), q.z()]])


def features(
    cls: VarClass,
    pose: gtsam.Pose3 | None = None,
    size: tuple[float, float, float] | None = None,
    support_size: tuple[float, float, float] | None = None,
) -> np.ndarray:
    """z⁰ of one variable: its class one-hot, then size, support size and pose where given."""
    z = np.zeros(FEATURE_DIM)
    z[CLASSES.index(cls)] = 1.0
    data = [np.asarray(v, dtype=np.float64) for v in (size, support_size) if v is not None]
    if pose is not None:
        data.append(pose7(pose))
    flat = np.concatenate(data) if data else np.zeros(0)
    z[6 : 6 + flat.size] = flat
    return z
