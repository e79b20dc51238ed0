"""The deletion filter over variables (paper's "General 1"; Amaldi et al. 1999): linear in |X|."""

from __future__ import annotations

from collections.abc import Sequence

from gtsam_fnlp.oracle import FeasibilityOracle


def deletion_filter(oracle: FeasibilityOracle, candidates: Sequence[int]) -> frozenset[int]:
    """A minimal infeasible subset of `candidates` (G[candidates] must be infeasible).

    Drop each variable in turn; keep it out when the rest stays infeasible. One solve per
    variable, and what remains is minimal: every variable left was needed at its turn.
    """
    kept = list(candidates)
    for v in list(candidates):
        trial = [k for k in kept if k != v]
        if not oracle.is_feasible(trial):
            kept = trial
    return frozenset(kept)
