"""`find_conflicts(nlp, method="gnn")`: the paper's Alg. 1 with a trained model's scores.

The model (the shipped GNN by default) scores every variable; the core's score-guided
extractor thresholds the scores at δ = 0.5 · 1.2^k, solves the connected components of the
candidates and reduces the first infeasible one — so the result is a verified minimal
conflict however wrong the model is. `reduce` is "deletion" (GNN+g1, the default),
"quickxplain" (GNN+g2) or a domain's reducer such as "expert" (GNN+e). By default
each candidate is first narrowed by searching δ within it, before any solve of the whole candidate
(`gtsam_fnlp.extract.guided.narrowed`); `narrow=False` is the paper's Alg. 1 as printed.
"""

from __future__ import annotations

import functools
import time
from pathlib import Path
from typing import Any

from torch import nn

from gnn.errors import ModelMismatchError
from gnn.predict import load_model, scores
from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.errors import FnlpError, MethodNotApplicableError
from gtsam_fnlp.extract.guided import guided_conflicts
from gtsam_fnlp.nlp import FactoredNLP
from gtsam_fnlp.oracle import FeasibilityOracle
from gtsam_fnlp.registry import reducer

SHIPPED_MODEL = Path(__file__).parent / "models" / "gnn_train.pt"


@functools.lru_cache(maxsize=4)
def _cached_model(path: str) -> nn.Module:
    return load_model(path)


def resolve_model(model: nn.Module | str | Path | None) -> nn.Module:
    """A model object, loaded from a path (cached), or the shipped one."""
    if isinstance(model, nn.Module):
        return model
    path = Path(model) if model is not None else SHIPPED_MODEL
    if not path.exists():
        raise FnlpError(f"no GNN model at {path}; train one with `fnlp train` or pass model=")
    return _cached_model(str(path.resolve()))


def prepare_model(model: nn.Module | str | Path | None, nlp: FactoredNLP) -> tuple[nn.Module, float]:
    """The model, loaded and run once on `nlp`, and the seconds that took: what Alg. 1 pays once per process.

    A first call imports torch, reads the checkpoint and warms torch's kernels (about 1.4 s here, against
    tens of ms for a later call); a benchmark that times each extraction calls this first, so that no
    method's time holds that one-off cost, and reports it apart.
    """
    start = time.perf_counter()
    m = resolve_model(model)
    scores(m, nlp)
    return m, time.perf_counter() - start


def even_odds_delta(model: nn.Module) -> float:
    """The score at which a model trained with class weights (w_inf, w_feas) gives a variable even odds.

    Weighted BCE makes the score's odds the posterior odds times w_feas / w_inf, so 0.5 is the
    even-odds point only of an unweighted model; with the balanced weights of `fnlp train`
    (infeasible variables are rare) it is w_feas / (w_inf + w_feas), about 0.04 for the shipped model.
    """
    w_inf, w_feas = getattr(model, "class_weights", (1.0, 1.0))
    return w_feas / (w_inf + w_feas)


def gnn_method(
    nlp: FactoredNLP,
    oracle: FeasibilityOracle,
    max_conflicts: int,
    model: nn.Module | str | Path | None = None,
    reduce: str = "deletion",
    rounds: int | None = None,
    calibrated: bool = False,
    by_score: bool | None = None,
    smaller_tries: int = 3,
    check_narrowed: bool = False,
    **options: Any,
) -> list[tuple[frozenset[int], ConflictStats]]:
    """Alg. 1: model scores → thresholded candidates → Solve → Reduce.

    The paper starts δ at 0.5; `calibrated` starts it at the model's even-odds score instead
    (`even_odds_delta`), so the first candidates hold only the variables more likely infeasible than
    not: small sets, whose feasible answers are cheap, grown by δ_r until one is infeasible.
    `by_score` hands each candidate to the reducer ordered by score: the deletion filter drops the
    likely feasible variables first, QuickXplain and the Expert keep the likely infeasible ones.
    By default it is on for the deletion filter only, where it measured faster on every held-out
    set; with the Expert it was faster but missed one NLP more.
    `smaller_tries` and `check_narrowed` are `guided_conflicts`'; here they default to trading a large
    conflict for a smaller one (3 tries) and to the full check on the conflict, not on the narrowed set,
    which keeps Alg. 1 within about 1.1x the Oracle's seconds on every held-out set (docs/results.md, Table III).
    """
    m = resolve_model(model)
    if calibrated:
        if "delta" in options:
            raise TypeError("calibrated=True sets delta; pass one or the other")
        options["delta"] = even_odds_delta(m)
    if "order" in options:
        if by_score:
            raise TypeError("by_score=True sets order; pass one or the other")
    elif by_score or (by_score is None and reduce == "deletion"):
        options["order"] = "score_reversed" if reduce == "deletion" else "score"
    try:
        p = scores(m, nlp, rounds=rounds)
    except ModelMismatchError as err:
        raise MethodNotApplicableError(f"method 'gnn' does not apply to this NLP: its model reads the features and "
                                       f"constraint kinds of the NLPs it was trained on ({err})") from err
    by_key = dict(zip(nlp.keys, (float(v) for v in p)))
    return guided_conflicts(nlp, oracle, by_key, reducer(reduce, nlp), max_conflicts, smaller_tries=smaller_tries,
                            check_narrowed=check_narrowed, **options)
