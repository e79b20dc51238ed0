"""The conflict-driven loop: plan, build, check, extract the minimal conflict, lift it, plan again.

Each component is timed and counted apart, as the paper reports them (§VI-E): symbolic planning
(searches, states expanded), NLP build, feasibility (the whole plan's solve with restarts, and the
domain's keyframe search when the extraction then finds no conflict), and conflict extraction (the
NLPs the chosen method solves). A GNN method is also charged the small NLPs behind its input
features (the reach column the builder solves for every plan, `nlp.meta["feature_cost"]`), as
`fnlp bench` charges them.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import gtsam

from gnn.presets import is_gnn, method_spec
from gtsam_fnlp import FactoredNLP, FeasibilityOracle, find_conflicts
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.registry import default_oracle
from manip_factors.actions import Action
from manip_factors.builder import SOLVER, build_nlp
from manip_factors.describe import describe_conflict, headline
from manip_factors.scene import Scene
from tamp.lifting import LiftedConflict, LiftError, Monitor, lift, prefix_nogood
from tamp.pddl import Goal
from tamp.search import Planner

NO_PLAN = {
    "exhausted": "no plan of any length reaches the goal without containing a conflict found",
    "length": "no plan within the length bound reaches the goal without containing a conflict found",
    "start": "a conflict found lies in the start itself",
}


def method_call(spec: str) -> tuple[str, dict[str, Any]]:
    """`find_conflicts`' method and options for a method named as `fnlp bench` names it ("gnn-e", "gnn[narrow=false]")."""
    return method_spec(spec)


@dataclass
class Component:
    """What one part of the loop cost: calls, NLPs solved (or states expanded), seconds."""

    calls: int = 0
    solves: int = 0
    seconds: float = 0.0

    def add(self, solves: int, seconds: float) -> None:
        self.calls += 1
        self.solves += solves
        self.seconds += seconds


@dataclass
class Refuted:
    """A plan found infeasible, with its conflicts in named terms and as lifted constraints."""

    actions: list[Action]
    conflicts: list[dict]
    lifted: list[LiftedConflict]
    nlp: FactoredNLP | None = None  # kept only when a recording is asked for
    found: list = field(default_factory=list)  # the Conflict objects, likewise


@dataclass
class PlanResult:
    """The loop's outcome: a feasible plan with its solution, or why there is none, and what it cost."""

    status: str  # "feasible", "no_plan", "limit"
    reason: str
    actions: list[Action] | None
    solution: dict | None
    refuted: list[Refuted]
    components: dict[str, Component]
    seconds: float
    nlp: FactoredNLP | None = None
    values: gtsam.Values | None = None
    model_seconds: float = 0.0

    def to_dict(self) -> dict:
        return {
            "status": self.status,
            "reason": self.reason,
            "plan": [str(a) for a in self.actions] if self.actions else None,
            "actions": [a.to_dict() for a in self.actions] if self.actions else None,
            "solution": self.solution,
            "plans_tried": len(self.refuted) + (self.status == "feasible"),
            "refuted": [{"plan": [str(a) for a in r.actions], "conflicts": r.conflicts} for r in self.refuted],
            "components": {k: vars(c) for k, c in self.components.items()},
            "seconds": self.seconds,
            "model_seconds": self.model_seconds,
        }


def plan_with_conflicts(
    scene: Scene,
    goal: Goal,
    method: str = "gnn-e",
    max_plans: int = 50,
    time_limit: float | None = None,
    max_length: int | None = None,
    model: Any = None,
    keep_nlps: bool = False,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> PlanResult:
    """Plan `goal` in `scene`, refuting infeasible plans by their minimal conflicts found with `method`.

    Stops at a feasible plan, when the planner has no plan left (`max_length` None: none of any
    length), after `max_plans` plans, or past `time_limit` seconds (checked between components).
    `seed` seeds the solver's restarts (`SolverConfig.seed`).
    """
    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    start = time.perf_counter()
    deadline = None if time_limit is None else start + time_limit
    comps = {k: Component() for k in ("symbolic", "build", "feasibility", "extraction")}
    name, options = method_call(method)
    planner = Planner(scene, goal)
    lifted: list[LiftedConflict] = []
    refuted: list[Refuted] = []
    model_seconds = 0.0

    def result(status: str, reason: str, actions=None, solution=None, nlp=None, values=None) -> PlanResult:
        return PlanResult(
            status, reason, actions, solution, refuted, comps, time.perf_counter() - start, nlp, values, model_seconds
        )

    while True:
        if len(refuted) >= max_plans:
            return result("limit", f"{max_plans} plans refuted, none feasible")
        if deadline is not None and time.perf_counter() > deadline:
            return result("limit", f"time limit of {time_limit:g} s reached")
        search = planner.plan(lifted, max_length if max_length is not None else 10**9, deadline)
        comps["symbolic"].add(search.expanded, search.seconds)
        if search.status == "time":
            return result("limit", f"time limit of {time_limit:g} s reached in the symbolic search")
        if search.actions is None:
            return result("no_plan", NO_PLAN[search.status] + _excluded_by(lifted))
        actions = search.actions
        n = len(refuted) + 1
        clock = time.perf_counter()
        nlp = build_nlp(scene, actions, config=replace(SOLVER, seed=seed))
        comps["build"].add(0, time.perf_counter() - clock)
        values = _feasible(nlp, comps["feasibility"])
        if values is None:
            if is_gnn(name) and "model" not in options:
                from gnn.method import prepare_model

                options["model"], model_seconds = prepare_model(model, nlp)  # once, before any extraction is timed
            found, lift_list, values = _extract(nlp, scene, actions, name, options, comps["extraction"])
            if values is None and all(c is None for c in found):  # no conflict: try harder to solve the plan itself
                values = _feasible(nlp, comps["feasibility"], search=True)
        if values is not None:  # the whole plan solved, by the feasibility check or by the extraction's solves
            say(f"plan {n} ({len(actions)} actions): feasible — {'; '.join(map(str, actions))}")
            return result(
                "feasible", "a plan whose NLP is feasible", actions, solution_summary(nlp, values), nlp, values
            )
        texts = [
            (_named(nlp, c) if c is not None else {"headline": lc.text}) | {"lifted": lc.to_dict()}
            for c, lc in zip(found, lift_list)
        ]
        refuted.append(
            Refuted(actions, texts, lift_list, nlp if keep_nlps else None, [c for c in found if c is not None])
        )
        lifted.extend(lift_list)
        say(
            f"plan {n} ({len(actions)} actions): infeasible — {texts[0]['headline']} "
            f"[extraction {comps['extraction'].solves} NLPs, {comps['extraction'].seconds:.1f} s so far]"
        )


def _excluded_by(lifted: list[LiftedConflict]) -> str:
    """Why no plan is left, in named terms: the lifted conflicts that together exclude every plan."""
    texts = list(dict.fromkeys(lc.text for lc in lifted if lc.text))
    return f" ({len(lifted)} lifted)" + (": " + "; ".join(texts) if texts else "")


def _feasible(nlp: FactoredNLP, comp: Component, search: bool = False) -> gtsam.Values | None:
    """The whole plan's solution when LM with restarts (with `search`: the domain's keyframe search) solves its NLP."""
    oracle = FeasibilityOracle(nlp)
    ok = oracle.search(nlp.keys) if search else oracle.is_feasible(nlp.keys)
    comp.add(oracle.solves, oracle.seconds)
    return _solution(oracle, nlp) if ok else None


def _solution(oracle: FeasibilityOracle, nlp: FactoredNLP) -> gtsam.Values:
    """The initial values updated with the witness of every connected component."""
    values = gtsam.Values(nlp.values)
    for c in nlp.connected_components():
        w = oracle.witness(c)
        if w is not None:
            values.update(w)
    return values


def _extract(
    nlp: FactoredNLP, scene: Scene, actions: list[Action], name: str, options: dict[str, Any], comp: Component
) -> tuple[list, list[LiftedConflict], gtsam.Values | None]:
    """The conflicts of an infeasible plan and their lifted constraints, or the solution if the method solved it.

    A conflict that cannot be lifted, or no conflict at all (an unsettled extraction), leaves the
    plan's prefix nogood: the refuted plan is then excluded exactly.
    """
    oracle = default_oracle(nlp)
    oracle.record(nlp.keys, False)  # the feasibility component's full answer: not paid for again
    clock = time.perf_counter()
    try:
        conflicts = list(find_conflicts(nlp, method=name, oracle=oracle, **options))
        error = ""
    except FnlpError as err:
        conflicts, error = [], str(err)
    seconds = time.perf_counter() - clock
    solves = oracle.solves
    if name == "gnn":
        solves += int(nlp.meta.get("feature_cost", {}).get("solves", 0))
        seconds += float(nlp.meta.get("feature_cost", {}).get("seconds", 0.0))
    comp.add(solves, seconds)
    if not conflicts and not error and oracle.known(nlp.keys) is True:  # its solves found the whole plan feasible
        return [], [], _solution(oracle, nlp)
    out, lifted = [], []
    for c in conflicts:
        try:
            lc = lift(nlp, c, headline(nlp, c))
            if not Monitor([lc]).contains(scene, actions):
                raise LiftError("the lifted conflict does not match its own plan")
        except LiftError as err:
            lc = prefix_nogood(scene, actions, str(err))
        out.append(c)
        lifted.append(lc)
    if not lifted:
        why = error.split(". ")[0] if error else "the method returned no conflict"
        out.append(None)
        lifted.append(prefix_nogood(scene, actions, why))
    return out, lifted, None


def _named(nlp: FactoredNLP, conflict) -> dict:
    """A conflict in the plan's names, as `fnlp demo` prints it."""
    return {
        "headline": headline(nlp, conflict),
        "text": describe_conflict(nlp, conflict),
        "variables": [nlp.variables[k].name for k in nlp.keys if k in conflict.variables],
        "constraints": [nlp.constraints[i].name for i in sorted(conflict.constraints)],
    }


def solution_summary(nlp: FactoredNLP, values: gtsam.Values) -> dict:
    """The feasible plan's NLP and solution: sizes, the criterion's verdict, each block's final position."""
    factors = [c.index for c in nlp.constraints]
    verdict = nlp.config.criterion.judge(nlp, factors, values)
    T = max(v.meta["step"] for v in nlp.variables.values())
    final = {}
    for k, v in nlp.variables.items():
        if v.kind == "object_abs" and v.meta["step"] == T:
            final[v.meta["entity"]] = [round(float(x), 4) for x in values.atPose3(k).translation()]
    return {
        "variables": len(nlp),
        "constraints": len(nlp.constraints),
        "keyframes": T + 1,
        "feasible": bool(verdict.feasible),
        "worst_constraint": nlp.constraints[verdict.worst_constraint].name
        if verdict.worst_constraint is not None
        else None,
        "worst_score": float(verdict.worst_score),
        "error": float(nlp.graph.error(values)),
        "final_positions": final,
    }
