"""QuickXplain over variables (paper's "General 2"; Junker 2004): divide and conquer."""

from __future__ import annotations

from collections.abc import Sequence

from gtsam_fnlp.oracle import FeasibilityOracle


def quickxplain(oracle: FeasibilityOracle, candidates: Sequence[int]) -> frozenset[int]:
    """A minimal infeasible subset of `candidates` (G[candidates] must be infeasible).

    Splits the candidates in halves, in their given order, so variables that are close in
    that order (a keyframe, a trajectory segment) are kept or dropped together; needs about
    k·log(n/k) solves for a conflict of k variables among n.
    """

    def qx(base: list[int], changed: bool, cs: list[int]) -> list[int]:
        if changed and not oracle.is_feasible(base):
            return []
        if len(cs) == 1:
            return cs
        half = len(cs) // 2
        c1, c2 = cs[:half], cs[half:]
        d2 = qx(base + c1, True, c2)
        d1 = qx(base + d2, bool(d2), c1)
        return d1 + d2

    return frozenset(qx([], False, list(candidates)))
