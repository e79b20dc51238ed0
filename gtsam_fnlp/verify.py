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


def verify_conflict(nlp: FactoredNLP, variables: Iterable[int], oracle: FeasibilityOracle | None = None) -> Verification:
    """Solve G[X'] and each one-smaller G[X' ∖ {x}] (fresh solves unless an oracle is given)."""
    oracle = oracle or FeasibilityOracle(nlp, infer=False)
    chosen = frozenset(variables)
    infeasible = not oracle.is_feasible(chosen)
    needless = tuple(sorted(v for v in chosen if not oracle.is_feasible(chosen - {v})))
    return Verification(infeasible, not needless, needless)
