"""Domain restarts for manipulation NLPs: other IK branches and other grasp faces, not noise on everything.

Measured on 15 labelled conflicts of Train NLPs, 20 starts each: Gaussian perturbation of every
variable solved 7 of them at least once, this sampler 9, and each found some the other missed,
so `SolverConfig(sampler=restart_sampler)` takes every other restart from here. It is an
option, not the default: with it, labelling's fake-conflict share by `bench/bench_labels.py`
(whose attack is Gaussian) was not lower on the NLPs measured.
"""

from __future__ import annotations

from collections.abc import Sequence

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP
from manip_factors.robot import panda_arm


def restart_sampler(nlp: FactoredNLP, keys: Sequence[int], rng: np.random.Generator) -> gtsam.Values:
    """The initial values with each robot configuration drawn uniformly within its joint limits
    and each gripper-held relative pose turned by a random multiple of 90° about the block's z
    (one turn per block, so the keyframes of one hold stay alike)."""
    arm = panda_arm()
    start = gtsam.Values(nlp.values)
    turns: dict[str, gtsam.Pose3] = {}
    for k in keys:
        variable = nlp.variables[k]
        if variable.kind == "robot_q":
            start.update(k, rng.uniform(arm.lower, arm.upper))
        elif variable.kind == "object_rel" and _held(nlp, k):
            entity = str(variable.meta.get("entity"))
            if entity not in turns:
                turns[entity] = gtsam.Pose3(gtsam.Rot3.Yaw(float(rng.integers(4)) * np.pi / 2), np.zeros(3))
            start.update(k, start.atPose3(k).compose(turns[entity]))
    return start


def _held(nlp: FactoredNLP, key: int) -> bool:
    """The relative pose of an object in a gripper (its PoseDiff or a Grasp reads it)."""
    return any(nlp.constraints[i].kind in ("PoseDiffGripper", "Grasp") for i in nlp.constraints_of(key))
