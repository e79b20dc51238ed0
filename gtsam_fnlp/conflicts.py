"""Conflicts: minimal infeasible variable-induced subgraphs, with what it cost to find them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from gtsam_fnlp.nlp import FactoredNLP


@dataclass(frozen=True)
class ConflictStats:
    """NLPs solved (oracle calls that ran LM) and the seconds they took."""

    solves: int
    seconds: float


@dataclass(frozen=True)
class Conflict:
    """A minimal infeasible subgraph G[X']: its variables and the constraints they induce."""

    variables: frozenset[int]  # gtsam keys
    constraints: frozenset[int]  # factor indices in the original graph
    stats: ConflictStats  # the solves spent since the previous conflict of the same call
    method: str = ""

    def describe(self, nlp: FactoredNLP) -> str:
        """The conflict in the NLP's own names."""
        return nlp.describe(self.variables)

    def to_dict(self, nlp: FactoredNLP | None = None) -> dict:
        out = {
            "variables": sorted(self.variables),
            "constraints": sorted(self.constraints),
            "solves": self.stats.solves,
            "seconds": self.stats.seconds,
            "method": self.method,
        }
        if nlp is not None:
            out["variable_names"] = [nlp.variables[k].name for k in nlp.keys if k in self.variables]
            out["constraint_names"] = [nlp.constraints[i].name for i in sorted(self.constraints)]
        return out


class ConflictList(list):
    """The conflicts of one `find_conflicts` call; `.stats` covers the whole call."""

    def __init__(self, conflicts: list[Conflict], stats: ConflictStats, method: str, oracle=None) -> None:
        super().__init__(conflicts)
        self.stats = stats
        self.method = method
        self.oracle = oracle  # the FeasibilityOracle that found them: its solves are the witnesses

    @property
    def feasible(self) -> bool:
        """True when the NLP was found feasible (no conflict)."""
        return len(self) == 0
