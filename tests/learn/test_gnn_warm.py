"""Training from a trained GNN (`gnn.warm`, `fnlp train --init`): the start answers as the old model, then learns."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from gnn.batch import Vocabulary
from gnn.checkpoint import save_checkpoint, save_ensemble
from gnn.errors import ModelMismatchError
from gnn.predict import predict
from gnn.resume import weights_digest
from gnn.train import train
from gnn.warm import load_init, warm_start
from gtsam_fnlp.records import GraphRecord
from tests.learn.test_gnn import SMALL_GNN, chain_record

KINDS = [("A", (0, 1)), ("B", (1, 2, 3)), ("A", (3, 4)), ("A", (4, 5))]


def chain_set(n: int = 12) -> list[GraphRecord]:
    """Records of 6 variables with 4 random features; every other one holds a conflict {1, 2, 3}."""
    rng = np.random.default_rng(7)
    return [
        dataclasses.replace(
            chain_record(KINDS, 6, conflicts=[(1, 2, 3)] if i % 2 else ()),
            features=rng.normal(size=(6, 4)).astype(np.float32),
        )
        for i in range(n)
    ]


def widened(records: list[GraphRecord], columns: int, seed: int = 0) -> list[GraphRecord]:
    """The same records with `columns` random feature columns appended (a new z⁰ entry)."""
    rng = np.random.default_rng(seed)
    return [
        dataclasses.replace(
            r, features=np.hstack([r.features, rng.normal(size=(r.num_variables, columns)).astype(np.float32)])
        )
        for r in records
    ]


def with_label_column(records: list[GraphRecord]) -> list[GraphRecord]:
    """A new column that tells the conflict apart: variables 1-3 of conflicted records carry a 1."""
    return [
        dataclasses.replace(r, features=np.hstack([r.features, (1.0 - r.labels)[:, None].astype(np.float32)]))
        for r in records
    ]


@pytest.fixture(scope="module")
def trained() -> tuple[list[GraphRecord], torch.nn.Module]:
    records = chain_set()
    return records, train(records, "gnn", epochs=5, seed=0, config=SMALL_GNN, val_fraction=0.25).model


def test_the_start_answers_as_the_old_model_on_wider_data(trained) -> None:
    records, old = trained
    wide = widened(records, 2)
    model = warm_start(old, dataclasses.replace(old.vocab, feature_dim=6), wide)
    before = np.concatenate(predict(old, records))
    np.testing.assert_allclose(np.concatenate(predict(model, wide)), before, rtol=1e-5, atol=1e-6)
    assert model.config == old.config
    same = warm_start(old, old.vocab, records)  # no new column: the old model itself
    np.testing.assert_allclose(np.concatenate(predict(same, records)), before, rtol=1e-5, atol=1e-6)


def test_training_from_it_keeps_epoch_zero_unless_an_epoch_beats_it_and_learns_the_new_column(trained) -> None:
    records, old = trained
    wide = with_label_column(records)
    result = train(wide, "gnn", epochs=30, seed=1, val_fraction=0.25, patience=30, init=old)
    assert result.history[0]["epoch"] == 0 and result.metrics["init"] == weights_digest(old)
    losses = [h["val_loss"] for h in result.history]
    assert result.metrics["val_loss"] == min(losses) < losses[0]  # the column it could not read before helps
    weight = result.model.state_dict()["encoder.0.weight"]
    assert float(weight[:, -1].abs().sum()) > 0  # it entered at zero and has been learnt


def test_wrong_starts_are_clear_errors(trained, tmp_path: Path) -> None:
    records, old = trained
    with pytest.raises(ModelMismatchError, match="only be appended"):
        warm_start(
            old,
            dataclasses.replace(old.vocab, feature_dim=3),
            [dataclasses.replace(r, features=r.features[:, :3]) for r in records],
        )
    other = [chain_record([("C", (0, 1))], 6) for _ in range(2)]
    with pytest.raises(ModelMismatchError, match="no message network for \\(C/2\\)"):
        train(other, "gnn", epochs=1, init=old)
    fewer = [chain_record([("A", (0, 1))], 6) for _ in range(2)]  # no B constraint: B's network is kept all the same
    assert warm_start(old, Vocabulary.from_records(fewer), fewer).vocab == old.vocab
    with pytest.raises(ModelMismatchError, match="a GNN only"):
        train(records, "mlp", epochs=1, init=old)
    with pytest.raises(ModelMismatchError, match="weight's shape"):
        train(records, "gnn", epochs=1, init=old, config={"hidden": 8})
    single, pair = tmp_path / "one.pt", tmp_path / "two.pt"
    save_checkpoint(single, old)
    save_ensemble(pair, [single, single])
    assert weights_digest(load_init(pair, 1)) == weights_digest(load_init(single)) == weights_digest(old)
    with pytest.raises(ModelMismatchError, match="name the member"):
        load_init(pair)
    with pytest.raises(ModelMismatchError, match="no member 2"):
        load_init(pair, 2)
    with pytest.raises(ModelMismatchError, match="drop --init-member"):
        load_init(single, 0)


def test_appended_only_trains_the_new_columns_encoder_weights_alone(trained) -> None:
    records, old = trained
    wide = with_label_column(records)
    result = train(wide, "gnn", epochs=10, seed=1, val_fraction=0.0, patience=10, init=old, appended_only=True)
    assert result.metrics["best_epoch"] > 0 and result.metrics["appended_only"]  # the train loss fell
    before, after = old.state_dict(), result.model.state_dict()
    for name, tensor in after.items():
        if name == "encoder.0.weight":
            torch.testing.assert_close(tensor[:, :-1], before[name])
            assert float(tensor[:, -1].abs().sum()) > 0
        elif not name.startswith("normalize"):
            torch.testing.assert_close(tensor, before[name], msg=name)
    with pytest.raises(ValueError, match="appended columns of an init model"):
        train(wide, "gnn", epochs=1, appended_only=True)
    with pytest.raises(ModelMismatchError, match="no column beyond"):
        train(records, "gnn", epochs=1, init=old, appended_only=True)
