"""Wrong loop closures found as minimal conflicts of the pose graph, then a minimum hitting set.

Structure, not the whole graph, is searched. Loop closures are tested small-span first, each
on its shortest cycle through edges already trusted (odometry, then closures that passed).
Thanks to the closure variables (`slam_demo.nlp`), G[cycle] holds exactly the closure under
test, the cycle's own edges and the odometry among its poses, never another closure: an
undecided or wrong closure elsewhere cannot decide the test. A shortest path has no chord
among the trusted edges, so the cycle is simple, and a simple cycle that fails is a minimal
conflict as it stands (drop any variable and what is left is a tree, which fits exactly); the
core's deletion filter is run only when the subgraph is not a simple cycle.

A simple cycle whose loop closes well within its noise is passed in closed form, without a solve:
its first-order χ² (the composed loop error against its propagated covariance, `slam_demo.cycles`)
is under half the test's threshold, where the corrections are small and first order is accurate.
On w10000 that is 9 of 10 cycles. Every other cycle goes to the oracle, so every conflict is an LM
verdict.

A consistent cycle makes the closure trusted, which shortens and stiffens the cycles of the
closures after it. An inconsistent one is a conflict; the closure then gets another,
pose-disjoint cycle, and only a closure whose three cycles all fail is distrusted. The tests
are not independent: every cycle holds the closure's own measurement, so an inlier far out
in its own noise fails them together (on w10000 with 1 % outliers, 42 of 54 000 inliers failed
two cycles, where independent 99 % tests would give 5; a third cycle left 5).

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
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam

from gtsam_fnlp import ChiSquareCriterion, Conflict, ConflictStats, FactoredNLP, FeasibilityOracle
from gtsam_fnlp.extract import deletion_filter
from gtsam_fnlp.solver import chi2_quantile
from slam_demo.cycles import Leg, covariance, loop_chi2, loop_corrections
from slam_demo.hitting import HittingSet, minimum_hitting_set
from slam_demo.io import LOOP_CLOSURE, ODOMETRY, PoseGraph
from slam_demo.nlp import LINK_STIFFNESS, build_nlp, closure_key, plain_nlp
from slam_demo.search import TrustedGraph

STALL = 20  # a pass deciding under 1/STALL of its closures raises the hop limit
# A simple cycle whose first-order χ² (`slam_demo.cycles`) is at most PASS_BELOW times the test's threshold is
# consistent without a solve: its corrections are small, so first order is accurate. Every other cycle, and so
# every conflict, is the oracle's. Far above the threshold first order is not accurate (docs/slam.md).
PASS_BELOW = 0.5


Observer = Callable[["DetectorState", int, list[int], frozenset[int]], None]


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
    closed_form: int = 0  # cycles passed in closed form (`slam_demo.cycles`), not among the solves

    def flagged_pairs(self, graph: PoseGraph) -> list[tuple[int, int]]:
        return [(graph.edges[n].i, graph.edges[n].j) for n in self.flagged]


class DetectorState:
    """The trusted graph, the conflicts found so far and the oracle every solve goes through."""

    def __init__(
        self, graph: PoseGraph, nlp: FactoredNLP, closed_form: bool = True, observe: Observer | None = None
    ) -> None:
        self.graph, self.nlp = graph, nlp
        self.oracle = FeasibilityOracle(nlp, infer=False)  # inference scans every answer: O(n) per call
        self.search = TrustedGraph(graph.keys, [(e.i, e.j) for e in graph.edges])
        self.trusted = self.search.adjacency  # pose -> poses it shares a trusted edge with
        self.via: dict[tuple[int, int], list[int]] = {}  # pose pair -> trusted edges joining it
        self.conflicts: list[frozenset[int]] = []
        self.by_key: dict[int, list[int]] = {}
        self.costs: list[ConflictStats] = []
        criterion = nlp.config.criterion
        assert isinstance(criterion, ChiSquareCriterion)  # `slam_demo.nlp.solver_config`'s
        self.threshold = chi2_quantile(criterion.confidence, criterion.gauge_dim)  # a simple cycle's dof: d
        self.anchor = graph.keys[0]  # the pose under the prior
        self._legs: dict[tuple[int, bool], Leg] = {}  # (edge, walked from i to j) -> the leg
        self.closed_form = closed_form
        self.observe = observe
        self.passed_closed_form = 0  # cycles found consistent in closed form, without a solve
        for n, e in enumerate(graph.edges):
            if e.kind == ODOMETRY:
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
        edges = self.via[self._pair(p, q)]
        if any(self.graph.edges[m].kind == ODOMETRY for m in edges):
            return []
        return [closure_key(edges[0])]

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

    def legs(self, n: int, path: list[int]) -> list[Leg] | None:
        """The measurements of closure n's cycle along `path` as G[cycle] holds them; None unless a simple cycle.

        A shortest trusted path has no chord, so G[cycle] is simple unless two odometry edges join one pair.
        """
        legs = []
        for p, q in itertools.pairwise(path):
            edges = self.via[self._pair(p, q)]
            odometry = [m for m in edges if self.graph.edges[m].kind == ODOMETRY]
            if len(odometry) > 1:
                return None
            legs.append(self._leg(odometry[0] if odometry else edges[0], p))
        legs.append(self._leg(n, path[-1]))
        return legs

    def _leg(self, m: int, start: int) -> Leg:
        """Edge m walked from pose `start`; a closure's covariance includes its link's (σ / LINK_STIFFNESS)."""
        e = self.graph.edges[m]
        forward = e.i == start
        leg = self._legs.get((m, forward))
        if leg is None:
            sigma = covariance(e.noise)
            if e.kind != ODOMETRY:
                sigma = sigma * (1.0 + LINK_STIFFNESS**-2)
            leg = self._legs[(m, forward)] = Leg(m, e, forward, sigma)
        return leg

    def first_order_start(self, n: int, path: list[int], legs: list[Leg]) -> gtsam.Values:
        """The cycle's poses walked from its first along the measurements as first order corrects them
        (`cycles.loop_corrections`), each closure variable on its far pose: LM starts where the loop closes.
        Between factors read only relative poses, so the walk is moved rigidly onto the prior where it has one."""
        _, corrections = loop_corrections(legs)
        at = self.nlp.values.atPose3 if self.graph.is3d else self.nlp.values.atPose2
        poses = {path[0]: at(path[0])}
        for p, q, leg, delta in zip(path, path[1:], legs, corrections):
            z, _ = leg.traversed
            poses[q] = poses[p].compose(z.compose(type(z).Expmap(delta)))
        anchor = self.anchor  # the prior's pose stays where the prior holds it: move the walk rigidly
        shift = at(anchor).compose(poses[anchor].inverse()) if anchor in poses else None
        start = gtsam.Values()
        for key, pose in poses.items():
            poses[key] = pose if shift is None else shift.compose(pose)
            start.insert(key, poses[key])
        for leg in legs:  # closure n's leg, the last, walks from j back to i: its variable sits on j too
            if leg.edge.kind != ODOMETRY:
                start.insert(closure_key(leg.index), poses[leg.edge.j])
        return start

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

    def test(self, n: int, path: list[int], variables: frozenset[int]) -> frozenset[int] | None:
        """None when closure n's cycle G[variables] along `path` is consistent, else a minimal conflict inside it
        (reused if known). A clearly consistent simple cycle is passed in closed form, any other solved by the oracle."""
        if self.observe is not None:
            self.observe(self, n, path, variables)
        known = self.known_conflict(variables)
        if known is not None:
            return known
        legs = self.legs(n, path) if self.closed_form else None
        before = self.oracle.stats()
        if legs is None:
            consistent = self.oracle.is_feasible(variables)
        elif loop_chi2(legs) <= PASS_BELOW * self.threshold:
            self.passed_closed_form += 1
            return None
        else:  # one LM run, as `is_feasible` makes, from where first order closes the loop
            consistent = self.oracle.solve_start(variables, self.first_order_start(n, path, legs), first=True)
        if consistent:
            return None
        if legs is not None or self.is_simple_cycle(variables):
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
    closed_form: bool = True,
    observe: Observer | None = None,
) -> Detection:
    """Flag the loop closures of `graph` that no consistent cycle supports; see the module docstring.

    Cycles start at `max_hops` edges and the limit doubles, up to `longest`, whenever a pass stalls.
    With `closed_form`, a clearly consistent simple cycle passes without a solve (`slam_demo.cycles`).
    `observe(state, closure, path, variables)` sees each cycle before it is tested (benchmarks and tests
    compare the closed form with LM through it).
    """
    start = time.perf_counter()
    nlp = build_nlp(graph, confidence)
    state = DetectorState(graph, nlp, closed_form, observe)
    closures = sorted(graph.loop_closures, key=lambda n: (abs(graph.edges[n].i - graph.edges[n].j), n))
    trusted, distrusted, pending = _passes(state, closures, max_hops, longest, cycles)
    _retest(state, trusted, distrusted, cycles, stiff_hops)
    key_of = {closure_key(n): n for n in closures}
    sets = [frozenset(key_of[k] for k in v if k in key_of) for v in state.conflicts]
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
        flagged,
        conflicts,
        state.oracle.solves + 1,
        time.perf_counter() - start,
        consistent,
        hitting,
        sorted(pending),
        nlp,
        state.passed_closed_form,
    )


def _passes(
    state: DetectorState, closures: list[int], max_hops: int, longest: int, cycles: int
) -> tuple[dict[int, int], set[int], list[int]]:
    """(trusted closure -> hops, distrusted closures, undecided closures) after passes over `closures`.

    Later passes retry the closures that lacked a cycle; trust only grows. A pass that decides
    under 1/STALL of what it tried doubles the hop limit (cheap short cycles first, long ones only
    for the closures that still need them); at `longest`, a pass that decides nothing is followed
    by a last one in which a single failed cycle distrusts.
    """
    trusted: dict[int, int] = {}
    distrusted: set[int] = set()
    pending, last_pass, limit = closures, False, max_hops
    while pending:
        waiting = []
        for n in pending:
            hops, failures = _judge(state, n, limit, cycles)
            if hops:
                trusted[n] = hops
                state.trust(n)
            elif failures >= cycles or (failures and last_pass):
                distrusted.add(n)
            else:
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


def _retest(state: DetectorState, trusted: dict[int, int], distrusted: set[int], cycles: int, stiff_hops: int) -> None:
    """Closures trusted on a long, weak cycle are tested again on a shorter one, now that trust is dense."""
    for n, hops in sorted(trusted.items(), key=lambda item: -item[1]):
        if hops <= stiff_hops:
            continue
        state.untrust(n)
        new_hops, failures = _judge(state, n, hops - 1, cycles)
        if failures >= cycles:
            del trusted[n]
            distrusted.add(n)
        else:
            state.trust(n)
            trusted[n] = new_hops or hops


def _judge(state: DetectorState, n: int, max_hops: int, cycles: int) -> tuple[int, int]:
    """(hops of a consistent cycle through closure n or 0, failed pose-disjoint cycles before it)."""
    e = state.graph.edges[n]
    a = closure_key(n)
    banned: set[int] = set()
    failed = 0
    for _ in range(cycles):
        found = state.cycle(n, max_hops, banned)
        if found is None:
            break
        path, variables = found
        conflict = state.test(n, path, variables)
        if conflict is None:
            return len(path), failed
        if a in conflict:
            failed += 1
        banned |= set(path) - {e.i, e.j}
    return 0, failed


def _consistent_without(graph: PoseGraph, flagged: list[int], confidence: float) -> bool:
    """One solve of the whole graph minus the flagged closures (a fresh NLP: removal is not induced)."""
    return plain_nlp(graph.without(flagged), confidence).is_feasible()


__all__ = ["LOOP_CLOSURE", "Detection", "detect"]
