"""Alg. 1 with a GNN: minimal conflicts on infeasible NLPs even with random weights; feasible stays feasible."""

from __future__ import annotations

import torch

from gnn.batch import Vocabulary
from gnn.checkpoint import build_model
from gtsam_fnlp import find_conflicts, verify_conflict
from gtsam_fnlp.records import GraphRecord
from manip_factors.actions import Action
from manip_factors.builder import build_nlp
from tests.manip.test_manip_builder import FEASIBLE_PLANS, two_arm_scene


def random_gnn(nlps) -> torch.nn.Module:
    torch.manual_seed(0)
    vocab = Vocabulary.from_records([GraphRecord.from_nlp(n) for n in nlps])
    return build_model("gnn", vocab).eval()


def test_gnn_methods_give_minimal_conflicts_with_a_random_model() -> None:
    infeasible = build_nlp(two_arm_scene(), [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")])
    feasible = build_nlp(two_arm_scene(), FEASIBLE_PLANS["stack"])
    model = random_gnn([infeasible, feasible])
    # the defaults (narrowed, smaller conflicts first, the full check on the conflict), narrowed alone,
    # and the paper's Alg. 1 as printed
    for options in ({}, {"smaller_tries": 0, "check_narrowed": True}, {"narrow": False}):
        for reduce in ("deletion", "quickxplain", "expert"):
            for by_score in (False, True):
                found = find_conflicts(
                    infeasible, method="gnn", model=model, reduce=reduce, by_score=by_score, **options
                )
                assert len(found) == 1 and verify_conflict(infeasible, found[0].variables).ok, (
                    reduce,
                    by_score,
                    options,
                )
        assert find_conflicts(feasible, method="gnn", model=model, **options).feasible
        assert find_conflicts(feasible, method="gnn", model=model, by_score=True, **options).feasible


def test_the_calibrated_threshold_starts_at_the_even_odds_score() -> None:
    import pytest

    from gnn.method import even_odds_delta

    infeasible = build_nlp(two_arm_scene(), [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")])
    model = random_gnn([infeasible])
    assert even_odds_delta(model) == 0.5  # untrained, unweighted: the paper's start
    model.class_weights = (7.5, 0.5)  # as `fnlp train` weighs rare infeasible variables
    assert even_odds_delta(model) == pytest.approx(0.0625)
    for reduce in ("deletion", "expert"):
        found = find_conflicts(infeasible, method="gnn", model=model, reduce=reduce, calibrated=True)
        assert len(found) == 1 and verify_conflict(infeasible, found[0].variables).ok, reduce
    with pytest.raises(TypeError, match="calibrated"):
        find_conflicts(infeasible, method="gnn", model=model, calibrated=True, delta=0.3)


def test_a_plan_lm_calls_infeasible_is_answered_feasible_by_the_search_before_reducing_most_of_it() -> None:
    """+Actions 9900007 (132 variables): LM fails from the warm start, the shipped model finds no small infeasible part,
    and the set left to reduce holds most of the plan. The search settles it within 90 solves in all; reducing the
    set as it is took 328 solves for the same answer (bench/bench_search_share.py)."""
    from gtsam_fnlp.registry import default_oracle
    from manip_factors.generate import random_problem

    nlp = build_nlp(*random_problem("actions", 9900007))
    assert not nlp.solve().feasible
    oracle = default_oracle(nlp)
    result = find_conflicts(nlp, method="gnn", oracle=oracle)
    assert result.feasible
    witness = oracle.witness(nlp.keys)
    assert witness is not None
    assert nlp.config.criterion.judge(nlp, list(range(len(nlp.constraints))), witness).feasible
    assert oracle.solves < 150  # reduced as it is: 328
