"""The keyframe search settles a plan that LM calls infeasible but in which no conflict survives."""

from __future__ import annotations

import gtsam
import pytest

from gtsam_fnlp import find_conflicts, verify_conflict
from gtsam_fnlp.errors import UnsettledConflictError
from gtsam_fnlp.extract import confirmed
from manip_factors.builder import LABEL_SOLVER, build_nlp
from manip_factors.datagen import label_nlp
from manip_factors.generate import random_problem
from manip_factors.search import backtracking_search, keyframe_search

# 4 steps, 60 variables: LM fails the whole plan; the labeller's one reduction is refuted
UNSETTLED = ("train", 4000007)


def test_a_plan_lm_fails_is_solved_keyframe_by_keyframe_with_a_certified_witness() -> None:
    scene, actions = random_problem(*UNSETTLED)
    without = build_nlp(scene, actions, LABEL_SOLVER.replace(policy={"search": None}))
    assert not without.solve().feasible  # LM from the warm start, with its restarts
    with pytest.raises(UnsettledConflictError, match="may well be feasible"):
        find_conflicts(without, method="expert")

    nlp = build_nlp(scene, actions, LABEL_SOLVER)
    found = find_conflicts(nlp, method="expert")
    assert found.feasible and len(found) == 0
    witness = found.oracle.witness(nlp.keys)
    verdict = nlp.config.criterion.judge(nlp, list(range(len(nlp.constraints))), witness)
    assert verdict.feasible  # every constraint of the plan within tolerance: a certificate


def test_the_search_grows_the_plan_one_keyframe_at_a_time() -> None:
    nlp = build_nlp(*random_problem(*UNSETTLED))
    asked: list[int] = []

    def solve(subset, start: gtsam.Values, fresh: bool = False):
        asked.append(max(int(nlp.variables[k].meta["step"]) for k in subset))
        assert all(start.exists(k) for k in subset)
        return None  # no start solves anything: the search stops at the first keyframe

    assert keyframe_search(nlp, nlp.keys, solve) is False
    assert set(asked) == {0}
    steps = {int(v.meta["step"]) for v in nlp.variables.values()}
    solved: list[int] = []

    def always(subset, start: gtsam.Values, fresh: bool = False):
        solved.append(len(subset))
        return start.extract(sorted(subset))

    assert keyframe_search(nlp, nlp.keys, always) is True
    assert len(solved) == len(steps) and solved == sorted(solved) and solved[-1] == len(nlp.keys)


def test_backtracking_returns_to_the_keyframe_whose_first_solution_blocks_the_next() -> None:
    nlp = build_nlp(*random_problem(*UNSETTLED))
    steps = {k: int(v.meta["step"]) for k, v in nlp.variables.items()}
    last = max(steps.values())
    # keyframe last-1's configurations: the search's own starts for the last keyframe turn held grasps over the whole
    # hold, keyframe last-1's included, but only a backtrack moves these
    before = sorted(k for k in nlp.keys if steps[k] == last - 1 and nlp.variables[k].kind == "robot_q")
    first: list[gtsam.Values] = []
    tried: list[int] = []

    def solve(subset, start: gtsam.Values, fresh: bool = False):
        """Every prefix solves from any start, except the whole plan on top of keyframe last-1's first configurations."""
        t = max(steps[k] for k in subset)
        tried.append(t)
        if t == last - 1 and not first:
            first.append(start.extract(before))
        if t == last and start.extract(before).equals(first[0], 1e-12):
            return None
        return start.extract(sorted(subset))

    assert keyframe_search(nlp, nlp.keys, solve) is False  # greedy: keyframe last-1's first solution is kept
    tried.clear()
    first.clear()
    assert backtracking_search(nlp, nlp.keys, solve) is True
    assert tried.count(last - 1) == 2  # keyframe last-1 solved again, from its next start


# A fake conflict: LM from its 12 global verification starts and its grasp turns fails when each run stops at a
# restart's 30 iterations, and the grasp turns alone fail however long they run.
FAKE = ("robots", 9100003, ("X[b3]@3", "q[r1]@3", "q[r3]@3", "x[b3]@2", "x[b3]@3"))


def _fake() -> tuple:
    from manip_factors.builder import SOLVER

    setting, seed, names = FAKE
    nlp = build_nlp(*random_problem(setting, seed))
    keys = frozenset(k for k, v in nlp.variables.items() if v.name in names)
    assert len(keys) == len(names)
    return nlp, keys, SOLVER


def test_verification_grows_a_conflict_keyframe_by_keyframe_and_refutes_what_restarts_miss() -> None:
    from gtsam_fnlp import FeasibilityOracle

    nlp, keys, solver = _fake()
    turns_only = solver.replace(verify={"restarts": 0, "restarts_large": 0})
    plain = FeasibilityOracle(nlp, config=turns_only.replace(verify={"search": None}))
    assert not plain.is_feasible(keys) and plain.verify(keys)  # LM, its restarts and the grasp turns all fail
    oracle = FeasibilityOracle(nlp, config=turns_only)
    assert not oracle.is_feasible(keys)
    assert not oracle.verify(keys)  # grown from its first keyframe, a block turned there: solved
    witness = oracle.witness(keys)
    assert nlp.config.criterion.judge(nlp, nlp.induced_constraints(keys), witness).feasible


def test_verification_starts_run_as_long_as_a_first_run() -> None:
    from gtsam_fnlp import FeasibilityOracle
    from gtsam_fnlp.solver import solve_component, verification_starts

    nlp, keys, solver = _fake()
    starts = verification_starts(nlp, sorted(keys), solver)
    assert not solve_component(nlp, sorted(keys), solver, runs=starts).feasible  # each stopped at 30 iterations
    long = solve_component(nlp, sorted(keys), solver, runs=starts, start_cap=solver.lm.max_iterations)
    assert long.feasible and nlp.config.criterion.judge(nlp, nlp.induced_constraints(keys), long.values).feasible
    oracle = FeasibilityOracle(nlp, config=solver.replace(verify={"search": None}))
    assert not oracle.is_feasible(keys) and not oracle.verify(keys)  # the oracle's verification runs them long


def test_the_search_turns_a_handover_grasp_over_its_whole_hold() -> None:
    from gtsam_fnlp import FeasibilityOracle

    # 9 steps, two handovers, 120 variables: keyframe 4's placement fails on the grasp of keyframe 3's handover. Turning
    # only the new keyframe's grasps, the greedy search left it unsettled and only a backtrack solved it.
    nlp = build_nlp(*random_problem("actions", 9600003))
    oracle = FeasibilityOracle(nlp)
    assert not oracle.is_feasible(nlp.keys)
    assert oracle.search(nlp.keys, keyframe_search)
    verdict = nlp.config.criterion.judge(nlp, list(range(len(nlp.constraints))), oracle.witness(nlp.keys))
    assert verdict.feasible  # a certificate for the whole plan


# 4 steps, 80 variables: LM fails the whole plan and the labeller's one reduction goes for steps 0-1, which turn out
# feasible; the whole plan's search then stalls at step 2, where r1 cannot reach b2 on its far table.
STALLED = ("blocks", 8100028)


def test_a_plan_whose_search_stalls_gets_a_verified_conflict_from_where_it_stalled(monkeypatch) -> None:
    nlp = build_nlp(*random_problem(*STALLED), LABEL_SOLVER)
    (found,), oracle = label_nlp(nlp, 1, max_solves=100)
    conflict = found[0]
    assert verify_conflict(nlp, conflict).ok  # infeasible, and each one-smaller subset feasible
    names = {nlp.variables[k].name for k in conflict}
    assert "q[r1]@2" in names and "X[b2]@2" in names  # the robot and the block of the pick at step 2
    assert oracle.stalled(nlp.keys) is not None and conflict <= oracle.stalled(nlp.keys)

    monkeypatch.setattr(confirmed, "_reduce_stalled", lambda *args: None)
    with pytest.raises(UnsettledConflictError):
        label_nlp(build_nlp(*random_problem(*STALLED), LABEL_SOLVER), 1, max_solves=100)


# 7 steps, 96 variables: LM fails the whole plan; the labeller's reduction goes for r1 placing b2 on b1 at step 3,
# which another grasp solves; the whole plan's search stalls at that step, and the reductions of that prefix crept
# around the refuted set one variable at a time, each refuted in turn, while their screening answers came from the
# very start that had failed on it.
REFUTED = ("train", 8400052)


def test_a_refuted_conflict_steers_the_next_reduction_to_a_verified_conflict(monkeypatch) -> None:
    from gtsam_fnlp import FeasibilityOracle

    nlp = build_nlp(*random_problem(*REFUTED), LABEL_SOLVER)
    (found,), oracle = label_nlp(nlp, 1, max_solves=300)
    conflict = found[0]
    assert verify_conflict(nlp, conflict, witnesses=oracle).ok  # infeasible; each one-smaller subset solved
    assert oracle._refuted and not any(r >= conflict for r in oracle._refuted)

    # a refutation that only records the certified answer leaves the plan unsettled
    monkeypatch.setattr(FeasibilityOracle, "_refuted_now", lambda self, s: self.record(s, True))
    with pytest.raises(UnsettledConflictError):
        label_nlp(build_nlp(*random_problem(*REFUTED), LABEL_SOLVER), 1, max_solves=300)


# 10 steps, 132 variables, two handovers: LM fails the whole plan and the labeller's reduction is refuted; grown from
# the reduction's prefix solutions the search stalls at the last step, grown from its own it solves the plan.
AFRESH = ("actions", 8300080)


def test_the_whole_plan_search_grows_from_its_own_solutions_not_the_record() -> None:
    from gtsam_fnlp import FeasibilityOracle
    from manip_factors.expert import expert_reducer

    nlp = build_nlp(*random_problem(*AFRESH), LABEL_SOLVER)
    oracle = FeasibilityOracle(nlp, screen=True)
    conflict = expert_reducer(nlp)(oracle, nlp.keys)
    assert conflict is not None and not oracle.confirm(conflict)  # the reduction's conflict, refuted
    assert not oracle.search(nlp.keys, keyframe_search)  # prefixes answered from the record
    assert oracle.search(nlp.keys, keyframe_search, afresh=True)
    verdict = nlp.config.criterion.judge(nlp, list(range(len(nlp.constraints))), oracle.witness(nlp.keys))
    assert verdict.feasible  # a certificate for the whole plan

    found, _ = label_nlp(build_nlp(*random_problem(*AFRESH), LABEL_SOLVER), 1, max_solves=300)
    assert found == []  # the labeller's whole-plan search runs afresh: labelled feasible


# 7 steps, 104 variables, three robots: LM fails the whole plan; the labeller's reduction, r3's pick of b1 from b3 at
# step 5, is refuted by a restart that places b1 elsewhere on b3. Grown from the warm start's placement, the search
# stalls at step 5; with the refuted set at its solution, that prefix solves and so does the plan.
REFUTED_PLACEMENT = ("robots", 8200086)


def test_the_search_takes_up_a_refuted_sets_solution_where_its_own_starts_fail() -> None:
    nlp = build_nlp(*random_problem(*REFUTED_PLACEMENT), LABEL_SOLVER)
    found, oracle = label_nlp(nlp, 1, max_solves=300)
    assert found == [] and oracle._refuted
    verdict = nlp.config.criterion.judge(nlp, list(range(len(nlp.constraints))), oracle.witness(nlp.keys))
    assert verdict.feasible  # a certificate for the whole plan
