"""The reach error: the step's own pick or release solved with a free grasp and a free placement."""

from __future__ import annotations

import math

import pytest

from manip_factors.actions import Action, simulate
from manip_factors.builder import build_nlp
from manip_factors.features import REACH_ERROR, START_ERROR, features
from manip_factors.reach import reach_errors
from manip_factors.robot import Robot
from manip_factors.scene import MovableObject, RobotPlacement, Scene, Table
from manip_factors.warmstart import plan_start


def wide_table_scene(centre_x: float) -> Scene:
    """r1 with a small table t1 beside it and a 0.9 m square table whose centre is `centre_x` ahead of it."""
    return Scene(
        tables=(
            Table("t1", (0.3, -0.25, -0.025, 0.0), (0.35, 0.35, 0.05)),
            Table("wide", (centre_x, -0.55, -0.025, 0.0), (0.9, 0.9, 0.05)),
        ),
        objects=(MovableObject("b1", "block", (0.05, 0.05, 0.05), "t1", (0.0, 0.0, 0.2)),),
        robots=(RobotPlacement("r1", (0.0, -0.55, 0.0, math.pi / 2)),),
    )


PLAN = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="wide")]


def errors(scene: Scene, clear: bool = False) -> tuple[list[dict[str, float]], list[dict]]:
    """The reach errors and the warm start's robot starts of PLAN in `scene`, as the builder makes the start."""
    frames = simulate(scene, PLAN)
    robots = {r.name: Robot(r.pose3) for r in scene.robots}
    poses, starts = plan_start(scene, frames, robots)
    return reach_errors(scene, frames, poses, robots, starts, clear=clear), starts


def test_a_release_may_land_anywhere_on_the_table_so_a_far_centre_is_no_miss() -> None:
    scene = wide_table_scene(0.9)  # the centre 0.9 m away, beyond the arm; the near edge 0.45 m away
    reach, starts = errors(scene)
    assert reach[0]["r1"] == 0.0  # nothing to reach at the start
    assert reach[1]["r1"] < 1e-2  # the pick on t1, beside the robot
    assert starts[2]["r1"][1] > 1.0  # the warm start aims at the far centre and misses
    assert reach[2]["r1"] < 1e-2  # ... but the near half of the table is in reach
    assert build_nlp(scene, PLAN).solve().feasible  # and the whole plan is indeed feasible


def test_a_table_out_of_reach_everywhere_keeps_a_large_error() -> None:
    scene = wide_table_scene(1.05)  # the near edge 0.6 m away: too far for a Panda to put a block down upright
    reach, starts = errors(scene)
    assert reach[1]["r1"] < 1e-2
    assert reach[2]["r1"] > 1e2 and starts[2]["r1"][1] > 1e2
    assert not build_nlp(scene, PLAN).solve().feasible


def walled_block_scene(walls: bool) -> Scene:
    """r1 before a table whose block stands, with `walls`, in a well of four 0.2 m walls 0.025 m from its faces."""
    well = (
        ("w1", (0.08, 0.26, 0.2), (0.09, 0.0, 0.0)),
        ("w2", (0.08, 0.26, 0.2), (-0.09, 0.0, 0.0)),
        ("w3", (0.10, 0.08, 0.2), (0.0, 0.09, 0.0)),
        ("w4", (0.10, 0.08, 0.2), (0.0, -0.09, 0.0)),
    )
    return Scene(
        tables=(Table("t1", (0.45, 0.0, -0.025, 0.0), (0.35, 0.35, 0.05)),),
        objects=(MovableObject("b1", "block", (0.05, 0.05, 0.05), "t1", (0.0, 0.0, 0.0)),)
        + (tuple(MovableObject(n, "obstacle", size, "t1", at) for n, size, at in well) if walls else ()),
        robots=(RobotPlacement("r1", (0.0, 0.0, 0.0, 0.0)),),
    )


def test_the_clear_reach_error_sees_a_pick_the_walls_block() -> None:
    plan = [Action("pick", "r1", "b1")]
    for walls in (False, True):
        scene = walled_block_scene(walls)
        frames = simulate(scene, plan)
        robots = {r.name: Robot(r.pose3) for r in scene.robots}
        poses, starts = plan_start(scene, frames, robots)
        free = reach_errors(scene, frames, poses, robots, starts)[1]["r1"]
        clear = reach_errors(scene, frames, poses, robots, starts, clear=True)[1]["r1"]
        assert free < 1e-2  # without the hinges the block is within reach either way
        assert (clear > 1e2) == walls  # with them, only the walls keep the hand out
        assert build_nlp(scene, plan).solve().feasible != walls  # as the whole NLP says


def test_the_clear_reach_error_of_a_handover_is_whether_both_arms_meet() -> None:
    """r1 picks b1 and hands it to r2, whose base is 1.1 m away (within both arms' reach) or 2.2 m (beyond it)."""
    plan = [Action("pick", "r1", "b1"), Action("handover", "r2", "b1", giver="r1")]
    for gap, apart in ((1.1, False), (2.2, True)):
        scene = Scene(
            tables=(Table("t1", (0.3, -0.25, -0.025, 0.0), (0.35, 0.35, 0.05)),),
            objects=(MovableObject("b1", "block", (0.05, 0.05, 0.05), "t1", (0.0, 0.0, 0.2)),),
            robots=(
                RobotPlacement("r1", (0.0, -0.55, 0.0, math.pi / 2)),
                RobotPlacement("r2", (0.0, gap - 0.55, 0.0, -math.pi / 2)),
            ),
        )
        frames = simulate(scene, plan)
        robots = {r.name: Robot(r.pose3) for r in scene.robots}
        poses, starts = plan_start(scene, frames, robots)
        clear = reach_errors(scene, frames, poses, robots, starts, clear=True)[2]
        assert clear["r1"] == clear["r2"]  # one small NLP for both arms
        assert (clear["r1"] > 1e2) == apart
        assert build_nlp(scene, plan).solve().feasible != apart


def test_z0_holds_both_errors_of_each_robot() -> None:
    """The builder writes log10(1 + e) of the start and the clear reach error into each robot's z⁰, 0 for the rest."""
    scene = wide_table_scene(0.9)
    reach, starts = errors(scene, clear=True)
    z = {v.name: v.features for v in build_nlp(scene, PLAN).variables.values()}
    for t in range(3):
        assert math.isclose(z[f"q[r1]@{t}"][START_ERROR], math.log10(1 + starts[t]["r1"][1]))
        assert math.isclose(z[f"q[r1]@{t}"][REACH_ERROR], math.log10(1 + reach[t]["r1"]))
    # the release at the wide table's near edge: the free reach is ~0 (above), but 50 LM iterations with the arm's
    # hinges against that table end 6 mm short, so the clear error is not (a false alarm the whole NLP's restarts fix)
    assert z["q[r1]@2"][START_ERROR] > z["q[r1]@2"][REACH_ERROR] > 0.3
    assert all(f[REACH_ERROR] == 0.0 for name, f in z.items() if not name.startswith("q["))
    with pytest.raises(ValueError, match="reach error must be finite and non-negative"):
        features("robot", reach_error=float("nan"))


def test_a_pick_that_only_another_grasp_face_clears_reads_as_reached(monkeypatch: pytest.MonkeyPatch) -> None:
    """+Robots NLP 2000069: beside obstacle o2, the warm start's grasp face leaves the third arm's clear pick of b3
    stuck (error over 1), and a quarter turn of the grasp reaches it; the clear reach error tries the faces, so it
    reads as reached, as the labeller's verification does (`manip_factors.restarts.grasp_turns`)."""
    from manip_factors import reach
    from manip_factors.generate import random_problem

    scene, plan = random_problem("robots", 2000069)
    frames = simulate(scene, plan)
    robots = {r.name: Robot(r.pose3) for r in scene.robots}
    poses, starts = plan_start(scene, frames, robots)
    assert reach.switched(frames, 1, "r3") == ["b3"]
    args = (
        robots["r3"],
        poses[0]["b3"][0],
        scene.object("b3").size,
        starts[1]["r3"][0],
        poses[1]["b3"][1],
        reach.obstacles(scene, frames, poses, 1, "b3"),
    )
    assert reach.pick_error(*args) <= reach.REACHED
    assert reach_errors(scene, frames, poses, robots, starts, clear=True)[1]["r3"] <= reach.REACHED
    monkeypatch.setattr(reach, "QUARTER_TURNS", ())  # the warm start's face alone
    assert reach.pick_error(*args) > 1.0


def test_the_reach_columns_small_nlps_are_counted_where_the_plan_is_built() -> None:
    from manip_factors.builder import build_nlp
    from manip_factors.generate import random_problem

    nlp = build_nlp(*random_problem("train", 3))  # picks, a handover, a placement: one small NLP or more each
    cost = nlp.meta["feature_cost"]
    assert cost["solves"] >= 3 and cost["seconds"] > 0
