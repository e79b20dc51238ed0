"""A counting, caching front of the solver: the unit every conflict extractor pays in.

Feasibility of variable-induced subgraphs is monotone: if G[S] is feasible, so is G[S'] for
every S' ⊆ S (restrict the solution), and if G[S] is infeasible, so is every superset. The
oracle answers such questions from what it already solved and counts only real solves.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING

import gtsam

from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.solver import solve_component

if TYPE_CHECKING:
    from gtsam_fnlp.nlp import FactoredNLP
    from gtsam_fnlp.solver import SolverConfig


class FeasibilityOracle:
    """Answers "is G[S] feasible?" for one NLP, counting the NLPs it actually solves."""

    def __init__(
        self, nlp: FactoredNLP, config: SolverConfig | None = None, infer: bool = True, warm_start: bool = False
    ) -> None:
        self.nlp = nlp
        self.config = config or nlp.config
        self.infer = infer
        # Warm start (off by default): every solve begins from the latest feasible solution known for
        # each variable. Measured on tiny manipulation NLPs it neither cut solves nor time, and it
        # makes a verdict depend on the order of earlier queries; kept as an option to study.
        self._start = gtsam.Values(nlp.values) if warm_start else None
        self._witnesses: dict[frozenset[int], gtsam.Values] = {}  # feasible solved set -> its solution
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
        """G[S] is feasible iff each connected component is; each unknown component is one solve."""
        s = frozenset(variables)
        answer = self.known(s)
        if answer is not None:
            return answer
        components = self.nlp.connected_components(s)
        if len(components) > 1:
            # Components already known infeasible decide at once; then solve the rest, smallest first.
            unknown = []
            for c in components:
                known = self.known(c)
                if known is False:
                    self.record(s, False)
                    return False
                if known is None:
                    unknown.append(c)
            feasible = all(self._solve(c) for c in sorted(unknown, key=len))
        else:
            feasible = self._solve(s)
        self.record(s, feasible)
        return feasible

    def _solve(self, component: frozenset[int]) -> bool:
        """One NLP: LM on a connected G[S], counted and remembered (no constraint: feasible, no solve)."""
        start = time.perf_counter()
        result = solve_component(self.nlp, sorted(component), self.config, self._start)
        self.record(component, result.feasible)
        if result.runs == 0:  # nothing to solve: solve_component found no constraint in G[S]
            return True
        self.seconds += time.perf_counter() - start
        self.solves += 1
        if result.feasible:
            self._witnesses[component] = result.values
            if self._start is not None:
                self._start.update(result.values)
        return result.feasible

    def feasible_supersets(self, variables: Iterable[int]) -> list[frozenset[int]]:
        """Sets solved feasible that contain `variables`: each one's solution, restricted, is a witness."""
        s = frozenset(variables)
        return [f for f in self._witnesses if s <= f]

    def witness(self, variables: Iterable[int]) -> gtsam.Values | None:
        """Values satisfying every constraint of G[S], from a solved feasible superset of S, if any."""
        s = frozenset(variables)
        for f, values in self._witnesses.items():
            if s <= f:
                return values
        return None

    def stats(self) -> ConflictStats:
        return ConflictStats(self.solves, self.seconds)
