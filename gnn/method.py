"""`find_conflicts(nlp, method="gnn")`: the paper's Alg. 1 with a trained model's scores.

The model (the shipped GNN by default) scores every variable; the core's score-guided
extractor thresholds the scores at δ = 0.5 · 1.2^k, solves the connected components of the
candidates and reduces the first infeasible one — so the result is a verified minimal
conflict however wrong the model is. Three names run it (`gnn.presets.PRESETS`): "gnn" with
`gnn_method`'s defaults, and the paper's "gnn-g1" and "gnn-e" (Alg. 1 as printed, with the
deletion filter and with the Expert). Each takes `gnn_method`'s options, as keyword arguments of
`find_conflicts` or on a command line as ``gnn[reduce=expert,narrow=false]``.
"""

from __future__ import annotations

import functools
import inspect
import time
from pathlib import Path
from typing import Any

from torch import nn

from gnn.errors import ModelMismatchError
from gnn.predict import load_model, scores
from gnn.presets import PRESETS
from gtsam_fnlp.conflicts import ConflictStats
from gtsam_fnlp.errors import FnlpError, MethodNotApplicableError
from gtsam_fnlp.extract import quickxplain
from gtsam_fnlp.extract.guided import (
    DELTA_RATE,
    DELTA_START,
    LAST_RESORT_STRICT,
    SEARCH_SHARE,
    guided_conflicts,
)
from gtsam_fnlp.extract.sized import LARGE_CANDIDATE, by_size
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
    narrow: bool = True,
    smaller_tries: int = 3,
    check_narrowed: bool = False,
    search_share: float | None = SEARCH_SHARE,
    calibrated: bool = False,
    delta: float | None = None,
    delta_rate: float = DELTA_RATE,
    by_score: bool | None = None,
    order: str | None = None,
    candidates_by: str = "score",
    last_resort_strict: int = LAST_RESORT_STRICT,
    rounds: int | None = None,
    large_candidate: int | None = LARGE_CANDIDATE,
) -> list[tuple[frozenset[int], ConflictStats]]:
    """Alg. 1: model scores → thresholded candidates → Solve → Reduce; its options and their defaults.

    - `model`: a module or checkpoint path; None: the shipped model.
    - `reduce`: "deletion" (the deletion filter), "quickxplain" or a domain's reducer such as "expert".
    - `narrow`: each candidate is first narrowed by searching δ within it, and reduced whole only if that part
      is feasible or unsettled (`gtsam_fnlp.extract.guided.narrowed`); False is Alg. 1 as printed.
    - `smaller_tries`: a large conflict is traded for a smaller one among δ's candidates, up to this many
      tries, before it is checked (`guided_conflicts`' `preferring_smaller`); 0: none sought.
    - `check_narrowed`: True gives the narrowed set itself the full check, False gives it to its conflict.
    - `calibrated`: δ starts at the model's even-odds score (`even_odds_delta`), not the paper's 0.5, so the
      first candidates hold only the variables more likely infeasible than not; excludes `delta`.
    - `delta`, `delta_rate`: δ's start (None: 0.5) and growth per round.
    - `by_score`: each candidate reaches the reducer ordered by score (the deletion filter drops the likely
      feasible variables first, QuickXplain and the Expert keep the likely infeasible ones); None: on for the
      deletion filter only, where it measured faster on every held-out set. `order` sets the order itself
      ("graph", "score", "score_reversed") and excludes `by_score=True`.
    - `candidates_by`: which candidate of one δ is solved first, "score" (lowest mean) or "size" (fewest).
    - `last_resort_strict`: strict reductions of an unsettled whole graph before the search gives up.
    - `rounds`: message-passing rounds of the model (None: its own).
    - `large_candidate`: with the deletion filter, a candidate of more than this many variables is reduced by
      QuickXplain (`gtsam_fnlp.extract.sized`): the filter's solves grow with the candidate, QuickXplain's with
      the conflict; None: the deletion filter on every candidate, as in the paper's Alg. 1.
    - `search_share`: a set to reduce holding more than this share of the NLP's variables is first given to the
      domain's search, which settles a plan LM alone calls infeasible (`guided_conflicts`); None: never.

    The defaults keep Alg. 1 within about 1.1x the Oracle's seconds on every held-out set (docs/results.md).
    """
    m = resolve_model(model)
    options: dict[str, Any] = {}
    if calibrated:
        if delta is not None:
            raise TypeError("calibrated=True sets delta; pass one or the other")
        delta = even_odds_delta(m)
    if order is not None:
        if by_score:
            raise TypeError("by_score=True sets order; pass one or the other")
        options["order"] = order
    elif by_score or (by_score is None and reduce == "deletion"):
        options["order"] = "score_reversed" if reduce == "deletion" else "score"
    try:
        p = scores(m, nlp, rounds=rounds)
    except ModelMismatchError as err:
        raise MethodNotApplicableError(
            f"method 'gnn' does not apply to this NLP: its model reads the features and "
            f"constraint kinds of the NLPs it was trained on ({err})"
        ) from err
    by_key = dict(zip(nlp.keys, (float(v) for v in p)))
    reduce_by = reducer(reduce, nlp)
    if reduce == "deletion" and large_candidate is not None:
        reduce_by = by_size(reduce_by, quickxplain, large_candidate)
    return guided_conflicts(
        nlp,
        oracle,
        by_key,
        reduce_by,
        max_conflicts,
        delta=DELTA_START if delta is None else delta,
        delta_rate=delta_rate,
        narrow=narrow,
        last_resort_strict=last_resort_strict,
        candidates_by=candidates_by,
        smaller_tries=smaller_tries,
        check_narrowed=check_narrowed,
        search_share=search_share,
        **options,
    )


def gnn_options(name: str = "gnn", **options: Any) -> dict[str, Any]:
    """Every option the GNN method `name` runs with given `options`: gnn_method's defaults, the preset's, then theirs."""
    params = list(inspect.signature(gnn_method).parameters.values())[3:]
    return {**{q.name: q.default for q in params}, **PRESETS[name], **options}


# `find_conflicts(nlp, method="gnn-g1")` and `"gnn-e"` (entry points of gtsam_fnlp.methods): gnn_method
# with the preset's options, which a caller's own options override
gnn_g1_method = functools.partial(gnn_method, **PRESETS["gnn-g1"])
gnn_e_method = functools.partial(gnn_method, **PRESETS["gnn-e"])
