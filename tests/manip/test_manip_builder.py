"""The manipulation builder on pick/place/handover/stacking, the Expert's conflicts, the recording."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gtsam_fnlp import find_conflicts, load_nlp, save_nlp, verify_conflict
from gtsam_fnlp.rerun_log import recording_summary, recording_texts
from manip_factors.actions import Action, InvalidSequenceError
from manip_factors.builder import build_nlp
from manip_factors.datagen import label_nlp
from manip_factors.describe import describe_conflict, headline
from manip_factors.features import DATA_DIM, FEATURE_DIM, START_ERROR, features, pose7
from manip_factors.scene import MovableObject, RobotPlacement, Scene, Table
from manip_factors.viz import record


def two_arm_scene(far_table_x: float = -1.6) -> Scene:
    """r1 and r2 face each other; t1 near r1, t2 near r2, t3 at `far_table_x` (beyond both if far)."""
    return Scene(
        tables=(
            Table("t1", (0.3, -0.25, -0.025, 0.0), (0.35, 0.35, 0.05)),
            Table("t2", (-0.3, 0.25, -0.025, 0.0), (0.35, 0.35, 0.05)),
            Table("t3", (far_table_x, 0.0, -0.025, 0.0), (0.3, 0.3, 0.05)),
        ),
        objects=(
            MovableObject("b1", "block", (0.05, 0.05, 0.05), "t1", (0.0, 0.0, 0.2)),
            MovableObject("b2", "block", (0.05, 0.05, 0.06), "t2", (0.05, -0.05, -0.3)),
        ),
        robots=(
            RobotPlacement("r1", (0.0, -0.55, 0.0, math.pi / 2)),
            RobotPlacement("r2", (0.0, 0.55, 0.0, -math.pi / 2)),
        ),
    )


FEASIBLE_PLANS = {
    "pick": [Action("pick", "r1", "b1")],
    "pick_place": [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t2")],
    "stack": [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="b2")],
    "handover": [Action("pick", "r1", "b1"), Action("handover", "r2", "b1", giver="r1")],
}


@pytest.mark.parametrize("plan", sorted(FEASIBLE_PLANS))
def test_feasible_plans_solve_with_small_residual(plan: str) -> None:
    nlp = build_nlp(two_arm_scene(), FEASIBLE_PLANS[plan])
    result = nlp.solve()
    assert result.feasible, nlp.constraints[result.worst_constraint].name
    assert result.worst_score <= 1.0  # every residual within its tolerance
    steps = len(FEASIBLE_PLANS[plan]) + 1
    assert len(nlp) == steps * (2 + 2 * 2)  # per keyframe: 2 robots, 2 objects × (X, x)


def test_unreachable_target_is_found_and_named() -> None:
    plan = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")]
    nlp = build_nlp(two_arm_scene(), plan)
    assert not nlp.is_feasible()
    (conflict,) = find_conflicts(nlp, method="quickxplain")
    assert verify_conflict(nlp, conflict.variables).ok
    names = {nlp.variables[k].name for k in conflict.variables}
    assert "q[r1]@2" in names and "X[b1]@2" in names  # the robot and the object at the place step
    kinds = {nlp.constraints[i].kind for i in conflict.constraints}
    assert {"Pos", "KinGripper"} <= kinds
    text = describe_conflict(nlp, conflict)
    assert "place b1 on t3 with r1" in text and "r1" in headline(nlp, conflict) and "b1" in headline(nlp, conflict)


def test_expert_conflicts_are_minimal_and_cheaper() -> None:
    plan = [
        Action("pick", "r1", "b1"),
        Action("place", "r1", "b1", support="t1"),
        Action("pick", "r2", "b2"),
        Action("place", "r2", "b2", support="t3"),
    ]
    nlp = build_nlp(two_arm_scene(far_table_x=1.8), plan)
    expert = find_conflicts(nlp, method="expert")
    qx = find_conflicts(nlp, method="quickxplain")
    assert len(expert) == 1 and len(qx) == 1
    assert verify_conflict(nlp, expert[0].variables).ok
    assert expert[0].stats.solves > 0 and expert.stats.seconds > 0
    assert expert.stats.solves <= qx.stats.solves


def test_prefix_first_expert_labels_without_restarting_the_whole_plan() -> None:
    # the place at step 2 is out of reach; step 3 comes after it
    plan = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3"), Action("pick", "r2", "b2")]
    nlp = build_nlp(two_arm_scene(), plan)
    whole = frozenset(nlp.keys)
    found, oracle = label_nlp(nlp, 1, whole_first=False)
    baseline, baseline_oracle = label_nlp(build_nlp(two_arm_scene(), plan), 1)
    assert [c for c, _ in found] == [c for c, _ in baseline]
    assert verify_conflict(nlp, found[0][0]).ok
    assert whole in oracle._provisional and whole not in oracle._known  # screened by one run, never restarted
    assert whole in baseline_oracle._known
    assert oracle.solves < baseline_oracle.solves
    feasible, _ = label_nlp(build_nlp(two_arm_scene(), FEASIBLE_PLANS["pick_place"]), 1, whole_first=False)
    assert feasible == []


def test_features_have_no_time_index_nor_identity() -> None:
    nlp = build_nlp(two_arm_scene(), FEASIBLE_PLANS["pick_place"])
    by = {v.name: v.features for v in nlp.variables.values()}
    assert all(z.shape == (FEATURE_DIM,) for z in by.values())
    data = slice(0, 6 + DATA_DIM)  # class and class data; x⁰ follows
    np.testing.assert_array_equal(by["X[b1]@0"][data], by["X[b1]@2"][data])  # same class and size, any step
    np.testing.assert_array_equal(by["x[b2]@1"], by["x[b2]@2"])  # unchanged parent: 'rel_equal', and not moved
    assert not np.array_equal(by["x[b1]@1"][data], by["x[b1]@2"][data])  # grasped vs placed
    for key, v in nlp.variables.items():  # the rest is the start LM is given, whatever the step
        x0 = pose7(nlp.values.atPose3(key)) if v.kind != "robot_q" else nlp.values.atVector(key)
        np.testing.assert_allclose(v.features[6 + DATA_DIM :][: len(x0)], x0)
    assert not np.array_equal(by["X[b1]@0"], by["X[b1]@2"])  # b1 was moved in between


def test_the_start_error_says_where_the_warm_start_misses_its_grasp() -> None:
    """log10(1 + IK error) of a robot's start: 0 where it reaches for nothing, large where its target is out of reach."""
    plan = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")]  # t3 is 1.6 m from r1
    miss = {v.name: float(v.features[START_ERROR]) for v in build_nlp(two_arm_scene(), plan).variables.values()}
    assert miss["q[r1]@0"] == miss["q[r2]@1"] == miss["q[r2]@2"] == 0.0  # home: nothing to reach
    assert miss["q[r1]@1"] < 1.0  # the pick on t1, next to r1
    assert miss["q[r1]@2"] > 3.0  # letting go on the far t3
    assert all(m == 0.0 for k, m in miss.items() if not k.startswith("q["))
    reachable = build_nlp(two_arm_scene(far_table_x=-0.3), plan)  # t3 at t2's x, within reach
    assert max(float(v.features[START_ERROR]) for v in reachable.variables.values()) < 1.0
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="start error must be finite and non-negative"):
            features("robot", start_error=bad)


def test_invalid_plans_are_refused_with_the_step() -> None:
    with pytest.raises(InvalidSequenceError, match=r"step 2.*r1 does not hold b2"):
        build_nlp(two_arm_scene(), [Action("pick", "r1", "b1"), Action("place", "r1", "b2", support="t1")])
    with pytest.raises(InvalidSequenceError, match="no robot named 'r9'"):
        build_nlp(two_arm_scene(), [Action("pick", "r9", "b1")])


def test_scene_and_nlp_round_trip(tmp_path) -> None:
    scene = two_arm_scene()
    scene.save(tmp_path / "scene.json")
    assert Scene.load(tmp_path / "scene.json") == scene
    nlp = build_nlp(scene, FEASIBLE_PLANS["stack"])
    save_nlp(nlp, tmp_path / "nlp.json")  # Python factors: stored as the builder's spec, rebuilt on load
    back = load_nlp(tmp_path / "nlp.json")
    assert [c.name for c in back.constraints] == [c.name for c in nlp.constraints]
    assert back.is_feasible()


def test_recording_has_scene_graph_and_conflict(tmp_path) -> None:
    scene = two_arm_scene()
    plan = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")]
    nlp = build_nlp(scene, plan)
    conflicts = find_conflicts(nlp, method="expert")
    path = record(tmp_path / "m.rrd", scene, plan, nlp, conflicts, values=nlp.solve().values)
    summary = recording_summary(path)
    for entity in ("/world/tables", "/world/objects/b1", "/world/robots/r1", "/factor_graph", "/log/conflicts"):
        assert entity in summary, sorted(summary)
    assert "Capsules3D:radii" in summary["/world/robots/r1/collision"]
    assert "Mesh3D:vertex_positions" in summary["/world/robots/r1/links/panda_link1_0/mesh"]
    assert "GraphNodes:colors" in summary["/factor_graph"]
    (text,) = recording_texts(path, "/log/conflicts")
    assert "place b1 on t3 with r1" in text


def test_generators_always_terminate_and_are_deterministic() -> None:
    from manip_factors.generate import SETTINGS, random_problem

    for name in SETTINGS:
        for seed in range(1000, 1060):  # 1024 once looped forever on a crowded layout
            scene, plan = random_problem(name, seed)
            assert len(scene.robots) == SETTINGS[name].robots and len(scene.blocks) == SETTINGS[name].blocks
            assert SETTINGS[name].min_length <= len(plan) <= SETTINGS[name].max_length
    assert random_problem("train", 7) == random_problem("train", 7)


def test_the_experts_relaxation_keeps_only_the_entities_that_act() -> None:
    """Keyframe 1 of Train seed 3: r1 picks b3 from t1. The switch constraints (Kin, Grasp, Pos) name r1, b3 and
    t1; the PoseDiff constraints of every other object at that keyframe are no switch."""
    from manip_factors.expert import _actors_at, is_switch
    from manip_factors.generate import random_problem

    nlp = build_nlp(*random_problem("train", 3))
    assert _actors_at(nlp, nlp.keys, 1) == {"r1", "b3", "t1"}
    assert _actors_at(nlp, nlp.keys, 2) == {"b3", "r1", "r2"}  # the handover to r2
    assert all(not is_switch(k) for k in ("PoseDiffTable", "PoseDiffGripper", "PoseDiffObject", "Equal", "Ref"))
    assert all(is_switch(k) for k in ("KinTable", "KinGripper", "KinObject", "Grasp", "Pos"))


def test_every_kind_a_plan_uses_is_in_the_domain_registry() -> None:
    from manip_factors.generate import SETTINGS, random_problem
    from manip_factors.kinds import CONSTRAINT_KINDS, KIN, KIN_OF, POSE_DIFF, SWITCH, VARIABLE_KINDS

    used_v, used_c = set(), set()
    for setting in SETTINGS:
        scene, actions = random_problem(setting, 5)
        nlp = build_nlp(scene, actions)
        used_v |= {v.kind for v in nlp.variables.values()}
        used_c |= {c.kind for c in nlp.constraints}
        parent = {t.name: "Table" for t in scene.tables} | {r.name: "Gripper" for r in scene.robots}
        for c in nlp.constraints:
            if c.kind in KIN:  # a switch of o from `old` to `new`: named after the parent it leaves
                _o, old, _new = c.meta["entities"]
                assert c.kind == "Kin" + parent.get(old, "Object"), c.name
    assert used_v <= set(VARIABLE_KINDS) and used_c <= set(CONSTRAINT_KINDS)
    assert {"Grasp", "Pos", *POSE_DIFF} <= used_c and used_c & set(KIN)
    assert all(KIN_OF[f"PoseDiff{p}"] == f"Kin{p}" for p in ("Table", "Gripper", "Object")) and set(KIN) <= SWITCH
    assert not SWITCH & set(POSE_DIFF)  # a PoseDiff is no switch, whatever its name shares with Kin
