"""Learning on pose graphs: synthetic graphs labelled by QuickXplain, a GNN trained on them, Alg. 1 on a larger graph."""

from __future__ import annotations

from gtsam_fnlp import find_conflicts, verify_conflict
from slam_demo.io import LOOP_CLOSURE
from slam_demo.learn import labelled_records, pose_graph_nlp, synthetic_pose_graph, train_result
from slam_demo.outliers import inject_outliers


def test_synthetic_graph_is_reproducible_and_consistent() -> None:
    a, b = synthetic_pose_graph(20, 5, seed=3), synthetic_pose_graph(20, 5, seed=3)
    assert len(a.keys) == 20 and len(a.loop_closures) == 5
    assert [e.measured.x() for e in a.edges] == [e.measured.x() for e in b.edges]
    assert all(abs(e.i - e.j) >= 2 for e in a.edges if e.kind == LOOP_CLOSURE)
    assert pose_graph_nlp(a).is_feasible()  # correct closures only: consistent


def test_trained_gnn_in_alg1_finds_a_verified_conflict_on_a_larger_graph() -> None:
    records = labelled_records(8, seed=1, poses=(12, 18), closures=(3, 6), outliers=(1, 2), max_conflicts=2)
    assert all(r.conflicts and r.feasible is False for r in records)
    assert all(r.features.shape[1] == 4 for r in records)
    result = train_result(records, seed=0, epochs=6, patience=6)
    losses = [h["train_loss"] for h in result.history]
    assert len(losses) == 6 and min(losses[1:]) < losses[0]
    big = synthetic_pose_graph(60, 15, seed=7)
    injection = inject_outliers(big, 3, seed=7, spread=1.0)
    nlp = pose_graph_nlp(injection.graph)
    assert len(nlp.keys) > max(r.num_variables for r in records)
    found = find_conflicts(nlp, method="gnn", model=result.model, reduce="quickxplain")
    assert len(found) == 1 and found.stats.solves > 0
    assert verify_conflict(nlp, found[0].variables, witnesses=found.oracle).ok
