"""Several minimal conflicts with Reiter's hitting-set tree over any single-conflict reducer."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.errors import SolveBudgetError, UnsettledConflictError
from gtsam_fnlp.extract.confirmed import Reducer, reduce_confirmed
from gtsam_fnlp.oracle import FeasibilityOracle


def enumerate_conflicts(
    oracle: FeasibilityOracle,
    candidates: Sequence[int],
    reduce: Reducer,
    max_conflicts: int = 1,
    known: Sequence[frozenset[int]] = (),
) -> list[tuple[frozenset[int], ConflictStats]]:
    """Up to `max_conflicts` distinct minimal conflicts within G[candidates].

    Breadth-first over sets R of removed variables: G[X∖R] is either hit by a conflict
    already found (reuse it, no solve), feasible (a leaf), or reduced to a new conflict,
    which cannot contain a found one because it misses a variable of each. Each node's
    children remove one more variable of its conflict. Returns each conflict with the
    solves spent since the previous one. An unsettled branch or a spent solve budget raises only
    before the first conflict; after it, the search stops and keeps what it found.

    `known`: minimal conflicts found before (an earlier labelling's), trusted as given; the tree reuses
    them without a solve, so extending a labelling to more conflicts does not pay for these again. They
    lead the result, with zero stats, and count towards `max_conflicts`.
    """
    order = list(candidates)
    inside = set(order)
    for c in known:
        if not c or not c <= inside:
            raise ValueError(f"a known conflict must be a non-empty subset of the candidates, got {sorted(c)}")
    found: list[tuple[frozenset[int], ConflictStats]] = [
        (frozenset(c), ConflictStats(0, 0.0)) for c in dict.fromkeys(known)
    ]
    queue: deque[frozenset[int]] = deque([frozenset()])
    visited: set[frozenset[int]] = set()
    last = oracle.stats()
    while queue and len(found) < max_conflicts:
        removed = queue.popleft()
        if removed in visited:
            continue
        visited.add(removed)
        hit = next((c for c, _ in found if not (c & removed)), None)
        if hit is None:
            rest = [k for k in order if k not in removed]
            try:
                if oracle.is_feasible(rest):
                    continue
                hit = reduce_confirmed(oracle, reduce, rest)
            except (UnsettledConflictError, SolveBudgetError):
                if not found:  # nothing found, nothing known
                    raise
                break  # keep the conflicts already found: unsettled here, or out of solves (in a check or a reduction)
            if hit is None:  # a provisional answer: G[rest] is feasible after all
                continue
            now = oracle.stats()
            found.append((hit, ConflictStats(now.solves - last.solves, now.seconds - last.seconds)))
            last = now
        for v in order:
            if v in hit:
                queue.append(removed | {v})
    return found
