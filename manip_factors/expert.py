"""The Expert extractor: the paper's heuristic baseline, exploiting the plan's temporal structure.

1. Prefix search: the shortest infeasible prefix of keyframes 0..t* (binary search). A
   conflict of the prefix must reach keyframe t*, since 0..t*-1 is feasible.
2. Cheap relaxation: only the entities that act at t* (the robot, the object, its old and
   new parent) over keyframes 0..t*; if that small subgraph is already infeasible, work in it.
3. Reduce with QuickXplain, latest keyframes first, so the split keeps the recent variables
   (where the failure is) together and drops the early ones in few solves.

The result is minimal like the general methods' (QuickXplain's guarantee), with the same stats.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from gtsam_fnlp import FactoredNLP, FeasibilityOracle
from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.errors import MethodNotApplicableError
from gtsam_fnlp.extract import enumerate_conflicts, quickxplain
from gtsam_fnlp.extract.confirmed import Reducer, SelfChecking
from manip_factors.kinds import SWITCH


def _step(nlp: FactoredNLP, key: int) -> int:
    return int(nlp.variables[key].meta.get("step", 0))


def expert_reducer(nlp: FactoredNLP, whole_first: bool = True) -> Reducer:
    """A reducer over `nlp`'s variables that uses their keyframe and entity metadata.

    By default a plain reducer: its caller gives the whole plan its restarts first. Without
    `whole_first` it is `SelfChecking`: an infeasible prefix makes the plan infeasible, so the
    plan's restarts (the largest solves of a labelling) run only when no prefix the search tries
    is infeasible. That labels 1.2-1.6x faster on three settings, but a plan that only a restart
    solves then gets a conflict inside a feasible plan (bench/bench_label_speed.py), so it is off.
    """

    def search(oracle: FeasibilityOracle, candidates: Sequence[int]) -> frozenset[int] | None:
        steps = sorted({_step(nlp, k) for k in candidates})
        lo, hi = 0, len(steps) - 1  # the shortest infeasible prefix ends at or before steps[hi]
        proven = False  # whether the prefix up to steps[hi] was found infeasible
        while lo < hi:
            mid = (lo + hi) // 2
            prefix = [k for k in candidates if _step(nlp, k) <= steps[mid]]
            if oracle.is_feasible(prefix):
                lo = mid + 1
            else:
                hi, proven = mid, True
        if not proven:
            with oracle.strict():  # no prefix is infeasible: the full check a general reducer's caller makes
                if oracle.is_feasible(candidates):
                    return None
        t_star = steps[hi]
        prefix = [k for k in candidates if _step(nlp, k) <= t_star]
        actors = _actors_at(nlp, prefix, t_star)
        local = [k for k in prefix if nlp.variables[k].meta.get("entity") in actors]
        if actors and len(local) < len(prefix) and not oracle.is_feasible(local):
            prefix = local
        latest_first = sorted(prefix, key=lambda k: -_step(nlp, k))
        return quickxplain(oracle, latest_first)

    return search if whole_first else SelfChecking(search)


def is_switch(kind: str) -> bool:
    """A kinematic switch's constraint: Kin (KinTable, KinGripper, KinObject), Grasp or Pos; not PoseDiff*."""
    return kind in SWITCH


def _actors_at(nlp: FactoredNLP, keys: Sequence[int], t: int) -> set[str]:
    """Entities named by the switch constraints (Kin, Grasp, Pos) of keyframe t: the robot, the object, its parents."""
    chosen = set(keys)
    actors: set[str] = set()
    for i in nlp.induced_constraints(chosen):
        c = nlp.constraints[i]
        if c.meta.get("step") == t and is_switch(c.kind):
            actors.update(c.meta.get("entities", ()))
    return actors


def expert_method(
    nlp: FactoredNLP, oracle: FeasibilityOracle, max_conflicts: int, **options: Any
) -> list[tuple[frozenset[int], ConflictStats]]:
    """`find_conflicts(nlp, method="expert")`: temporal-prefix search, relaxation, QuickXplain."""
    if options:
        raise TypeError(f"unexpected option(s): {', '.join(sorted(options))}")
    if not all("step" in v.meta for v in nlp.variables.values()):
        raise MethodNotApplicableError(
            "method 'expert' does not apply to this NLP: it reads manipulation NLPs, "
            "whose every variable's meta carries its keyframe 'step'"
        )
    return enumerate_conflicts(oracle, nlp.keys, expert_reducer(nlp), max_conflicts)
