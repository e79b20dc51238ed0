"""Wrong loop closures found as minimal conflicts of the pose graph, then a minimum hitting set.

Structure, not the whole graph, is searched. Loop closures are tested small-span first, each
on the poses of its shortest cycle through edges already trusted (odometry, then closures
that passed): G[cycle] holds the closure, the cycle's edges and every chord among its poses.
A consistent cycle makes the closure trusted, which shortens and stiffens the cycles of the
closures after it. An inconsistent one is cut down to a minimal conflict by the core's
deletion filter (a handful of poses); the closure then gets a second, pose-disjoint cycle,
and only a closure whose two cycles both fail stays untrusted. A conflict found once is
reused without a solve whenever a later cycle contains it. The flagged outliers are a
minimum hitting set of the conflicts, over their distrusted closures (a trusted closure in
a conflict passed another cycle: blaming it would trade one outlier for a hub of good
ones); the graph without them is solved once at the end to check it is consistent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from gtsam_fnlp import Conflict, ConflictStats, FactoredNLP, FeasibilityOracle
from gtsam_fnlp.extract import deletion_filter
from slam_demo.hitting import HittingSet, minimum_hitting_set
from slam_demo.io import LOOP_CLOSURE, ODOMETRY, PoseGraph
from slam_demo.nlp import build_nlp
from slam_demo.search import shortest_path


@dataclass
class Detection:
    """What `detect` found: flagged loop closures (edge indices), the conflicts behind them, the cost."""

    flagged: list[int]
    conflicts: list[Conflict]
    solves: int
    seconds: float
    consistent_after: bool  # the graph without the flagged closures passes the chi-square test
    hitting: HittingSet
    untested: list[int] = field(default_factory=list)  # closures never decided (no cycle within max_hops)
    nlp: FactoredNLP | None = None

    def flagged_pairs(self, graph: PoseGraph) -> list[tuple[int, int]]:
        return [(graph.edges[n].i, graph.edges[n].j) for n in self.flagged]


class _State:
    """The trusted graph, the conflicts found so far and the oracle every solve goes through."""

    def __init__(self, graph: PoseGraph, nlp: FactoredNLP) -> None:
        self.graph, self.nlp = graph, nlp
        self.oracle = FeasibilityOracle(nlp, infer=False)  # inference scans every answer: O(n) per call
        self.trusted: dict[int, set[int]] = {k: set() for k in graph.keys}
        self.distrusted: dict[int, set[int]] = {}
        self.conflicts: list[frozenset[int]] = []
        self.by_pose: dict[int, list[int]] = {}
        self.costs: list[ConflictStats] = []
        for e in graph.edges:
            if e.kind == ODOMETRY:
                self.link(self.trusted, e.i, e.j)

    @staticmethod
    def link(adj: dict[int, set[int]], i: int, j: int) -> None:
        adj.setdefault(i, set()).add(j)
        adj.setdefault(j, set()).add(i)

    def known_conflict(self, poses: frozenset[int]) -> frozenset[int] | None:
        for p in poses:
            for n in self.by_pose.get(p, ()):
                if self.conflicts[n] <= poses:
                    return self.conflicts[n]
        return None

    def add_conflict(self, poses: frozenset[int], before: ConflictStats) -> None:
        now = self.oracle.stats()
        self.by_pose.setdefault(min(poses), []).append(len(self.conflicts))
        self.conflicts.append(poses)
        self.costs.append(ConflictStats(now.solves - before.solves, now.seconds - before.seconds))

    def cycle(self, i: int, j: int, max_hops: int, banned: set[int]) -> frozenset[int] | None:
        """Poses of the shortest trusted path i→j that holds no distrusted closure as a chord."""
        for _ in range(4):
            path = shortest_path(self.trusted, i, j, max_hops, banned)
            if path is None:
                return None
            poses = frozenset(path)
            chord = next((q for p in path for q in self.distrusted.get(p, ()) if q in poses and {p, q} != {i, j}), None)
            if chord is None:
                return poses
            banned = banned | ({chord} - {i, j})
        return None

    def test(self, i: int, j: int, poses: frozenset[int]) -> frozenset[int] | None:
        """None when G[poses] is consistent, else a minimal conflict inside it (reused if known)."""
        known = self.known_conflict(poses)
        if known is not None:
            return known
        before = self.oracle.stats()
        if self.oracle.is_feasible(poses):
            return None
        order = sorted(poses - {i, j}) + [i, j]  # endpoints last: the filter tries the chords' poses first
        conflict = deletion_filter(self.oracle, order)
        self.add_conflict(conflict, before)
        return conflict


def detect(
    graph: PoseGraph, confidence: float = 0.99, max_hops: int = 100, cycles: int = 2, stiff_hops: int = 3
) -> Detection:
    """Flag the loop closures of `graph` that no consistent cycle supports; see the module docstring."""
    start = time.perf_counter()
    nlp = build_nlp(graph, confidence)
    state = _State(graph, nlp)
    closures = sorted(graph.loop_closures, key=lambda n: (abs(graph.edges[n].i - graph.edges[n].j), n))
    trusted: dict[int, int] = {}  # closure -> hops of the cycle that passed
    distrusted: set[int] = set()
    pending, last_pass = closures, False
    while pending:  # later passes retry closures that lacked a (second) cycle; trust only grows
        waiting = []
        for n in pending:
            e = graph.edges[n]
            hops, failures = _judge(state, e.i, e.j, max_hops, cycles)
            if hops:
                trusted[n] = hops
                state.link(state.trusted, e.i, e.j)
            elif failures >= cycles or (failures and last_pass):
                distrusted.add(n)
                state.link(state.distrusted, e.i, e.j)
            else:
                waiting.append(n)
        if len(waiting) == len(pending):
            if last_pass:
                break
            last_pass = True
        pending = waiting
    _retest(state, graph, trusted, distrusted, cycles, stiff_hops)
    closure_set = set(closures)
    sets = [frozenset(c for c in nlp.induced_constraints(v) if c in closure_set) for v in state.conflicts]
    # A conflict whose closures all passed some other cycle is a false alarm at this confidence;
    # the others are hit through their distrusted closures (a trusted one is a hub that passed).
    confirmed = [s & distrusted for s in sets if s & distrusted]
    hitting = minimum_hitting_set(confirmed)
    flagged = sorted(hitting.chosen)
    consistent = _consistent_without(graph, flagged, confidence)
    conflicts = [
        Conflict(v, frozenset(nlp.induced_constraints(v)), cost, "slam")
        for v, cost, s in zip(state.conflicts, state.costs, sets)
        if s & hitting.chosen
    ]
    return Detection(
        flagged, conflicts, state.oracle.solves + 1, time.perf_counter() - start, consistent, hitting, sorted(pending), nlp
    )


def _retest(
    state: _State, graph: PoseGraph, trusted: dict[int, int], distrusted: set[int], cycles: int, stiff_hops: int
) -> None:
    """Closures trusted on a long, weak cycle are tested again on a shorter one, now that trust is dense."""
    for n, hops in sorted(trusted.items(), key=lambda item: -item[1]):
        if hops <= stiff_hops:
            continue
        e = graph.edges[n]
        state.trusted[e.i].discard(e.j)
        state.trusted[e.j].discard(e.i)
        new_hops, failures = _judge(state, e.i, e.j, hops - 1, cycles)
        if failures >= cycles:
            del trusted[n]
            distrusted.add(n)
            state.link(state.distrusted, e.i, e.j)
        else:
            state.link(state.trusted, e.i, e.j)
            trusted[n] = new_hops or hops


def _judge(state: _State, i: int, j: int, max_hops: int, cycles: int) -> tuple[int, int]:
    """(hops of a consistent cycle through closure (i, j) or 0, failed pose-disjoint cycles before it)."""
    banned: set[int] = set()
    failed = 0
    for _ in range(cycles):
        poses = state.cycle(i, j, max_hops, banned)
        if poses is None:
            break
        conflict = state.test(i, j, poses)
        if conflict is None:
            return len(poses) - 1, failed
        if i in conflict and j in conflict:
            failed += 1
        banned |= set(poses) - {i, j}
    return 0, failed


def _consistent_without(graph: PoseGraph, flagged: list[int], confidence: float) -> bool:
    """One solve of the whole graph minus the flagged closures (a fresh NLP: removal is not induced)."""
    return build_nlp(graph.without(flagged), confidence).is_feasible()


__all__ = ["Detection", "LOOP_CLOSURE", "detect"]
