"""Domain restarts: robot configurations redrawn within limits, held blocks turned by quarter turns."""

from __future__ import annotations

import numpy as np

from manip_factors.builder import build_nlp
from manip_factors.restarts import restart_sampler
from manip_factors.robot import panda_arm
from tests.test_manip_builder import FEASIBLE_PLANS, two_arm_scene


def test_sampler_redraws_configurations_and_turns_held_blocks() -> None:
    nlp = build_nlp(two_arm_scene(), next(iter(FEASIBLE_PLANS.values())))
    keys = nlp.keys
    a = restart_sampler(nlp, keys, np.random.default_rng(3))
    b = restart_sampler(nlp, keys, np.random.default_rng(3))
    arm, turned_by = panda_arm(), {}
    for k in keys:
        v = nlp.variables[k]
        if v.kind == "robot_q":
            q = a.atVector(k)
            assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
            assert np.array_equal(q, b.atVector(k))  # the same generator gives the same start
        elif v.kind == "object_rel" and any(nlp.constraints[i].kind == "Grasp" for i in nlp.constraints_of(k)):
            turn = nlp.values.atPose3(k).between(a.atPose3(k))
            yaw = turn.rotation().yaw()
            assert np.isclose(np.mod(yaw, np.pi / 2), 0.0, atol=1e-9) or np.isclose(np.mod(yaw, np.pi / 2), np.pi / 2)
            assert np.allclose(turn.translation(), 0.0, atol=1e-12)
            turned_by.setdefault(v.meta["entity"], yaw)
        elif v.kind == "object_abs":
            assert a.atPose3(k).equals(nlp.values.atPose3(k), 0.0)  # absolute poses are left alone
    assert turned_by  # the plan holds a block, and its grasp was considered


def test_only_the_given_keys_change() -> None:
    nlp = build_nlp(two_arm_scene(), next(iter(FEASIBLE_PLANS.values())))
    q_keys = [k for k in nlp.keys if nlp.variables[k].kind == "robot_q"]
    start = restart_sampler(nlp, q_keys[:1], np.random.default_rng(0))
    for k in q_keys[1:]:
        assert np.array_equal(start.atVector(k), nlp.values.atVector(k))
