"""Checks that a claimed conflict is one: infeasible, and minimal over variables."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from gtsam_fnlp.nlp import FactoredNLP
from gtsam_fnlp.oracle import FeasibilityOracle


@dataclass(frozen=True)
class Verification:
    """Infeasible: G[X'] has no solution; minimal: every G[X' minus one variable] has one."""

    infeasible: bool
    minimal: bool
    needless: tuple[int, ...]  # variables whose removal keeps G[X'] infeasible

    @property
    def ok(self) -> bool:
        return self.infeasible and self.minimal


def verify_conflict(
    nlp: FactoredNLP,
    variables: Iterable[int],
    oracle: FeasibilityOracle | None = None,
    witnesses: FeasibilityOracle | None = None,
) -> Verification:
    """Solve G[X'] and each one-smaller G[X' ∖ {x}] afresh (or with `oracle`).

    LM is local: a subgraph the extractor proved feasible by solving a superset of it may be
    out of a fresh solve's reach from the initial values. With `witnesses` (the extractor's
    oracle), a one-smaller subgraph also counts as feasible when the stored solution of a
    solved superset satisfies all its constraints — checked here against the criterion,
    not taken on trust.
    """
    oracle = oracle or FeasibilityOracle(nlp, infer=False, warm_start=False)
    chosen = frozenset(variables)
    infeasible = not oracle.is_feasible(chosen)

    def witnessed(part: frozenset[int]) -> bool:
        values = witnesses.witness(part) if witnesses is not None else None
        if values is None:
            return False
        return nlp.config.criterion.judge(nlp, nlp.induced_constraints(part), values).feasible

    def feasible(subset: frozenset[int]) -> bool:
        # component by component: the extractor's solutions are stored per connected component
        return all(oracle.is_feasible(part) or witnessed(part) for part in nlp.connected_components(subset))

    needless = tuple(sorted(v for v in chosen if not feasible(chosen - {v})))
    return Verification(infeasible, not needless, needless)
