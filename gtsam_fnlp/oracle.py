"""A counting, caching front of the solver: the unit every conflict extractor pays in.

Feasibility of variable-induced subgraphs is monotone: if G[S] is feasible, so is G[S'] for
every S' ⊆ S (restrict the solution), and if G[S] is infeasible, so is every superset. The
oracle answers such questions from what it already solved and counts only real solves.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING

import gtsam

from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.errors import SolveBudgetError
from gtsam_fnlp.solver import Search, SolveResult, solve_component, verification_count, verification_starts

if TYPE_CHECKING:
    from gtsam_fnlp.nlp import FactoredNLP
    from gtsam_fnlp.solver import SolverConfig


class _SubsetIndex:
    """Sets filed under their smallest key, for "is a stored set inside S?" without a scan of them all.

    A stored set lies inside S only if its smallest key is in S, so a query looks at the sets filed
    under S's own keys (and the empty set) alone: its cost follows |S| and the sets near it, not
    how many are stored. Insertion order is kept, for whoever lists the sets.
    """

    def __init__(self) -> None:
        self._sets: dict[frozenset[int], None] = {}
        self._by_key: dict[int | None, dict[frozenset[int], None]] = {}

    @staticmethod
    def _key(s: frozenset[int]) -> int | None:
        return min(s) if s else None

    def __contains__(self, s: object) -> bool:
        return s in self._sets

    def __iter__(self) -> Iterator[frozenset[int]]:
        return iter(self._sets)

    def __len__(self) -> int:
        return len(self._sets)

    def add(self, s: frozenset[int]) -> None:
        if s not in self._sets:
            self._sets[s] = None
            self._by_key.setdefault(self._key(s), {})[s] = None

    def discard(self, s: frozenset[int]) -> None:
        if s in self._sets:
            del self._sets[s]
            del self._by_key[self._key(s)][s]

    def _inside(self, s: frozenset[int]) -> Iterator[frozenset[int]]:
        """The stored sets inside `s`, from the buckets of its keys (or, when fewer, from every bucket)."""
        by_key = self._by_key
        yield from by_key.get(None, ())
        if len(by_key) < len(s):
            yield from (i for k, bucket in by_key.items() if k in s for i in bucket if i <= s)
        else:
            yield from (i for k in s for i in by_key.get(k, ()) if i <= s)

    def subsets_of(self, s: frozenset[int]) -> list[frozenset[int]]:
        """The stored sets inside `s`."""
        return list(self._inside(s))

    def any_subset_of(self, s: frozenset[int]) -> bool:
        """True iff some stored set lies inside `s`."""
        return next(self._inside(s), None) is not None

    def drop_subsets_of(self, s: frozenset[int]) -> None:
        """Remove every stored set inside `s`."""
        for i in self.subsets_of(s):
            self.discard(i)


class FeasibilityOracle:
    """Answers "is G[S] feasible?" for one NLP, counting the NLPs it actually solves.

    A feasible answer is always certified: LM reached values that satisfy the criterion.
    An infeasible one is LM failing from the initial values and from `restarts` perturbed
    ones. With `screen=True` the oracle answers from the first run alone and keeps that
    infeasible answer *provisional*; `confirm` runs `confirm_restarts` restarts on a conflict
    before it is returned, unless a full answer on it or a subset already exists, which stands in
    (making every conflict take the multi-start solve took about 4x longer to label Train NLPs, and
    bench/bench_labels.py's attack proved as many conflicts feasible). Extractors then narrow down on cheap
    answers (most of a search's solves are infeasible, and restarts made up two thirds of their
    cost); each conflict they return is infeasible by at least a full answer and minimal by
    certified feasible answers.
    """

    def __init__(
        self,
        nlp: FactoredNLP,
        config: SolverConfig | None = None,
        infer: bool = True,
        warm_start: bool = False,
        screen: bool = False,
        max_solves: int | None = None,
        keep_failed: bool = False,
    ) -> None:
        self.nlp = nlp
        self.max_solves = max_solves  # a budget: the solve after the last one allowed raises SolveBudgetError
        self.config = config or nlp.config
        self.infer = infer
        self.screen = screen and self.config.verify.confirm_restarts > 0  # without restarts run 0 is the full solve
        # Warm start (off by default): every solve begins from the latest feasible solution known for
        # each variable. On small manipulation NLPs it cuts neither solves nor time, and it makes a
        # verdict depend on the order of earlier queries.
        self._start = gtsam.Values(nlp.values) if warm_start else None
        self._witnesses: dict[frozenset[int], gtsam.Values] = {}  # feasible solved set -> its solution
        self.solves = 0
        self.seconds = 0.0
        # of `seconds`, spent in `verify`: what each returned conflict costs once, however found
        self.verify_seconds = 0.0
        # called after each counted solve with the oracle and the size of the set solved: a long extraction's progress
        self.on_solve: Callable[[FeasibilityOracle, int], None] | None = None
        self._known: dict[frozenset[int], bool] = {}  # full (non-provisional) answers
        self._feasible: list[frozenset[int]] = []
        self._infeasible = _SubsetIndex()  # confirmed by the full solve
        self._provisional = _SubsetIndex()  # infeasible by the first run alone
        # The best failed result per set: the base of local restarts, and with `keep_failed` where a set's failed solve
        # ended (`failed_values`), a start for a question about that set at another level that LM need not descend to
        self._keep_failed = keep_failed
        self._stuck: dict[frozenset[int], SolveResult] = {}
        self._verified: set[frozenset[int]] = set()  # conflicts that failed their verification restarts too
        # sets answered infeasible, then solved by their confirmation or verification: LM's warm start fails there
        self._refuted: list[frozenset[int]] = []
        # A failed search per set (and whether it ran afresh): the smallest set it tried and never solved (None: none),
        # and how many sets had been refuted when it failed (a later refuted set is a start it did not have).
        self._stalls: dict[tuple[frozenset[int], Search, bool], tuple[frozenset[int] | None, int]] = {}

    def known(self, variables: Iterable[int]) -> bool | None:
        """The answer if it follows from earlier solves, else None.

        A certified feasible answer (the set or a superset solved feasible) wins over an
        infeasible one; provisional infeasible answers count only while screening.
        """
        s = frozenset(variables)
        exact = self._known.get(s)
        if exact is True or (self.infer and any(s <= f for f in self._feasible)):
            return True
        if exact is False or (self.screen and s in self._provisional):
            return False
        if self.infer:
            if self._infeasible.any_subset_of(s):
                return False
            if self.screen and self._provisional.any_subset_of(s):
                return False
        return None

    def record(self, variables: Iterable[int], feasible: bool) -> None:
        """Take an answer learned elsewhere (a label, a solve from another process)."""
        s = frozenset(variables)
        self._known[s] = feasible
        if feasible:
            self._feasible.append(s)
        else:
            self._infeasible.add(s)
        self._provisional.discard(s)
        if feasible:  # a certified answer overturns every infeasible one on S or a subset of it
            self._infeasible.drop_subsets_of(s)
            self._provisional.drop_subsets_of(s)

    def is_feasible(self, variables: Iterable[int]) -> bool:
        """G[S] is feasible iff each connected component is; each unknown component is one solve."""
        s = frozenset(variables)
        answer = self.known(s)
        if answer is not None:
            return answer
        components = self.nlp.connected_components(s)
        if len(components) == 1:
            return self._solve(s)
        # Components already known infeasible decide at once; then solve the rest, smallest first.
        unknown = []
        for c in components:
            known = self.known(c)
            if known is False:
                return False
            if known is None:
                unknown.append(c)
        feasible = all(self._solve(c) for c in sorted(unknown, key=len))
        if feasible:
            self.record(s, True)
        return feasible  # an infeasible S is answered later from its infeasible component

    def confirm(self, variables: Iterable[int]) -> bool:
        """True iff G[S] is infeasible by a confirmation solve (while screening; else by a full answer).

        The confirmation starts LM from the witness of each one-smaller subset and from
        `confirm_restarts` perturbed values. False means S, once thought infeasible, is
        feasible: the answer and its witness are kept, so a search that went wrong on a
        provisional answer does not repeat it.
        """
        s = frozenset(variables)
        if not self.screen:
            return not self.is_feasible(s)
        if self.known(s) is True:
            return False
        components = sorted(self.nlp.connected_components(s), key=len)
        if any(self._infeasible.any_subset_of(c) for c in (s, *components)):  # a full answer / a confirmation says so
            return True
        for c in components:
            if self.known(c) is not True and not self._solve(c, full=True):
                return True
        self._refuted_now(s)
        return False

    def verify(self, variables: Iterable[int]) -> bool:
        """True iff G[S], answered infeasible, also fails the config's verification starts (`verification_starts`)
        and the config's `verify.search`.

        Called on a conflict before an extractor returns it. False means G[S] is feasible after
        all: the answer and its witness are kept, so the next reduction looks elsewhere. With no
        verification start configured, True for any set not known feasible.
        """
        s = frozenset(variables)
        if self.known(s) is True:
            return False
        searches = self.config.verify.search is not None
        nothing_to_try = (
            self.config.verify.starts is None and verification_count(self.config, len(s)) <= 0 and not searches
        )
        if nothing_to_try or s in self._verified:
            return True
        before = self.seconds
        try:
            for c in sorted(self.nlp.connected_components(s), key=len):
                if self.known(c) is True:
                    continue
                # Verification solves run long: the search's as first runs, the starts under `verify_iterations`.
                if searches and self.search(c, self.config.verify.search, first=True):
                    continue
                starts = verification_starts(self.nlp, sorted(c), self.config)
                cap = self.config.lm.verify_iterations
                cap = self.config.lm.max_iterations if cap is None else cap
                if not starts or not self._run(c, starts, start_cap=cap):  # none solved it: the answer stands
                    self._verified.add(s)
                    return True
            self._refuted_now(s)
            return False
        finally:
            self.verify_seconds += self.seconds - before

    @contextmanager
    def strict(self) -> Iterator[FeasibilityOracle]:
        """Within the block every answer is a full one: no screening, provisional answers unused."""
        screen, self.screen = self.screen, False
        try:
            yield self
        finally:
            self.screen = screen

    def _solve(self, component: frozenset[int], full: bool = False) -> bool:
        """One NLP: LM on a connected G[S], counted and remembered (no constraint: feasible, no solve).

        Without screening: runs 0..restarts (only the restarts after a provisional answer).
        Screening: run 0 only; with `full` (a confirmation) one multi-start solve: LM from the
        witness of each one-smaller subset (a start that satisfies all but one variable's
        constraints) and from fresh solutions of `confirm_subsets` of them, then runs
        0..confirm_restarts, skipping the runs that already failed on this very set. `confirm`
        accepts a set without solving when a full answer already holds one of its subsets infeasible.
        """
        if not self.screen:
            if component in self._provisional:  # run 0 already failed here: only the restarts are left
                if not self.config.restarts.count:
                    self.record(component, False)
                    return False
                return self._run(component, range(1, 1 + self.config.restarts.count))
            return self._run(component, None)
        if not full:
            return self._run(component, (0, *self._refuted_start(component)), provisional=True)
        members = sorted(component)
        witnesses = [self.witness(component - {v}) for v in members]
        for v in _spread(members, self.config.verify.confirm_subsets):
            witnesses.append(self._fresh_witness(component - {v}))
        starts: list[int | gtsam.Values] = []
        for witness in witnesses:
            if witness is not None:
                start = gtsam.Values(self.nlp.values)
                start.update(witness)
                starts.append(start)
        # Skip the runs that already failed on this very set: run 0 (screened) or 0..restarts (a full answer).
        first = (
            1 + self.config.restarts.count
            if self._known.get(component) is False
            else int(component in self._provisional)
        )
        runs = [*starts, *range(first, 1 + self.config.verify.confirm_restarts)]
        return bool(runs) and self._run(component, runs)  # no run left: the full answer is all there is

    def _refuted_now(self, s: frozenset[int]) -> None:
        """S, answered infeasible, is solved after all: record it, and drop the screening answers on its supersets.

        Those came from the run LM failed on S from, so they say nothing of the rest of each superset; asked again,
        a superset gets a start that holds S at its solution (`_refuted_start`).
        """
        self._refuted.append(s)
        self.record(s, True)
        for p in [p for p in self._provisional if s < p]:
            self._provisional.discard(p)

    def _refuted_start(self, s: frozenset[int]) -> list[gtsam.Values]:
        """A second start for G[S] where S holds a refuted set: that set at its certified solution, the rest of S from
        the solutions of other solved sets, largest overlap first, and the initial values where none reaches.

        LM from the initial values failed on the refuted set itself, so on S it most likely fails there again, and a
        reduction inside a plan that is truly infeasible elsewhere then narrows onto the refuted set once more.
        """
        inside = [r for r in self._refuted if r < s]
        if not inside:
            return []
        refuted = max(inside, key=len)
        start, whole = self._at_solution(self.nlp.values, refuted)
        if not whole:
            return []
        left = set(s - refuted)
        for solved, witness in sorted(self._witnesses.items(), key=lambda item: -len(item[0] & left)):
            taken = sorted(solved & left)
            if not taken:  # all it would give is taken already; a later, smaller set may still give the rest
                continue
            start.update(witness.extract(taken))
            left.difference_update(taken)
        return [start]

    def _at_solution(self, start: gtsam.Values, s: frozenset[int]) -> tuple[gtsam.Values, bool]:
        """A copy of `start` with each connected part of G[S] at its certified solution, and whether every part has one
        (a part without keeps `start`'s values)."""
        moved = gtsam.Values(start)
        whole = True
        for c in self.nlp.connected_components(s):
            witness = self.witness(c)
            if witness is None:
                whole = False
            else:
                moved.update(witness.extract(sorted(c)))
        return moved, whole

    def _count(self, component: frozenset[int], clock: float) -> None:
        """One NLP solved, begun at `clock` (`time.perf_counter`): counted, timed, and reported to `on_solve`."""
        self.seconds += time.perf_counter() - clock
        self.solves += 1
        if self.on_solve is not None:
            self.on_solve(self, len(component))

    def _spend(self) -> None:
        """Raise `SolveBudgetError` if one more solve would exceed `max_solves`."""
        if self.max_solves is not None and self.solves >= self.max_solves:
            raise SolveBudgetError(f"the budget of {self.max_solves} solves is spent")

    def _fresh_witness(self, subset: frozenset[int]) -> gtsam.Values | None:
        """A solution of a connected G[subset] found from the initial values (a full solve, counted).

        A subset known feasible only through a superset has that superset's solution as witness,
        which the superset's other constraints may have bent far from where G[S] is solvable; a
        solve of the subset alone stays near the plan. An infeasible result is not recorded: it
        is a local failure on a set already known feasible.
        """
        if len(subset) == 0 or len(self.nlp.connected_components(subset)) != 1:
            return None
        result = self._solve_if_feasible(subset, None)
        return None if result is None or result.runs == 0 else result.values  # no constraint: no witness

    def solve_from(self, variables: Iterable[int], solved: Iterable[int]) -> bool:
        """True iff LM from the solution known for G[solved] (the other variables at their initial values) solves G[S].

        One run per unknown component of S, counted. Only a success is recorded: one start failing says
        nothing that restarts have not. False also when no solution of G[solved] is known.
        """
        if self.known(variables) is True:
            return True
        witness = self.witness(solved)
        if witness is None:
            return False
        start = gtsam.Values(self.nlp.values)
        start.update(witness)
        return self.solve_start(variables, start)

    def solve_start(
        self, variables: Iterable[int], start: gtsam.Values, first: bool = False, fresh: bool = False
    ) -> bool:
        """True iff one LM run from `start` (holding every key of S) solves G[S]; one counted run per unknown component.

        The run has a restart's iteration cap, or with `first` the first run's (a search's main solve of each set).
        With `fresh`, components known feasible are solved again from `start` and S's witness becomes the new
        solution: a backtracking search backs away from the solution on record.
        Only a success is recorded, with its witness: one start failing says nothing that restarts have not.
        """
        s = frozenset(variables)
        if not fresh and self.known(s) is True:
            return True
        components = sorted(self.nlp.connected_components(s), key=len)
        for c in components:
            if not fresh and self.known(c) is True:
                continue
            runs, warm = ((0,), start) if first else ([start], None)  # run 0 from `start`, or `start` as a restart
            if self._solve_if_feasible(c, runs, warm=warm) is None:
                return False
        # one witness for S: each component's, or x⁰ where it has no constraint
        if len(components) > 1 or self.witness(s) is None:
            witness = gtsam.Values()
            for c in components:
                known = self.witness(c)
                witness.insert((self.nlp.values if known is None else known).extract(sorted(c)))
            self._witnesses[s] = witness
        self.record(s, True)
        return True

    def search(
        self, variables: Iterable[int], search: Search | None = None, first: bool = True, afresh: bool = False
    ) -> bool:
        """True iff the domain's search (`search`, default `SolverConfig.policy.search`) solves G[S]: S is then feasible,
        with a witness.

        Its solves are counted like any other, each with the first run's iteration cap (`first`) or a restart's;
        False when no search is configured. `afresh`: every set the search asks for is solved from the search's own
        start, none answered from the record, whose solutions of those sets came from other starts (the warm start, a
        reduction's) and can stall a search that grows from them where its own chain of solutions does not.
        A solve of the search that fails runs again with a refuted set at its solution (`_searched_refuted`). A failed
        search is not run again on S until a set is refuted inside where it stalled.
        """
        search = search or self.config.policy.search
        if search is None:
            return False
        s = frozenset(variables)
        if self.known(s) is True:
            return True
        if self._stalled_before(s, search, afresh):  # it would retry the starts that failed
            return False
        solved: dict[frozenset[int], bool] = {}
        tried: set[tuple[frozenset[int], frozenset[int]]] = set()  # (subset, refuted set) starts already run

        def solve(subset: Sequence[int], start: gtsam.Values, fresh: bool = False) -> gtsam.Values | None:
            key = frozenset(subset)
            ok = self.solve_start(subset, start, first=first, fresh=fresh or afresh) or any(
                self.solve_start(subset, moved, first=first, fresh=fresh or afresh)
                for moved in self._searched_refuted(key, start, solved, tried)
            )
            solved[key] = solved.get(key, False) or ok
            return self.witness(subset) if ok else None

        if search(self.nlp, sorted(s), solve) and self.known(s) is True:
            return True
        never = [t for t, ok in solved.items() if not ok]
        self._stalls[s, search, afresh] = (min(never, key=len) if never else None), len(self._refuted)
        return False

    def _stalled_before(self, s: frozenset[int], search: Search, afresh: bool) -> bool:
        """True iff the search failed on S before and no set refuted since lies inside where it stalled (S itself when
        it stalled nowhere): run again, it would only retry the starts that failed."""
        if (s, search, afresh) not in self._stalls:
            return False
        stalled, refuted = self._stalls[s, search, afresh]
        return not any(r <= (stalled or s) for r in self._refuted[refuted:])

    def _searched_refuted(
        self,
        s: frozenset[int],
        start: gtsam.Values,
        solved: dict[frozenset[int], bool],
        tried: set[tuple[frozenset[int], frozenset[int]]],
    ) -> Iterator[gtsam.Values]:
        """Further starts for a search's failed solve of G[S]: `start` with a refuted set inside S at its certified
        solution, newest first, each once per S, for the refuted sets that reach beyond every set the search has
        `solved` so far (the sets it asked for, and whether it solved each).

        A refuted set is one LM failed on from the initial values and another start solved: the search's own start,
        built on the same initial values, most likely fails there again (an earlier choice that blocks a later part
        of the set), and the refuted set's solution holds a choice that works.
        """
        for refuted in reversed(self._refuted):
            if not refuted <= s or (s, refuted) in tried or any(ok and refuted <= t for t, ok in solved.items()):
                continue
            tried.add((s, refuted))
            yield self._at_solution(start, refuted)[0]

    def stalled(self, variables: Iterable[int]) -> frozenset[int] | None:
        """Where a failed search got stuck inside S: the smallest subset of S (S itself included) that a search of S or
        of a superset tried from every start it had and never solved, and that no later solve showed feasible. Where a
        conflict of S most likely lies."""
        s = frozenset(variables)
        stalls = [t for t, _ in self._stalls.values()]
        inside = [t for t in stalls if t is not None and t <= s and self.known(t) is not True]
        return min(inside, key=len) if inside else None

    def search_whole(self) -> bool:
        """True iff the domain search solves the whole problem (`search`, which runs a failed search only once).

        Called when a conflict is refuted (`SolverConfig.policy.search_on_refutation`): a solution of the whole problem
        answers every later question about its subsets at once. Later calls return what is known.
        """
        if not self.config.policy.search_on_refutation:
            return self.known(self.nlp.keys) is True
        return self.search(self.nlp.keys, afresh=True)

    def _solve_if_feasible(
        self, component: frozenset[int], runs: Sequence[int | gtsam.Values] | None, warm: gtsam.Values | None = None
    ) -> SolveResult | None:
        """LM `runs` on a connected G[component] (run 0 from `warm` where given), counted; a feasible result is
        recorded with its witness, else None.

        A component with no constraint is feasible without a solve: its result has `runs == 0`.
        """
        self._spend()
        clock = time.perf_counter()
        result = solve_component(self.nlp, sorted(component), self.config, warm=warm, runs=runs)
        if result.runs == 0:
            return result
        self._count(component, clock)
        if not result.feasible:
            return None
        self.record(component, True)
        self._witnesses[component] = result.values
        return result

    def _run(
        self,
        component: frozenset[int],
        runs: Sequence[int | gtsam.Values] | None,
        start_cap: int | None = None,
        provisional: bool = False,
    ) -> bool:
        """One solve: LM `runs` (see `solve_component`, as its `start_cap`) on G[component], counted and remembered.

        An infeasible result is a full answer unless it is `provisional` (a screening's run 0, with its refuted start).
        """
        self._spend()
        clock = time.perf_counter()
        result = solve_component(
            self.nlp, sorted(component), self.config, self._start, runs, self._stuck.get(component), start_cap
        )
        if not result.feasible and (self._keep_failed or self.config.restarts.hops is not None):
            self._stuck[component] = result
        if result.feasible or not provisional:
            self.record(component, result.feasible)
        else:
            self._provisional.add(component)
        if result.runs == 0:  # nothing to solve: solve_component found no constraint in G[S]
            return True
        self._count(component, clock)
        if result.feasible:
            self._witnesses[component] = result.values
            if self._start is not None:
                self._start.update(result.values)
        return result.feasible

    def failed_values(self, variables: Iterable[int]) -> gtsam.Values | None:
        """Where the best failed solve of exactly this set ended (None: none, or not kept: `keep_failed`)."""
        stuck = self._stuck.get(frozenset(variables))
        return None if stuck is None else stuck.values

    def feasible_supersets(self, variables: Iterable[int]) -> list[frozenset[int]]:
        """Sets solved feasible that contain `variables`: each one's solution, restricted, is a witness."""
        s = frozenset(variables)
        return [f for f in self._witnesses if s <= f]

    def witness(self, variables: Iterable[int]) -> gtsam.Values | None:
        """Values satisfying every constraint of G[S]: S's own latest solution, else a solved feasible superset's."""
        s = frozenset(variables)
        own = self._witnesses.get(s)
        if own is not None:
            return own
        for f, values in self._witnesses.items():
            if s <= f:
                return values
        return None

    def stats(self) -> ConflictStats:
        return ConflictStats(self.solves, self.seconds)


def _spread(items: Sequence[int], count: int) -> list[int]:
    """Up to `count` of `items`, evenly spaced (all of them when there are few)."""
    if count <= 0:
        return []
    if len(items) <= count:
        return list(items)
    return [items[round(i * (len(items) - 1) / max(count - 1, 1))] for i in range(count)]
