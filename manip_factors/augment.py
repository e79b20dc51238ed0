"""Training-time augmentation: the whole manipulation scene turned about the vertical and shifted in the plane.

Moving every table, robot and object by one rigid motion about the z axis changes no constraint's
feasibility (gravity keeps its direction), only the world-frame poses in z⁰: a robot's base, an
object's start pose, a table support's pose and an object's initial pose X⁰. A GNN that sees each
scene at random such placements cannot learn where things stand in the world, only where they stand
relative to each other, which is what decides reach and collision. Joint angles and relative poses
are left as they are.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gtsam_fnlp.records import GraphRecord
from manip_factors.features import CLASSES, DATA_DIM, VarClass

# Offset in z⁰ of each class's world-frame pose (xyz, quaternion wxyz; see manip_factors.features).
WORLD_POSE: dict[VarClass, int] = {
    "robot": 6,  # base pose
    "rel_ref": 6,  # start pose in the world
    "rel_place": 12,  # the support's pose, when the support is a table (zeros otherwise)
    "abs": 6 + DATA_DIM,  # X⁰, the initial world pose
}
SHIFT_STD = 0.5  # metres: the spread of the plane shift, about the size of a scene


def planar_motion(poses: np.ndarray, yaw: float, shift: np.ndarray) -> np.ndarray:
    """Poses (N, 7) moved by the rotation `yaw` about z, then the shift (x, y); all-zero rows stay zero."""
    out = poses.copy()
    c, s = np.cos(yaw), np.sin(yaw)
    real = np.linalg.norm(poses[:, 3:7], axis=1) > 0.5  # a zero row is an empty slot, not a pose
    p = poses[real]
    out[real, 0] = c * p[:, 0] - s * p[:, 1] + shift[0]
    out[real, 1] = s * p[:, 0] + c * p[:, 1] + shift[1]
    hw, hz = np.cos(yaw / 2), np.sin(yaw / 2)  # q_yaw = (hw, 0, 0, hz), applied on the left: q_yaw ⊗ q
    w, x, y, z = p[:, 3], p[:, 4], p[:, 5], p[:, 6]
    out[real, 3] = hw * w - hz * z
    out[real, 4] = hw * x - hz * y
    out[real, 5] = hw * y + hz * x
    out[real, 6] = hw * z + hz * w
    return out


def augment_record(record: GraphRecord, rng: np.random.Generator) -> GraphRecord:
    """`record` with its scene at a random planar placement (yaw uniform, shift Gaussian); labels unchanged."""
    yaw = float(rng.uniform(-np.pi, np.pi))
    shift = rng.normal(0.0, SHIFT_STD, size=2)
    z = record.features.astype(np.float64, copy=True)
    cls = np.argmax(z[:, : len(CLASSES)], axis=1)
    for name, o in WORLD_POSE.items():
        rows = cls == CLASSES.index(name)
        z[rows, o : o + 7] = planar_motion(z[rows, o : o + 7], yaw, shift)
    return dataclasses.replace(record, features=z.astype(record.features.dtype))
