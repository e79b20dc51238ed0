"""The conflict-based planner: the PDDL model, the lifting's soundness, the loop, `fnlp plan`."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("pyperplan")

from gtsam_fnlp import find_conflicts
from gtsam_fnlp.rerun_log import recording_summary
from manip_factors.actions import Action, simulate
from manip_factors.builder import build_nlp
from manip_factors.demo import demo_scene
from manip_factors.generate import random_sequence
from manip_factors.scene import Table
from tamp.lifting import (
    Chain,
    Event,
    LiftedConflict,
    Monitor,
    image,
    lift,
    matches,
    prefix_nogood,
)
from tamp.loop import plan_with_conflicts
from tamp.pddl import GoalError, parse_goal, problem_pddl
from tamp.search import Planner

SCENE = demo_scene()[0]
UNREACHABLE = [Action("pick", "r2", "b3"), Action("place", "r2", "b3", support="t3")]  # t3 is beyond r2's reach
WAITING = [
    Action("pick", "r2", "b3"),
    Action("pick", "r1", "b1"),
    Action("place", "r1", "b1", support="b2"),
    Action("place", "r2", "b3", support="t3"),
]  # the same, two steps of r1 in between


def far_table_scene():
    """The demo scene with t3 behind r2: within r2's reach, beyond r1's."""
    t3 = Table("t3", (-0.5, 0.8, -0.025, 0.3), (0.3, 0.3, 0.05))
    return dataclasses.replace(SCENE, tables=SCENE.tables[:2] + (t3,))


@pytest.fixture(scope="module")
def unreachable_conflict():
    """The minimal conflict of placing b3 on t3 with r2, found by the Expert, and its lifted constraint."""
    nlp = build_nlp(SCENE, UNREACHABLE)
    conflict = find_conflicts(nlp, method="expert")[0]
    return nlp, conflict, lift(nlp, conflict)


@pytest.fixture(scope="module")
def waiting_conflict():
    """The conflict of the same place with r1 acting between the grasp and the place: x[b3] carried by Equal."""
    nlp = build_nlp(SCENE, WAITING)
    conflict = find_conflicts(nlp, method="expert")[0]
    return nlp, conflict, lift(nlp, conflict)


def test_pddl_plans_a_two_block_tower() -> None:
    goal = parse_goal("on b1 b2, on b2 b3", SCENE)
    assert "(on b1 t1)" in problem_pddl(SCENE, goal)
    result = Planner(SCENE, goal).plan([])
    assert result.status == "plan" and len(result.actions) == 4
    frames = simulate(SCENE, result.actions)  # a valid action sequence, ending in the tower
    assert frames[-1]["b1"].name == "b2" and frames[-1]["b2"].name == "b3"
    # built unchanged: 5 keyframes of 2 robots, 4 objects
    assert len(build_nlp(SCENE, result.actions)) == 5 * (2 + 2 * 4)


def test_goal_errors_name_the_problem() -> None:
    with pytest.raises(GoalError, match="not a block"):
        parse_goal("on t1 b2", SCENE)
    with pytest.raises(GoalError, match="both"):
        parse_goal("on b1 b2, on b1 t2", SCENE)


def assert_holds_copy(nlp, conflict, lifted, plan) -> None:
    """The plan's NLP holds the conflict's constraints at the placement's steps, identity chains aside, and no
    other constraint on those variables; and that copy is infeasible when solved."""
    other = build_nlp(SCENE, plan)
    by_name = {(v.kind, v.meta["entity"], v.meta["step"]): k for k, v in other.variables.items()}
    names = [(nlp.constraints[i].name.rsplit("@", 1)[0], nlp.constraints[i].meta["step"]) for i in conflict.constraints]
    placements = matches(lifted, SCENE, plan)
    assert placements
    for placement in placements:
        keys = [by_name[v] for v in image(lifted, placement)]
        induced = {other.constraints[i].name for i in other.induced_constraints(keys)}
        shift = dict(zip([e.step for e in lifted.events], placement))
        copy = {f"{n}@{shift[t]}" for n, t in names if t in shift}  # a link's own Equal becomes part of a chain
        assert copy <= induced  # every constraint of the conflict, at its event's step
        assert all(c.startswith("Equal(") for c in induced - copy)  # and only identity chains besides
        assert not other.solve(keys).feasible


def test_lifting_is_sound(unreachable_conflict, waiting_conflict) -> None:
    """Plans the lifted conflicts exclude, with the conflict at other steps, stretched or shrunk, hold it."""
    nlp, conflict, lifted = unreachable_conflict
    rng = np.random.default_rng(0)
    excluded = [p for p in (random_sequence(SCENE, 5, rng) for _ in range(300)) if matches(lifted, SCENE, p)]
    assert len(excluded) >= 1
    regrasp = [Action("pick", "r2", "b3"), Action("place", "r2", "b3", support="t1"), *UNREACHABLE]  # only (3, 4)
    assert matches(lifted, SCENE, regrasp) == [(3, 4)]
    for plan in [WAITING, regrasp, excluded[0]]:
        assert_holds_copy(nlp, conflict, lifted, plan)
    nlp, conflict, lifted = waiting_conflict  # found with two steps of r1 between the grasp and the place
    assert [e.step for e in lifted.events] == [1, 4] and len(lifted.chains) == 1
    assert_holds_copy(nlp, conflict, lifted, UNREACHABLE)


def test_lifting_excludes_only_plans_with_the_conflict(unreachable_conflict) -> None:
    lifted = unreachable_conflict[2]
    keep = [
        [Action("pick", "r2", "b3"), Action("place", "r2", "b3", support="t1")],  # another table
        [
            Action("pick", "r2", "b3"),
            Action("handover", "r1", "b3", giver="r2"),
            Action("place", "r1", "b3", support="t3"),
        ],
        [Action("pick", "r2", "b3"), Action("place", "r2", "b3", support="t2"), Action("pick", "r1", "b3")],
    ]
    for plan in keep:
        assert not matches(lifted, SCENE, plan) and not Monitor([lifted]).contains(SCENE, plan)
    rng = np.random.default_rng(1)  # the planner's automaton and the whole-plan matcher agree
    for plan in (random_sequence(SCENE, int(rng.integers(2, 7)), rng) for _ in range(300)):
        assert Monitor([lifted]).contains(SCENE, plan) == bool(matches(lifted, SCENE, plan))

    def pick(r: str, b: str) -> Event:
        return Event(1, frozenset({("moves", b), ("after", b, r)}), ())

    apart = LiftedConflict((pick("r1", "b1"), pick("r2", "b3")), ())  # no chain: either order
    both = [Action("pick", "r2", "b3"), Action("pick", "r1", "b1")]
    assert matches(apart, SCENE, both) == [(2, 1)]
    assert not matches(dataclasses.replace(apart, chains=(Chain("b1", 0, 1),)), SCENE, both)
    nogood = prefix_nogood(SCENE, UNREACHABLE)
    assert matches(nogood, SCENE, UNREACHABLE + [Action("pick", "r1", "b1")])
    assert not matches(nogood, SCENE, [Action("pick", "r1", "b1")] + UNREACHABLE)


def test_loop_proves_an_unreachable_goal_has_no_plan() -> None:
    result = plan_with_conflicts(SCENE, parse_goal("on b3 t3", SCENE), method="expert", max_plans=6)
    assert result.status == "no_plan" and "no plan of any length" in result.reason
    why = result.reason.split("lifted):", 1)[1]  # the conflicts that exclude every plan, in named terms
    assert "robot r1" in why and "robot r2" in why and "t3" in why
    assert {r.actions[-1].robot for r in result.refuted} == {"r1", "r2"}  # one conflict per robot, handovers included


def test_fnlp_plan_refutes_an_unreachable_place_then_plans_around_it(tmp_path) -> None:
    """First plan: r1 places b1 on t3, beyond its reach; the loop finds that conflict, excludes it, and r2 does it."""
    scene_file, rrd = tmp_path / "scene.json", tmp_path / "plan.rrd"
    far_table_scene().save(scene_file)
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "gtsam_fnlp.cli",
            "plan",
            "--scene",
            str(scene_file),
            "--goal",
            "on b1 t3",
            "--method",
            "expert",
            "--rrd",
            str(rrd),
            "--json",
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "feasible" and doc["solution"]["feasible"] and doc["plans_tried"] == 2
    assert doc["refuted"][0]["plan"] == ["pick b1 with r1", "place b1 on t3 with r1"]
    conflict = doc["refuted"][0]["conflicts"][0]
    assert "place b1 on t3 with r1" in conflict["headline"] and "Pos(b1 on t3)@2" in conflict["constraints"]
    assert doc["plan"] == ["pick b1 with r2", "place b1 on t3 with r2"]
    assert set(doc["components"]) == {"symbolic", "build", "feasibility", "extraction"}
    assert doc["components"]["extraction"]["solves"] > 0 and doc["components"]["symbolic"]["calls"] == 2
    assert "plan 1 (2 actions): infeasible" in out.stderr and "plan 2 (2 actions): feasible" in out.stderr
    assert len(doc["recordings"]) == 2 and "/factor_graph" in recording_summary(rrd)
    assert "/log/conflicts" in recording_summary(doc["recordings"][1])
