"""Minimum hitting sets of conflicts: the fewest loop closures that break every conflict found.

Conflicts that share no closure are independent, so the instance splits into connected
components. A component with at most `exact_limit` closures is solved exactly as a 0/1
program (scipy's HiGHS MILP); a bigger one greedily, which is within a factor H(d) =
1 + 1/2 + … + 1/d of the optimum, d the most conflicts any one closure is in (Chvátal 1979).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import Bounds, LinearConstraint, milp
from scipy.sparse import coo_matrix


@dataclass(frozen=True)
class HittingSet:
    """The chosen elements; `exact` when every component was solved to optimality, else the greedy bound."""

    chosen: frozenset[int]
    exact: bool
    bound: float  # chosen cost <= bound * optimum (1.0 when exact)


def _components(sets: Sequence[frozenset[int]]) -> list[list[int]]:
    parent: dict[int, int] = {}

    def find(x: int) -> int:
        while parent.setdefault(x, x) != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for s in sets:
        items = list(s)
        for x in items[1:]:
            parent[find(x)] = find(items[0])
    groups: dict[int, list[int]] = {}
    for n, s in enumerate(sets):
        groups.setdefault(find(next(iter(s))), []).append(n)
    return list(groups.values())


def _exact(sets: list[frozenset[int]], cost: Mapping[int, float]) -> frozenset[int] | None:
    items = sorted(set().union(*sets))
    col = {x: n for n, x in enumerate(items)}
    rows = [r for r, s in enumerate(sets) for _ in s]
    cols = [col[x] for s in sets for x in s]
    a = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(sets), len(items)))
    c = np.array([cost.get(x, 1.0) for x in items])
    res = milp(
        c,
        constraints=LinearConstraint(a, lb=1.0),
        integrality=np.ones(len(items)),
        bounds=Bounds(0, 1),
        options={"time_limit": 10.0},
    )
    if res.x is None or res.status != 0:
        return None
    return frozenset(x for x, v in zip(items, res.x) if v > 0.5)


def _greedy(sets: list[frozenset[int]], cost: Mapping[int, float]) -> frozenset[int]:
    open_sets = set(range(len(sets)))
    member: dict[int, set[int]] = {}
    for n, s in enumerate(sets):
        for x in s:
            member.setdefault(x, set()).add(n)
    chosen: set[int] = set()
    while open_sets:
        best = max(member, key=lambda x: (len(member[x] & open_sets) / cost.get(x, 1.0), -x))
        chosen.add(best)
        open_sets -= member[best]
    return frozenset(chosen)


def minimum_hitting_set(
    sets: Sequence[frozenset[int]], cost: Mapping[int, float] | None = None, exact_limit: int = 500
) -> HittingSet:
    """A least-cost set meeting every one of `sets` (each non-empty); costs default to 1."""
    cost = dict(cost or {})
    if any(not s for s in sets):
        raise ValueError("an empty conflict cannot be hit")
    chosen: set[int] = set()
    exact, bound = True, 1.0
    for comp in _components(sets):
        part = [sets[n] for n in comp]
        items = set().union(*part)
        size = len(items)
        common = frozenset.intersection(*part)
        if common:  # one element meets them all: the cheapest such is optimal (no MILP needed)
            chosen.add(min(common, key=lambda x: (cost.get(x, 1.0), x)))
            continue
        picked = _exact(part, cost) if size <= exact_limit else None
        if picked is None:
            picked = _greedy(part, cost)
            degree = max(sum(1 for s in part if x in s) for x in set().union(*part))
            exact, bound = False, max(bound, sum(1.0 / k for k in range(1, degree + 1)))
        chosen |= picked
    return HittingSet(frozenset(chosen), exact, bound)
