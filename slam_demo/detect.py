"""Wrong loop closures found as minimal conflicts of the pose graph, then a minimum hitting set.

Structure, not the whole graph, is searched. Loop closures are tested small-span first, each
on its shortest cycle through edges already trusted (odometry, then closures that passed).
Thanks to the closure variables (`slam_demo.nlp`), G[cycle] holds exactly the closure under
test, the cycle's own edges and the odometry among its poses, never another closure: an
undecided or wrong closure elsewhere cannot decide the test. A shortest path has no chord
among the trusted edges, so the cycle is simple, and a simple cycle that fails is a minimal
conflict as it stands (drop any variable and what is left is a tree, which fits exactly); the
core's deletion filter is run only when the subgraph is not a simple cycle.

A consistent cycle usually costs one error evaluation: its poses' initial values already pass, so
LM stops before its first iteration (a closed-form first-order test in their place saves no time).
The solves that cost are the inconsistent cycles', which LM runs until it stalls.

A consistent cycle makes the closure trusted, which shortens and stiffens the cycles of the
closures after it. An inconsistent one is a conflict; the closure then gets another,
pose-disjoint cycle, and a closure is distrusted when three cycles fail, or fewer that are as
significant together: one failure at c' = 1 − (1 − c)^(3 / failures) (`_State.significant`). The
tests are not independent: every cycle holds the closure's own measurement, so an inlier far out
in its own noise fails them together (on w10000 with 1 % outliers, 42 of 54 000 inliers failed
two cycles, where independent 99 % tests would give 5; a third cycle left 5). A wrong closure
usually fails its first cycle far beyond c', and is distrusted without the long searches and
solves of two more (docs/slam.md, "One significant failure").

Cycles start at `max_hops` edges and the limit doubles, up to `longest`, when a pass stalls. A
fixed 100-hop limit left 9 465 of w10000's closures untested (340 of its 543 planted outliers,
recall 0.37): closures between two visits of a place have no short trusted cycle until one of
them is trusted, and a random wrong closure joins poses up to ~300 hops apart even through
every inlier. Long cycles keep their power there: on w10000 a plain odometry cycle rejected
every sampled planted outlier up to 600 hops. Closures trusted on a long, weak cycle are
retested on a shorter one once trust is dense. A conflict found once is reused without a solve
whenever a later cycle contains it. The flagged outliers are a minimum hitting set of the
conflicts over their distrusted closures (a trusted closure in a conflict passed another
cycle: blaming it would trade one outlier for a hub of good ones); the graph without them is
solved once at the end to check it is consistent.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any

from gtsam_fnlp import ChiSquareCriterion, Conflict, ConflictStats, FactoredNLP, FeasibilityOracle
from gtsam_fnlp.extract import deletion_filter
from gtsam_fnlp.solver import solve_component
from slam_demo.hitting import HittingSet, minimum_hitting_set
from slam_demo.io import LOOP_CLOSURE, ODOMETRY, PoseGraph
from slam_demo.nlp import build_nlp, closure_key, plain_nlp
from slam_demo.search import TrustedGraph

STALL = 20  # a pass deciding under 1/STALL of its closures raises the hop limit


@dataclass
class Detection:
    """What `detect` found: flagged loop closures (edge indices), the conflicts behind them, the cost."""

    flagged: list[int]
    conflicts: list[Conflict]
    solves: int
    seconds: float
    consistent_after: bool  # the graph without the flagged closures passes the chi-square test
    hitting: HittingSet
    untested: list[int] = field(default_factory=list)  # closures never decided (no cycle within `longest` hops)
    nlp: FactoredNLP | None = None

    def flagged_pairs(self, graph: PoseGraph) -> list[tuple[int, int]]:
        return [(graph.edges[n].i, graph.edges[n].j) for n in self.flagged]


class _State:
    """The trusted graph, the conflicts found so far and the oracle every solve goes through."""

    def __init__(self, graph: PoseGraph, nlp: FactoredNLP) -> None:
        self.graph, self.nlp = graph, nlp
        # inference scans every answer: O(n) per call; a failed cycle's values start its significance solve
        self.oracle = FeasibilityOracle(nlp, infer=False, keep_failed=True)
        self.search = TrustedGraph(graph.keys, [(e.i, e.j) for e in graph.edges])
        self.trusted = self.search.adjacency  # pose -> poses it shares a trusted edge with
        self.via: dict[tuple[int, int], list[int]] = {}  # pose pair -> trusted edges joining it
        self.conflicts: list[frozenset[int]] = []
        self.by_key: dict[int, list[int]] = {}
        self.costs: list[ConflictStats] = []
        self.odometry: set[tuple[int, int]] = set()  # pose pairs joined by odometry (always trusted)
        # (cycle, confidence) -> whether it passes there, for `significant`
        self._strict_answers: dict[tuple[frozenset[int], float], bool] = {}
        self.extra_solves = 0  # solves outside the oracle (`_consistent_at`), counted in the detection's solves
        self.singled: set[int] = set()  # closures distrusted by fewer than `cycles` failures, as significant together
        for n, e in enumerate(graph.edges):
            if e.kind == ODOMETRY:
                self.odometry.add(self._pair(e.i, e.j))
                self.trust(n)

    @staticmethod
    def _pair(i: int, j: int) -> tuple[int, int]:
        return (i, j) if i < j else (j, i)

    def trust(self, n: int) -> None:
        e = self.graph.edges[n]
        edges = self.via.setdefault(self._pair(e.i, e.j), [])
        if n not in edges:
            edges.append(n)
        self.search.switch(e.i, e.j, True)

    def untrust(self, n: int) -> None:
        e = self.graph.edges[n]
        edges = self.via.get(self._pair(e.i, e.j), [])
        if n in edges:
            edges.remove(n)
        if not edges:
            self.search.switch(e.i, e.j, False)

    def _edge_variables(self, p: int, q: int) -> list[int]:
        """Variables beyond p, q that G[·] needs to hold a trusted edge p–q: none for odometry."""
        pair = self._pair(p, q)
        return [] if pair in self.odometry else [closure_key(self.via[pair][0])]

    def cycle(self, n: int, max_hops: int, banned: set[int]) -> tuple[list[int], frozenset[int]] | None:
        """(poses, variables) of the shortest trusted path i→j closed by closure n, or None."""
        e = self.graph.edges[n]
        path = self.search.path(e.i, e.j, max_hops, banned)
        if path is None:
            return None
        variables = set(path)
        variables.add(closure_key(n))
        for p, q in itertools.pairwise(path):
            variables.update(self._edge_variables(p, q))
        return path, frozenset(variables)

    def known_conflict(self, variables: frozenset[int]) -> frozenset[int] | None:
        for v in variables:
            for c in self.by_key.get(v, ()):
                if self.conflicts[c] <= variables:
                    return self.conflicts[c]
        return None

    def add_conflict(self, variables: frozenset[int], before: ConflictStats) -> None:
        now = self.oracle.stats()
        self.by_key.setdefault(min(variables), []).append(len(self.conflicts))
        self.conflicts.append(variables)
        self.costs.append(ConflictStats(now.solves - before.solves, now.seconds - before.seconds))

    def significant(self, failed: list[frozenset[int]], cycles: int) -> bool:
        """Fewer than `cycles` failed cycles distrust only as surely as `cycles` failures at the test's confidence c:
        one of them fails at c' = 1 − (1 − c)^(cycles / failures). At a calibrated 99 % test a lone cycle fails by
        chance 1 time in 100: distrusting on that would flag 1 in 100 of the inliers that fail a cycle."""
        criterion = self.nlp.config.criterion
        assert isinstance(criterion, ChiSquareCriterion)  # `slam_demo.nlp.solver_config`'s
        strict = ChiSquareCriterion(1.0 - (1.0 - criterion.confidence) ** (cycles / len(failed)), criterion.gauge_dim)
        return any(not self._consistent_at(c, strict) for c in failed)

    def _consistent_at(self, conflict: frozenset[int], strict: ChiSquareCriterion) -> bool:
        """Whether a failed cycle passes the test at a stricter confidence: solved once per cycle and confidence from
        where its failed solve ended (LM need not descend again), counted in `extra_solves`."""
        found = self._strict_answers.get((conflict, strict.confidence))
        if found is None:
            config = self.nlp.config.replace(criterion=strict)
            result = solve_component(self.nlp, sorted(conflict), config, warm=self.oracle.failed_values(conflict))
            found = self._strict_answers[(conflict, strict.confidence)] = result.feasible
            self.extra_solves += 1
        return found

    def is_simple_cycle(self, variables: frozenset[int]) -> bool:
        """Every variable in exactly two binary factors of G[variables]: one cycle (given it is connected).

        Unary factors (the prior) do not count: without any one variable the rest is a tree plus
        at most a prior, which fits exactly.
        """
        degree = dict.fromkeys(variables, 0)
        for c in self.nlp.induced_constraints(variables):
            keys = self.nlp.constraints[c].keys
            if len(keys) > 1:
                for k in keys:
                    degree[k] += 1
        return all(d == 2 for d in degree.values())

    def test(self, n: int, variables: frozenset[int]) -> frozenset[int] | None:
        """None when G[variables] is consistent, else a minimal conflict inside it (reused if known)."""
        known = self.known_conflict(variables)
        if known is not None:
            return known
        before = self.oracle.stats()
        if self.oracle.is_feasible(variables):
            return None
        if self.is_simple_cycle(variables):
            conflict = variables
        else:
            a = closure_key(n)
            conflict = deletion_filter(self.oracle, sorted(variables - {a}) + [a])
        self.add_conflict(conflict, before)
        return conflict


def detect(
    graph: PoseGraph,
    confidence: float = 0.99,
    max_hops: int = 100,
    cycles: int = 3,
    stiff_hops: int = 3,
    longest: int = 800,
    solver: dict[str, Any] | None = None,
) -> Detection:
    """Flag the loop closures of `graph` that no consistent cycle supports; see the module docstring.

    Cycles start at `max_hops` edges and the limit doubles, up to `longest`, whenever a pass stalls.
    `solver` changes the cycle solves' settings (`SolverConfig.replace`'s arguments), for benchmarks.
    """
    start = time.perf_counter()
    nlp = build_nlp(graph, confidence)
    if solver:
        nlp.config = nlp.config.replace(**solver)
    state = _State(graph, nlp)
    closures = sorted(graph.loop_closures, key=lambda n: (abs(graph.edges[n].i - graph.edges[n].j), n))
    trusted, distrusted, pending = _passes(state, closures, max_hops, longest, cycles)
    _retest(state, trusted, distrusted, cycles, stiff_hops)
    key_of = {closure_key(n): n for n in closures}
    sets = [frozenset(key_of[k] for k in v if k in key_of) for v in state.conflicts]
    # A conflict whose closures all passed some other cycle is a false alarm at this confidence;
    # the others are hit through their distrusted closures (a trusted one is a hub that passed).
    # A closure distrusted on fewer cycles has no other conflict of its own to be hit through:
    # it is blamed for its failures, as the closure their significance was tested on.
    confirmed = [s & distrusted for s in sets if s & distrusted]
    confirmed += [frozenset((n,)) for n in sorted(state.singled)]  # each of them is distrusted
    hitting = minimum_hitting_set(confirmed)
    flagged = sorted(hitting.chosen)
    consistent = _consistent_without(graph, flagged, confidence)
    conflicts = [
        Conflict(v, frozenset(nlp.induced_constraints(v)), cost, "slam")
        for v, cost, s in zip(state.conflicts, state.costs, sets)
        if s & hitting.chosen
    ]
    return Detection(
        flagged,
        conflicts,
        state.oracle.solves + state.extra_solves + 1,
        time.perf_counter() - start,
        consistent,
        hitting,
        sorted(pending),
        nlp,
    )


def _passes(
    state: _State, closures: list[int], max_hops: int, longest: int, cycles: int
) -> tuple[dict[int, int], set[int], list[int]]:
    """(trusted closure -> hops, distrusted closures, undecided closures) after passes over `closures`.

    Later passes retry the closures that lacked a cycle; trust only grows. A pass that decides
    under 1/STALL of what it tried doubles the hop limit (cheap short cycles first, long ones only
    for the closures that still need them); at `longest`, a pass that decides nothing is followed
    by a last one, in which a closure whose failures do not distrust it (`_judge`) is left unflagged.
    """
    trusted: dict[int, int] = {}
    distrusted: set[int] = set()
    pending, last_pass, limit = closures, False, max_hops
    while pending:
        waiting = []
        for n in pending:
            hops, failed, distrust = _judge(state, n, limit, cycles)
            if hops:
                trusted[n] = hops
                state.trust(n)
            elif distrust:
                distrusted.add(n)
            elif not (failed and last_pass):  # a closure whose failures are not significant is left unflagged
                waiting.append(n)
        decided = len(pending) - len(waiting)
        if limit < longest and decided * STALL < len(pending):
            limit = min(2 * limit, longest)
        elif not decided:
            if last_pass:
                break
            last_pass = True
        pending = waiting
    return trusted, distrusted, pending


def _retest(state: _State, trusted: dict[int, int], distrusted: set[int], cycles: int, stiff_hops: int) -> None:
    """Closures trusted on a long, weak cycle are tested again on a shorter one, now that trust is dense."""
    for n, hops in sorted(trusted.items(), key=lambda item: -item[1]):
        if hops <= stiff_hops:
            continue
        state.untrust(n)
        new_hops, _, distrust = _judge(state, n, hops - 1, cycles)
        if distrust:
            del trusted[n]
            distrusted.add(n)
        else:
            state.trust(n)
            trusted[n] = new_hops or hops


def _judge(state: _State, n: int, max_hops: int, cycles: int) -> tuple[int, list[frozenset[int]], bool]:
    """(hops of a consistent cycle through closure n or 0, the conflicts of the failed pose-disjoint cycles
    before it that hold n, whether they distrust n: `cycles` of them, or fewer as significant together)."""
    e = state.graph.edges[n]
    a = closure_key(n)
    banned: set[int] = set()
    failed: list[frozenset[int]] = []
    for _ in range(cycles):
        found = state.cycle(n, max_hops, banned)
        if found is None:
            break
        path, variables = found
        conflict = state.test(n, variables)
        if conflict is None:
            return len(path), failed, False
        if a in conflict:
            failed.append(conflict)
            if len(failed) >= cycles:
                return 0, failed, True
            if state.significant(failed, cycles):
                state.singled.add(n)
                return 0, failed, True
        banned |= set(path) - {e.i, e.j}
    return 0, failed, False


def _consistent_without(graph: PoseGraph, flagged: list[int], confidence: float) -> bool:
    """One solve of the whole graph minus the flagged closures (a fresh NLP: removal is not induced)."""
    return plain_nlp(graph.without(flagged), confidence).is_feasible()


__all__ = ["LOOP_CLOSURE", "Detection", "detect"]
