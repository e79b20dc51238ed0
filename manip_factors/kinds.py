"""The manipulation domain's vocabulary: its variable and constraint kinds, and the families its rules read.

The builder names every variable and constraint with one of these kinds, the dataset schema lists them (the
GNN's vocabulary), and the Expert, the descriptions and the symbolic lifting read a kind's family from here, never
from a prefix of its name.
"""

from __future__ import annotations

# a robot's joints; an object's world pose; its pose in its parent
VARIABLE_KINDS = ("robot_q", "object_abs", "object_rel")

POSE_DIFF = ("PoseDiffTable", "PoseDiffGripper", "PoseDiffObject")  # X = parent ∘ x, by the parent's kind
KIN = ("KinTable", "KinGripper", "KinObject")  # a switch to a new parent keeps the world pose, by the old parent's kind
COLLISION = (
    "CollisionRobotRobot",
    "CollisionRobotTable",
    "CollisionRobotObject",
    "CollisionObjectObject",
    "CollisionObjectTable",
)
CONSTRAINT_KINDS = ("Ref", "JointLimits", "Equal", "Grasp", "Pos", *POSE_DIFF, *KIN, *COLLISION)

KIN_OF = dict(zip(POSE_DIFF, KIN))  # the Kin of a switch away from a parent, keyed by that parent's PoseDiff
SWITCH = frozenset({*KIN, "Grasp", "Pos"})  # the constraints a kinematic switch adds at its keyframe
# kept by every plan; a description names them only in short conflicts
BOOKKEEPING = frozenset({"Equal", "JointLimits", "Ref"})
