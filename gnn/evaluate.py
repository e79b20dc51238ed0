"""Tables I and II of the paper (§VI-C) for any model on any set of labelled records.

Table I: accuracy on feasible (y = 1) and on infeasible (y = 0) variables at p = 0.5.
Table II: the predicted subgraphs are the connected components of G[X_δ], X_δ = {i : p_i < δ},
on the record's constraint graph (δ = 0.5). A predicted component is *found* when it contains
a labelled minimal conflict (so it is infeasible); found_ratio = labelled conflicts inside some
found component / all labelled conflicts. A found component is *minimal* when it equals a
labelled conflict — one strictly larger holds an infeasible proper subset, so it is not.
Labels list only the conflicts the labeller found (it may stop at max_conflicts); given an
`is_minimal(record, variables)` oracle, a component containing no labelled conflict is also
checked, and counts as found and minimal when it is an unlabelled minimal conflict.
minimal_ratio = minimal / found components. Ratios are fractions in [0, 1], None when their
denominator is 0. `auc` is threshold-free: the chance that an infeasible variable scores below a
feasible one (ties count half), so models trained with other class weights compare fairly, and
`best_threshold` is the δ at which the smaller of Table I's two accuracies is largest (what δ = 0.5 would
read if the model were calibrated to balance them; chosen on the graded set, so an upper bound, not a result).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from torch import nn

from gnn.predict import predict
from gtsam_fnlp.components import components as _components
from gtsam_fnlp.records import GraphRecord

IsMinimal = Callable[[GraphRecord, Sequence[int]], bool]


def components(record: GraphRecord, variables: Sequence[int]) -> list[list[int]]:
    """Connected components of G[variables] (linked by the constraints all of whose variables are chosen)."""
    chosen = sorted(variables)
    edges = (record.constraint_vars[a] for a in record.induced_constraints(chosen))
    return sorted(_components(chosen, edges))


def predicted_subgraphs(record: GraphRecord, probs: np.ndarray, delta: float = 0.5) -> list[list[int]]:
    """CCA(G[X_δ]): the candidate infeasible subgraphs of Alg. 1 at threshold δ."""
    return components(record, [int(i) for i in np.flatnonzero(np.asarray(probs) < delta)])


def _ratio(a: int, b: int) -> float | None:
    return a / b if b else None


def ranking_auc(p_feasible: np.ndarray, infeasible: np.ndarray) -> float | None:
    """ROC AUC of 1 - p for telling infeasible variables from feasible ones (Mann–Whitney, ties half)."""
    p = np.asarray(p_feasible, dtype=np.float64)
    infeasible = np.asarray(infeasible, dtype=bool)
    n_inf, n_feas = int(infeasible.sum()), int((~infeasible).sum())
    if not n_inf or not n_feas:
        return None
    values, inverse = np.unique(-p, return_inverse=True)  # ascending 1 - p; equal scores share a rank
    counts = np.bincount(inverse, minlength=len(values))
    mid_rank = np.cumsum(counts) - (counts - 1) / 2.0  # average 1-based rank of each tie group
    rank_sum = mid_rank[inverse[infeasible]].sum()
    return float((rank_sum - n_inf * (n_inf + 1) / 2.0) / (n_inf * n_feas))


def best_threshold(p_feasible: np.ndarray, infeasible: np.ndarray) -> dict[str, float] | None:
    """The δ maximising min(acc_feasible, acc_infeasible), with both accuracies there; None without both classes.

    Every distinct split of the sorted scores is tried; δ is the midpoint between the two scores it falls between.
    """
    p = np.asarray(p_feasible, dtype=np.float64)
    infeasible = np.asarray(infeasible, dtype=bool)
    n_inf, n_feas = int(infeasible.sum()), int((~infeasible).sum())
    if not n_inf or not n_feas:
        return None
    values, inverse = np.unique(p, return_inverse=True)
    inf_at = np.bincount(inverse[infeasible], minlength=len(values))
    feas_at = np.bincount(inverse[~infeasible], minlength=len(values))
    # split j puts values[:j] below δ (called infeasible) and values[j:] at or above it, j = 0..len(values)
    acc_inf = np.concatenate([[0], np.cumsum(inf_at)]) / n_inf
    acc_feas = 1.0 - np.concatenate([[0], np.cumsum(feas_at)]) / n_feas
    j = int(np.argmax(np.minimum(acc_inf, acc_feas)))
    edges = np.concatenate([[values[0] - 1e-6], (values[:-1] + values[1:]) / 2.0, [values[-1] + 1e-6]])
    return {"delta": float(edges[j]), "acc_feasible": float(acc_feas[j]), "acc_infeasible": float(acc_inf[j])}


def table_metrics(
    records: Sequence[GraphRecord], probs: Sequence[np.ndarray], delta: float = 0.5, is_minimal: IsMinimal | None = None
) -> dict[str, Any]:
    """Tables I and II for predictions `probs` (p(feasible) per variable, per record)."""
    y = np.concatenate([r.labels for r in records]) if records else np.zeros(0)
    p = np.concatenate(probs) if records else np.zeros(0)
    feas, infeas = y > 0.5, y <= 0.5
    total = found = found_components = minimal = predicted = unlabelled = 0
    for rec, pr in zip(records, probs):
        conflicts = [frozenset(c) for c in rec.conflicts]
        total += len(conflicts)
        for comp in map(frozenset, predicted_subgraphs(rec, pr, delta)):
            predicted += 1
            inside = [c for c in conflicts if c <= comp]
            if inside:
                found += len(inside)
                found_components += 1
                minimal += comp in conflicts
            elif is_minimal is not None and is_minimal(rec, sorted(comp)):
                unlabelled += 1
    found_components += unlabelled
    minimal += unlabelled
    return {
        "acc_feasible": float(np.mean(p[feas] >= delta)) if feas.any() else None,
        "acc_infeasible": float(np.mean(p[infeas] < delta)) if infeas.any() else None,
        "found_ratio": _ratio(found, total),
        "minimal_ratio": _ratio(minimal, found_components),
        "auc": ranking_auc(p, infeas),
        "best_threshold": best_threshold(p, infeas),
        "counts": {
            "records": len(records),
            "variables": int(y.size),
            "infeasible_variables": int(infeas.sum()),
            "conflicts": total,
            "found": found,
            "predicted_subgraphs": predicted,
            "found_subgraphs": found_components,
            "minimal_subgraphs": minimal,
            "unlabelled_minimal": unlabelled if is_minimal is not None else None,
        },
    }


def evaluate(
    model: nn.Module,
    records: Sequence[GraphRecord],
    delta: float = 0.5,
    is_minimal: IsMinimal | None = None,
    rounds: int | None = None,
) -> dict[str, Any]:
    """`table_metrics` of `model`'s predictions on `records`."""
    return table_metrics(records, predict(model, records, rounds=rounds), delta, is_minimal)


def oracle_is_minimal() -> IsMinimal:
    """An `is_minimal` that rebuilds each record's NLP from meta["builder"] (the `gtsam_fnlp.io` registry)
    and verifies the subgraph with fresh solves; the NLP of the last record asked about is kept."""
    from gtsam_fnlp.io import rebuild_record
    from gtsam_fnlp.verify import verify_conflict

    cache: dict[int, Any] = {}

    def check(record: GraphRecord, variables: Sequence[int]) -> bool:
        if id(record) not in cache:
            cache.clear()
            cache[id(record)] = rebuild_record(record)
        nlp = cache[id(record)]
        return verify_conflict(nlp, [nlp.keys[i] for i in variables]).ok

    return check
