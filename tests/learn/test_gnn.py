"""The GNN, its baselines, training, checkpoints and Tables I–II, on tiny labelled sets."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from gnn.batch import Vocabulary, collate
from gnn.checkpoint import build_model, load_checkpoint, save_checkpoint
from gnn.cli import add_parser
from gnn.errors import ModelMismatchError
from gnn.evaluate import components, evaluate, oracle_is_minimal, predicted_subgraphs, table_metrics
from gnn.model import GNN, GNNConfig
from gnn.predict import predict, scores
from gnn.train import train
from gtsam_fnlp import find_conflicts
from gtsam_fnlp.errors import FileFormatError, FnlpError
from gtsam_fnlp.records import GraphRecord
from manip_factors.actions import Action
from manip_factors.builder import build_nlp
from manip_factors.features import FEATURE_DIM, pose7
from manip_factors.scene import Scene
from tests.manip.test_manip_builder import FEASIBLE_PLANS, two_arm_scene

torch.set_num_threads(1)

SMALL_GNN = {"hidden": 16, "message": 16, "width": 32, "rounds": 3}
SMALL_MLP = {"width": 32, "layers": 2, "seq_hidden": 16}
INFEASIBLE_PLANS = {
    "far_place": [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")],
    "far_place_r2": [Action("pick", "r2", "b2"), Action("place", "r2", "b2", support="t3")],
    "handover_far": [
        Action("pick", "r1", "b1"),
        Action("handover", "r2", "b1", giver="r1"),
        Action("place", "r2", "b1", support="t3"),
    ],
}


def manip_record(scene: Scene, actions: list[Action], name: str) -> GraphRecord:
    """Build, label with the Expert, and fill meta as the dataset writer does."""
    nlp = build_nlp(scene, actions)
    conflicts = find_conflicts(nlp, method="expert", max_conflicts=2)
    spec = nlp.meta["builder"]["spec"]
    entities = [nlp.variables[k].meta["entity"] for k in nlp.keys]
    robots = {r.name: r for r in scene.robots}
    params = {e: pose7(robots[e].pose3 if e in robots else scene.start_pose(e)).tolist() for e in set(entities)}
    meta = {
        "name": name,
        "steps": [nlp.variables[k].meta["step"] for k in nlp.keys],
        "entities": entities,
        "entity_params": [params[e] for e in entities],
        "actions": spec["actions"],
        "scene": spec["scene"],
        "builder": nlp.meta["builder"],
    }
    return GraphRecord.from_nlp(nlp, [c.variables for c in conflicts], meta=meta)


@pytest.fixture(scope="module")
def records() -> list[GraphRecord]:
    """Four feasible and three infeasible two-arm plans (about 10 s of solves)."""
    scene = two_arm_scene()
    return [manip_record(scene, plan, name) for name, plan in {**FEASIBLE_PLANS, **INFEASIBLE_PLANS}.items()]


def chain_record(kinds: list[tuple[str, tuple[int, ...]]], n: int, width: int = 4, conflicts=()) -> GraphRecord:
    """A hand-made record: `n` variables with random features and the given constraints."""
    rng = np.random.default_rng(n)
    return GraphRecord(
        variable_kinds=["v"] * n,
        features=rng.normal(size=(n, width)).astype(np.float32),
        constraint_kinds=[k for k, _ in kinds],
        constraint_vars=[vs for _, vs in kinds],
        conflicts=[list(c) for c in conflicts],
    )


def permuted(rec: GraphRecord, rng: np.random.Generator) -> tuple[GraphRecord, np.ndarray]:
    """The same NLP with variables and constraints listed in another order; new index of old i is perm[i]."""
    perm = rng.permutation(rec.num_variables)
    inverse = np.argsort(perm)
    order = rng.permutation(len(rec.constraint_kinds))
    out = GraphRecord(
        variable_kinds=[rec.variable_kinds[i] for i in inverse],
        features=rec.features[inverse],
        constraint_kinds=[rec.constraint_kinds[a] for a in order],
        constraint_vars=[tuple(int(perm[v]) for v in rec.constraint_vars[a]) for a in order],
        conflicts=[sorted(int(perm[v]) for v in c) for c in rec.conflicts],
        feasible=rec.feasible,
    )
    return out, perm


def test_batch_holds_ordered_non_unary_constraints() -> None:
    a = chain_record([("U", (0,)), ("P", (0, 1)), ("P", (2, 1)), ("T", (0, 1, 2))], 3)
    b = chain_record([("P", (1, 0))], 2)
    vocab = Vocabulary.from_records([a, b])
    assert vocab.edge_types == (("P", 2), ("T", 3)) and vocab.feature_dim == 4
    batch = collate([a, b], vocab)
    assert batch.edges[0].tolist() == [[0, 1], [2, 1], [4, 3]]  # b's variables start at row 3
    assert batch.edges[1].tolist() == [[0, 1, 2]]
    assert batch.graph.tolist() == [0, 0, 0, 1, 1] and batch.x.shape == (5, 4)


def test_max_aggregation_matches_a_loop_and_leaves_lonely_variables_at_zero() -> None:
    rec = chain_record([("P", (0, 1)), ("P", (2, 1)), ("T", (0, 1, 2)), ("U", (3,))], 4)
    torch.manual_seed(0)
    model = GNN(Vocabulary.from_records([rec]), GNNConfig(**SMALL_GNN))
    batch = model.collate([rec])
    z = torch.randn(4, SMALL_GNN["hidden"])
    got = model.aggregate(z, batch.edges)
    incoming: dict[int, list[torch.Tensor]] = {}
    for net, index in zip(model.messages, batch.edges):
        for vs in index.tolist():
            out = net(torch.cat([z[v] for v in vs])).reshape(len(vs), -1)
            for j, v in enumerate(vs):
                incoming.setdefault(v, []).append(out[j])
    for v in range(3):
        torch.testing.assert_close(got[v], torch.stack(incoming[v]).max(0).values)
    assert torch.all(got[3] == 0)  # only a unary constraint: no message


def _logits(model: torch.nn.Module, rec: GraphRecord) -> np.ndarray:
    with torch.no_grad():
        return model(model.collate([rec])).numpy()


def test_gnn_is_invariant_to_the_order_of_variables_and_constraints(records) -> None:
    rng = np.random.default_rng(7)
    torch.manual_seed(0)
    model = GNN(Vocabulary.from_records(records), GNNConfig(**SMALL_GNN)).eval()
    for rec in records[-2:]:
        other, perm = permuted(rec, rng)
        base = _logits(model, rec)
        assert np.ptp(base) > 1e-2  # the outputs differ between variables: the check is not vacuous
        np.testing.assert_allclose(_logits(model, other)[perm], base, atol=1e-5)
        np.testing.assert_allclose(scores(model, other)[perm], scores(model, rec), atol=1e-5)
    # the order *within* a constraint is the constraint's own: reversing it changes the messages
    rec = records[-1]
    flipped = GraphRecord(
        rec.variable_kinds, rec.features, rec.constraint_kinds, [tuple(reversed(vs)) for vs in rec.constraint_vars]
    )
    assert np.abs(_logits(model, flipped) - _logits(model, rec)).max() > 1e-4
    # and within a batch, whatever the records' order
    both = predict(model, [records[0], records[-1]])
    swapped = predict(model, [records[-1], records[0]])
    np.testing.assert_allclose(both[0], swapped[1], atol=1e-5)


def test_scoring_one_nlp_runs_on_the_threads_asked_and_restores_torchs_setting(records, monkeypatch) -> None:
    import gnn.predict

    torch.manual_seed(0)
    model = GNN(Vocabulary.from_records(records), GNNConfig(**SMALL_GNN)).eval()
    seen: list[int] = []

    def recording(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return predict(*args, **kwargs)

    monkeypatch.setattr(gnn.predict, "predict", recording)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        one, default = scores(model, records[-1]), scores(model, records[-1], threads=None)
        assert seen == [1, 2] and torch.get_num_threads() == 2
        np.testing.assert_allclose(one, default, atol=1e-6)
    finally:
        torch.set_num_threads(before)


def test_oracle_confirms_a_labelled_conflict_is_minimal(records) -> None:
    rec = records[-3]
    check = oracle_is_minimal()
    assert check(rec, rec.conflicts[0])
    assert table_metrics([rec], [rec.labels], is_minimal=check)["minimal_ratio"] == 1.0  # the labels predict it


def test_gnn_loss_falls_and_more_rounds_run_at_inference(records, tmp_path: Path) -> None:
    result = train(
        records, "gnn", epochs=40, seed=0, config=SMALL_GNN, val_fraction=0.0, patience=40, out=tmp_path / "gnn.pt"
    )
    losses = [h["train_loss"] for h in result.history]
    assert losses[-1] < 0.5 * losses[0]
    assert (tmp_path / "gnn.png").stat().st_size > 0
    metrics = evaluate(result.model, records)
    assert metrics["acc_infeasible"] >= 0.9 and metrics["acc_feasible"] >= 0.9  # it fits its training set
    more = predict(result.model, records, rounds=SMALL_GNN["rounds"] + 4)
    assert all(p.shape == (r.num_variables,) and np.all((p >= 0) & (p <= 1)) for p, r in zip(more, records))
    assert not np.allclose(np.concatenate(more), np.concatenate(predict(result.model, records)))


@pytest.mark.parametrize("arch", ["mlp", "mlp_seq"])
def test_baselines_train_on_the_same_records(records, arch: str) -> None:
    result = train(records, arch, epochs=60, seed=0, config=SMALL_MLP, val_fraction=0.0, patience=60)
    losses = [h["train_loss"] for h in result.history]
    assert losses[-1] < 0.7 * losses[0]
    assert result.model.config.verbs == ["handover", "pick", "place"]
    assert len(predict(result.model, records)) == len(records)


def test_training_is_deterministic_from_the_seed(records) -> None:
    a = train(records, "gnn", epochs=2, seed=3, config=SMALL_GNN, val_fraction=0.3)
    b = train(records, "gnn", epochs=2, seed=3, config=SMALL_GNN, val_fraction=0.3)
    assert a.metrics["val_records"] == 2 and a.history == b.history
    for (k, x), (_, y) in zip(a.model.state_dict().items(), b.model.state_dict().items()):
        assert torch.equal(x, y), k


def test_selection_by_accuracy_keeps_the_epoch_of_the_best_mean_accuracy(records) -> None:
    result = train(records, "gnn", epochs=6, seed=3, config=SMALL_GNN, val_fraction=0.3, select="accuracy", patience=6)
    means = [(h["val_acc_feasible"] + h["val_acc_infeasible"]) / 2 for h in result.history]
    assert result.metrics["select"] == "accuracy"
    assert result.metrics["best_epoch"] == 1 + means.index(max(means))  # the first of the best, ties kept
    with pytest.raises(ValueError, match="unknown selection 'f1'"):
        train(records, "gnn", epochs=1, config=SMALL_GNN, select="f1")


def test_class_balance_tempers_the_loss_weights() -> None:
    from gnn.model import class_weights

    y = torch.tensor([0.0] + [1.0] * 9)  # one infeasible variable in ten
    assert class_weights(y) == pytest.approx((5.0, 10 / 18))
    assert class_weights(y, 0.5) == pytest.approx((5.0**0.5, (10 / 18) ** 0.5))
    assert class_weights(y, 0.0) == (1.0, 1.0)
    with pytest.raises(ValueError, match="class balance must lie in"):
        class_weights(y, 1.5)


@pytest.mark.parametrize("arch", ["gnn", "mlp_seq"])
def test_checkpoint_round_trip(records, tmp_path: Path, arch: str) -> None:
    config = SMALL_GNN if arch == "gnn" else SMALL_MLP
    result = train(records, arch, epochs=2, seed=0, config=config, val_fraction=0.3, out=tmp_path / "m.pt")
    model, doc = load_checkpoint(tmp_path / "m.pt")
    assert doc["arch"] == arch and doc["feature_dim"] == records[0].features.shape[1]
    assert Vocabulary.from_dict(doc["vocabulary"]) == result.model.vocab
    assert doc["metrics"]["best_epoch"] == result.metrics["best_epoch"]
    assert model.class_weights == result.model.class_weights == tuple(result.metrics["class_weights"])
    for p, q in zip(predict(model, records), predict(result.model, records)):
        np.testing.assert_array_equal(p, q)


def test_dropout_and_weight_decay_train_and_round_trip(records, tmp_path: Path) -> None:
    config = {**SMALL_GNN, "dropout": 0.3}
    result = train(
        records, "gnn", epochs=3, seed=0, config=config, val_fraction=0.3, weight_decay=0.05, out=tmp_path / "m.pt"
    )
    assert result.metrics["weight_decay"] == 0.05
    assert any(isinstance(m, torch.nn.Dropout) for m in result.model.modules())
    model, doc = load_checkpoint(tmp_path / "m.pt")
    assert doc["config"]["dropout"] == 0.3
    first = predict(model, records)
    for p, q, r in zip(first, predict(model, records), predict(result.model, records)):  # eval mode: no dropout
        np.testing.assert_array_equal(p, q)
        np.testing.assert_array_equal(p, r)
    plain = train(records, "gnn", epochs=3, seed=0, config=config, val_fraction=0.3)
    assert plain.history != result.history  # the decay changed the weights


def test_mismatched_data_and_bad_files_are_clear_errors(records, tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = build_model("gnn", Vocabulary.from_records(records), SMALL_GNN)
    save_checkpoint(tmp_path / "m.pt", model)
    model, _ = load_checkpoint(tmp_path / "m.pt")
    rec = records[0]
    alien = GraphRecord(
        rec.variable_kinds,
        rec.features,
        rec.constraint_kinds + ["Teleport"],
        rec.constraint_vars + [(0, 1)],
        meta={"name": "alien"},
    )
    with pytest.raises(ModelMismatchError, match=r"alien.*'Teleport' of arity 2"):
        scores(model, alien)
    wide = GraphRecord(
        rec.variable_kinds, np.pad(rec.features, ((0, 0), (0, 2))), rec.constraint_kinds, rec.constraint_vars
    )
    with pytest.raises(
        ModelMismatchError, match=rf"feature width {FEATURE_DIM + 2}; the model reads width {FEATURE_DIM}"
    ):
        scores(model, wide)
    assert issubclass(ModelMismatchError, FileFormatError) and issubclass(ModelMismatchError, FnlpError)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ModelMismatchError, match="not a model checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": "something/else"}, tmp_path / "other.pt")
    with pytest.raises(ModelMismatchError, match="not a gtsam-fnlp-model/1 checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    bare = GraphRecord(rec.variable_kinds, rec.features, rec.constraint_kinds, rec.constraint_vars, rec.conflicts)
    with pytest.raises(ModelMismatchError, match=r"lacks meta \['steps'"):
        train([bare], "mlp", epochs=1)


def test_ranking_auc_counts_pairs_with_ties_as_half() -> None:
    from gnn.evaluate import ranking_auc

    rng = np.random.default_rng(0)
    p = rng.choice([0.1, 0.3, 0.5, 0.7, 0.9], size=60)  # many ties
    infeasible = rng.random(60) < 0.3
    pairs = [(a, b) for a in p[infeasible] for b in p[~infeasible]]
    brute = np.mean([1.0 if a < b else 0.5 if a == b else 0.0 for a, b in pairs])
    assert ranking_auc(p, infeasible) == pytest.approx(brute)
    assert ranking_auc(np.array([0.1, 0.9]), np.array([True, False])) == 1.0
    assert ranking_auc(np.array([0.9, 0.1]), np.array([True, False])) == 0.0
    assert ranking_auc(np.array([0.4, 0.6]), np.array([False, False])) is None


def test_best_threshold_is_the_best_balanced_split_of_a_brute_force_sweep() -> None:
    from gnn.evaluate import best_threshold

    rng = np.random.default_rng(1)
    p = np.round(rng.random(80), 1)  # ties
    infeasible = rng.random(80) < 1 / (1 + np.exp(8 * (p - 0.4)))  # low scores mostly infeasible
    best = best_threshold(p, infeasible)
    sweep = [min(np.mean(p[~infeasible] >= d), np.mean(p[infeasible] < d)) for d in np.linspace(-0.05, 1.05, 221)]
    assert min(best["acc_feasible"], best["acc_infeasible"]) == pytest.approx(max(sweep))
    d = best["delta"]  # the reported δ reproduces the reported accuracies
    assert best["acc_feasible"] == pytest.approx(np.mean(p[~infeasible] >= d))
    assert best["acc_infeasible"] == pytest.approx(np.mean(p[infeasible] < d))
    assert best_threshold(np.array([0.2, 0.8]), np.array([True, False]))["acc_feasible"] == 1.0
    assert best_threshold(np.array([0.4, 0.6]), np.array([False, False])) is None


def test_components_and_table_ii_counts() -> None:
    # 0-1-2 a chain, 3 alone (unary only), 4-5 a pair; labelled conflicts {0,1} and {4,5}
    rec = chain_record([("P", (0, 1)), ("P", (1, 2)), ("U", (3,)), ("P", (4, 5))], 6, conflicts=[(0, 1), (4, 5)])
    assert components(rec, [0, 2, 3]) == [[0], [2], [3]]  # 0 and 2 only meet through 1
    probs = np.array([0.1, 0.2, 0.3, 0.9, 0.4, 0.45])
    assert predicted_subgraphs(rec, probs) == [[0, 1, 2], [4, 5]]
    m = table_metrics([rec], [probs])
    assert m["found_ratio"] == 1.0 and m["minimal_ratio"] == 0.5  # {0,1,2} ⊋ {0,1}: found, not minimal
    assert m["acc_infeasible"] == 1.0 and m["acc_feasible"] == 0.5
    probs[4] = 0.8  # {5} alone: holds no conflict
    m = table_metrics([rec], [probs], is_minimal=lambda r, vs: vs == [5])
    assert m["found_ratio"] == 0.5 and m["counts"]["unlabelled_minimal"] == 1 and m["minimal_ratio"] == 0.5


def _cli(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="fnlp")
    add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def test_train_and_evaluate_commands_print_one_json_document(records, tmp_path: Path, capsys) -> None:
    from gnn.dataset import DatasetWriter
    from manip_factors.datagen import SCHEMA

    d = str(tmp_path / "d")  # a real dataset folder holding the fixture's records
    DatasetWriter(d, {"test": "gnn cli"}, len(records), len(records), SCHEMA).write(0, list(records))
    models = []
    for arch in ("gnn", "mlp"):
        out = tmp_path / f"{arch}.pt"
        args = _cli(["train", "--data", d, "--out", str(out), "--arch", arch, "--epochs", "2", "--json"])
        assert args.func(args) == 0
        assert json.loads(capsys.readouterr().out)["arch"] == arch and out.with_suffix(".png").exists()
        models += ["--model", str(out)]
    args = _cli(["evaluate", "--data", d, *models, "--json"])
    assert args.func(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"gnn", "mlp"}
    for row in doc.values():
        assert {"acc_feasible", "acc_infeasible", "found_ratio", "minimal_ratio"} <= set(row)
        assert all(row[k] is None or 0.0 <= row[k] <= 1.0 for k in ("acc_feasible", "acc_infeasible", "found_ratio"))
    gnn = models[1]  # the same model twice: the second row's key is `gnn:PATH`, longer than the first column
    args = _cli(["evaluate", "--data", d, "--model", gnn, "--model", gnn])
    assert args.func(args) == 0
    lines = capsys.readouterr().out.splitlines()[-3:]
    assert lines[2].startswith(f"gnn:{gnn} ") and len({len(line) for line in lines}) == 1  # the columns line up


def test_train_config_sets_the_model_size_and_refuses_unknown_keys(records, tmp_path: Path, capsys) -> None:
    from gnn.cli import parse_config
    from gnn.dataset import DatasetWriter
    from gnn.predict import load_model
    from manip_factors.datagen import SCHEMA

    assert parse_config(["rounds=6", "residual=false", "name=x"]) == {"rounds": 6, "residual": False, "name": "x"}
    with pytest.raises(FnlpError, match="KEY=VALUE"):
        parse_config(["rounds"])
    d = str(tmp_path / "d")
    DatasetWriter(d, {"test": "gnn config"}, len(records), len(records), SCHEMA).write(0, list(records))
    out = tmp_path / "k3.pt"
    args = _cli(
        ["train", "--data", d, "--out", str(out), "--epochs", "1", "--config", "rounds=3", "--config", "hidden=16"]
    )
    assert args.func(args) == 0
    model = load_model(out)
    assert model.config.rounds == 3 and model.config.hidden == 16
    args = _cli(["train", "--data", d, "--out", str(tmp_path / "bad.pt"), "--epochs", "1", "--config", "layers=3"])
    with pytest.raises(ModelMismatchError, match="bad gnn config"):
        args.func(args)
    assert not (tmp_path / "bad.pt").exists()
    args = _cli(["train", "--data", d, "--out", str(tmp_path / "bad.pt"), "--epochs", "1", "--class-balance", "2"])
    with pytest.raises(FnlpError, match=r"--class-balance must lie in \[0, 1\]"):
        args.func(args)
    assert not (tmp_path / "bad.pt").exists()
