"""Domain restarts: robot configurations redrawn within limits, held blocks turned by quarter turns."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from manip_factors.builder import build_nlp
from manip_factors.restarts import restart_sampler
from manip_factors.robot import panda_arm
from tests.manip.test_manip_builder import FEASIBLE_PLANS, two_arm_scene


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


def test_grasp_turns_turn_each_held_block_to_its_other_faces_and_nothing_else() -> None:
    from manip_factors.restarts import AIM_SEEDS, grasp_turns

    nlp = build_nlp(two_arm_scene(), next(iter(FEASIBLE_PLANS.values())))
    keys = nlp.keys
    held = {
        k
        for k in keys
        if nlp.variables[k].kind == "object_rel"
        and any(nlp.constraints[i].kind == "Grasp" for i in nlp.constraints_of(k))
    }
    entities = {nlp.variables[k].meta["entity"] for k in held}
    starts = grasp_turns(nlp, keys)
    turned = 3 * (1 + (len(entities) if len(entities) > 1 else 0))
    # each turn as it is, then with the arms aimed at it from each IK seed (every hold here is in a gripper)
    assert len(starts) == turned * (1 + len(AIM_SEEDS)) and len(grasp_turns(nlp, keys, aim=False)) == turned
    for n, start in enumerate(starts[:3], start=1):  # every held block alike, a quarter turn more each time
        for k in keys:
            if k in held:
                turn = nlp.values.atPose3(k).between(start.atPose3(k))
                assert np.isclose(turn.rotation().yaw() % (2 * np.pi), n * np.pi / 2, atol=1e-9)
                assert np.allclose(turn.translation(), 0.0, atol=1e-12)
            elif nlp.variables[k].kind == "robot_q":
                assert np.array_equal(start.atVector(k), nlp.values.atVector(k))  # the arms stay at their warm start
            else:
                assert start.atPose3(k).equals(nlp.values.atPose3(k), 0.0)
    free = [k for k in keys if k not in held and nlp.variables[k].kind != "robot_q"]
    assert grasp_turns(nlp, free) == []  # nothing held: nothing to turn


def test_a_pick_that_another_grasp_face_solves_is_no_conflict() -> None:
    """+Robots NLP 2000069: its third arm's pick of b3 beside obstacle o2 failed LM from the warm start's grasp
    and from every Gaussian verification restart, so the labeller kept it as a conflict; a quarter turn of the
    grasp solves it, and the default verification now refutes it with a witness."""

    from gtsam_fnlp import FeasibilityOracle
    from manip_factors.builder import LABEL_SOLVER
    from manip_factors.generate import random_problem

    nlp = build_nlp(*random_problem("robots", 2000069))
    names = {nlp.variables[k].name: k for k in nlp.keys}
    pick = [names[n] for n in ("X[b3]@1", "X[o2]@1", "q[r3]@1", "x[b3]@0", "x[b3]@1", "x[o2]@0", "x[o2]@1")]
    gaussian = FeasibilityOracle(nlp, config=LABEL_SOLVER.replace(verify={"starts": None, "search": None}))
    assert not gaussian.is_feasible(pick) and gaussian.verify(pick)  # the old verification let it through
    oracle = FeasibilityOracle(nlp, config=LABEL_SOLVER)
    assert not oracle.is_feasible(pick)
    assert oracle.verify(pick) is False and oracle.witness(pick) is not None


def test_an_arm_aimed_at_a_turned_grasp_poses_the_block_where_it_was() -> None:
    """After a turn, each arm that holds a turned block is solved by IK for it, from each seed: its gripper pose
    composed with the turned grasp gives the block's pose, which the turned start alone misses by the turn; nothing
    else moves."""
    from gtsam_fnlp.factors import Term
    from manip_factors.constraints import pose_diff_gripper
    from manip_factors.restarts import AIM_SEEDS, arms_aimed, grasp_turns, held

    nlp = build_nlp(two_arm_scene(), next(iter(FEASIBLE_PLANS.values())))
    keys = nlp.keys
    turned_keys = [k for k in keys if nlp.variables[k].kind == "object_rel" and held(nlp, k)]
    poses = [i for i, term in nlp.terms.items() if isinstance(term, Term) and term.residual.func is pose_diff_gripper]
    assert poses

    def residual(i: int, values) -> float:
        term = nlp.terms[i]
        return float(np.linalg.norm(term.residual(*(read(values, k) for read, k in zip(term.readers, term.keys)))[0]))

    turned = grasp_turns(nlp, keys, aim=False)[0]  # every held block a quarter turn on
    for seed in AIM_SEEDS:
        aimed = arms_aimed(nlp, keys, turned, turned_keys, seed)
        assert aimed is not None
        moved = [
            k
            for k in keys
            if nlp.variables[k].kind == "robot_q" and not np.array_equal(aimed.atVector(k), turned.atVector(k))
        ]
        assert moved  # some arm was aimed
        assert all(aimed.atPose3(k).equals(turned.atPose3(k), 0.0) for k in keys if nlp.variables[k].kind != "robot_q")
        for i in poses:
            if nlp.constraints[i].keys[1] in moved:
                assert residual(i, aimed) < 0.1 * residual(i, turned)
    assert arms_aimed(nlp, keys, nlp.values, []) is None  # nothing turned: no arm to aim


@pytest.mark.parametrize(
    ("setting", "seed", "conflict"),
    [
        ("train", 5400057, ("x[b2]@0", "x[o1]@0", "q[r2]@1", "X[b2]@1", "x[b2]@1", "X[o1]@1", "x[o1]@1")),
        ("robots", 5200060, ("X[b3]@1", "X[o2]@1", "q[r2]@1", "x[b3]@0", "x[o2]@0", "x[b3]@1", "x[o2]@1")),
    ],
)
def test_a_conflict_that_a_turned_grasp_solves_only_with_the_arm_turned_too_is_refuted(
    setting: str, seed: int, conflict: tuple[str, ...]
) -> None:
    """Train NLP 5400057 (r2 picks b2 beside obstacle o1) and +Robots NLP 5200060 (r2 picks b3 beside o2): the
    labeller kept each pick as a 7-variable conflict, as LM failed from the warm start, every verification restart
    and the grasp's other faces with the arm where it was. A turn of the grasp with the arm solved by IK for it
    (from where it was, or from its neutral pose turned toward the block) is solved, so verification now refutes it."""
    from gtsam_fnlp import FeasibilityOracle
    from manip_factors.builder import LABEL_SOLVER
    from manip_factors.generate import random_problem
    from manip_factors.restarts import grasp_turns

    nlp = build_nlp(*random_problem(setting, seed))
    names = {nlp.variables[k].name: k for k in nlp.keys}
    pick = [names[n] for n in conflict]

    turned_only = functools.partial(grasp_turns, aim=False)  # the verification starts before arms were aimed
    before = FeasibilityOracle(nlp, config=LABEL_SOLVER.replace(verify={"starts": turned_only}))
    assert not before.is_feasible(pick) and before.verify(pick)  # the old verification let it through
    oracle = FeasibilityOracle(nlp, config=LABEL_SOLVER)
    assert not oracle.is_feasible(pick)
    assert oracle.verify(pick) is False
    witness = oracle.witness(pick)
    assert witness is not None and nlp.config.criterion.judge(nlp, nlp.induced_constraints(pick), witness).feasible


def test_an_arm_that_cannot_reach_the_turned_grasp_is_not_aimed() -> None:
    """The demo's conflict places b3 on t3, beyond r2's reach: no IK reaches the block at any turned grasp, so the
    verification gets the plain turns alone, not three more LM runs from the same arm configuration."""
    from manip_factors.demo import demo_scene
    from manip_factors.restarts import grasp_turns

    nlp = build_nlp(*demo_scene())
    names = {nlp.variables[k].name: k for k in nlp.keys}
    conflict = [names[n] for n in ("X[b3]@4", "q[r2]@4", "x[b3]@3", "x[b3]@4")]
    turns = grasp_turns(nlp, conflict, aim=False)
    assert len(turns) == 3 and len(grasp_turns(nlp, conflict)) == len(turns)
