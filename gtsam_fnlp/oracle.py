"""A counting, caching front of the solver: the unit every conflict extractor pays in.

Feasibility of variable-induced subgraphs is monotone: if G[S] is feasible, so is G[S'] for
every S' ⊆ S (restrict the solution), and if G[S] is infeasible, so is every superset. The
oracle answers such questions from what it already solved and counts only real solves.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING

from gtsam_fnlp.conflicts import ConflictStats

if TYPE_CHECKING:
    from gtsam_fnlp.nlp import FactoredNLP
    from gtsam_fnlp.solver import SolverConfig


class FeasibilityOracle:
    """Answers "is G[S] feasible?" for one NLP, counting the NLPs it actually solves."""

    def __init__(self, nlp: FactoredNLP, config: SolverConfig | None = None, infer: bool = True) -> None:
        self.nlp = nlp
        self.config = config or nlp.config
        self.infer = infer
        self.solves = 0
        self.seconds = 0.0
        self._known: dict[frozenset[int], bool] = {}
        self._feasible: list[frozenset[int]] = []
        self._infeasible: list[frozenset[int]] = []

    def known(self, variables: Iterable[int]) -> bool | None:
        """The answer if it follows from earlier solves, else None."""
        s = frozenset(variables)
        if s in self._known:
            return self._known[s]
        if self.infer:
            if any(s <= f for f in self._feasible):
                return True
            if any(i <= s for i in self._infeasible):
                return False
        return None

    def record(self, variables: Iterable[int], feasible: bool) -> None:
        """Take an answer learned elsewhere (a label, a solve from another process)."""
        s = frozenset(variables)
        self._known[s] = feasible
        (self._feasible if feasible else self._infeasible).append(s)

    def is_feasible(self, variables: Iterable[int]) -> bool:
        s = frozenset(variables)
        answer = self.known(s)
        if answer is not None:
            return answer
        start = time.perf_counter()
        feasible = self.nlp.solve(s, self.config).feasible
        self.seconds += time.perf_counter() - start
        self.solves += 1
        self.record(s, feasible)
        return feasible

    def stats(self) -> ConflictStats:
        return ConflictStats(self.solves, self.seconds)
