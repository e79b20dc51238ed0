"""K scaled with a graph's diameter at inference: the diameter, the rule, the masked rounds in a batch, checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from gnn.batch import Vocabulary
from gnn.checkpoint import load_checkpoint, save_checkpoint, save_ensemble
from gnn.dataset import DatasetWriter, Schema
from gnn.model import GNN, GNNConfig, median_diameter, scaled_rounds
from gnn.predict import predict
from gnn.train import train
from gtsam_fnlp.components import diameter
from gtsam_fnlp.records import GraphRecord
from tests.learn.test_gnn import SMALL_GNN, _cli, chain_record


def chain(n: int, conflict: tuple[int, ...] = ()) -> GraphRecord:
    """A path of `n` variables (diameter n - 1), with a unary constraint on the first."""
    return chain_record(
        [("U", (0,))] + [("P", (i, i + 1)) for i in range(n - 1)], n, conflicts=[conflict] if conflict else ()
    )


def test_diameter_counts_hops_through_constraints_of_any_arity() -> None:
    assert diameter(range(5), [(i, i + 1) for i in range(4)]) == 4
    assert diameter(range(4), [(0, 1, 2), (2, 3)]) == 2  # a ternary constraint is one hop between any two
    assert diameter(range(6), [(i, (i + 1) % 6) for i in range(6)]) == 3  # a cycle
    assert diameter(range(9), [(0, 1), (1, 2), (3, 4), (4, 5), (5, 6), (6, 7)]) == 4  # the longer piece; 8 alone
    assert diameter(range(3), []) == 0
    assert chain(6).diameter() == 5  # the unary constraint is no hop


def test_scaled_rounds_never_fall_below_k() -> None:
    assert scaled_rounds(8, 11, 11.0) == 8
    assert scaled_rounds(8, 15, 11.0) == 11  # 8 · 15 / 11 = 10.9
    assert scaled_rounds(8, 5, 11.0) == 8
    assert scaled_rounds(8, 30, 0.0) == 8  # no reference: K everywhere
    assert median_diameter([chain(3), chain(5), chain(9)]) == 4.0


def test_each_graph_of_a_batch_runs_its_own_scaled_rounds() -> None:
    short, long = chain(3), chain(13)
    vocab = Vocabulary.from_records([short, long])
    torch.manual_seed(0)
    model = GNN(vocab, GNNConfig(**{**SMALL_GNN, "rounds": 2, "reference_diameter": 2.0})).eval()
    assert [scaled_rounds(2, r.diameter(), 2.0) for r in (short, long)] == [2, 12]
    together = predict(model, [short, long])
    np.testing.assert_allclose(together[0], predict(model, [short], rounds=2)[0], atol=1e-6)
    np.testing.assert_allclose(together[1], predict(model, [long], rounds=12)[0], atol=1e-6)
    assert not np.allclose(together[1], predict(model, [long], rounds=2)[0], atol=1e-4)  # the rule is used
    model.train()  # training keeps K for every graph
    with torch.no_grad():
        batch = model.collate([short, long])
        torch.testing.assert_close(model(batch), model(batch, rounds=2))


def test_training_stores_the_median_diameter_of_its_training_graphs(tmp_path: Path) -> None:
    recs = [chain(n, conflict=(0,) if n % 2 else ()) for n in (3, 4, 6, 8, 11)]
    result = train(recs, "gnn", epochs=1, seed=0, config=SMALL_GNN, val_fraction=0.0, out=tmp_path / "g.pt")
    assert result.model.config.reference_diameter == 5.0  # diameters 2, 3, 5, 7, 10
    assert load_checkpoint(tmp_path / "g.pt")[0].config.reference_diameter == 5.0
    off = train(recs, "gnn", epochs=1, seed=0, config={**SMALL_GNN, "reference_diameter": 0}, val_fraction=0.0)
    assert off.model.config.reference_diameter == 0 and "diameter" not in off.model.collate(recs).extra


def test_ensemble_members_each_scale_their_own_k_and_can_be_given_one_reference(tmp_path: Path, capsys) -> None:
    recs = [chain(4), chain(12)]
    vocab = Vocabulary.from_records(recs)
    paths = []
    for seed, (rounds, reference) in enumerate(((3, 0.0), (2, 3.0), (3, 6.0))):
        torch.manual_seed(seed)
        paths.append(tmp_path / f"m{seed}.pt")
        config = GNNConfig(**{**SMALL_GNN, "rounds": rounds, "reference_diameter": reference})
        save_checkpoint(paths[-1], GNN(vocab, config).eval())
    save_ensemble(tmp_path / "mixed.pt", paths)  # another K or D per member: each applies its own
    mixed = load_checkpoint(tmp_path / "mixed.pt")[0]
    batch = mixed.collate(recs)  # member 0 reads no diameters, the others do: the batch carries them
    assert batch.extra["diameter"].tolist() == [3, 11]
    assert [m.graph_rounds(batch) for m in mixed.members] == [None, [2, 7], [3, 6]]  # 2·11/3 = 7.3, 3·11/6 = 5.5
    logit = lambda p: torch.logit(torch.as_tensor(np.concatenate(p), dtype=torch.float64))  # noqa: E731
    alone = torch.stack([logit(predict(load_checkpoint(p)[0], recs)) for p in paths]).mean(0)
    torch.testing.assert_close(logit(predict(mixed, recs)), alone, atol=1e-4, rtol=0)
    save_ensemble(tmp_path / "e.pt", paths, reference_diameter=3.0)
    ensemble, _doc = load_checkpoint(tmp_path / "e.pt")
    assert [m.config.reference_diameter for m in ensemble.members] == [3.0, 3.0, 3.0]
    assert [m.graph_rounds(ensemble.collate(recs)) for m in ensemble.members] == [[3, 11], [2, 7], [3, 11]]
    # the command: the median diameter of the folders named becomes the reference
    writer = DatasetWriter(tmp_path / "d", {"test": "rounds"}, 2, 2, Schema(("v",), ("P", "U"), 4))
    writer.write(0, [chain(5), chain(9)])
    writer.close()
    args = _cli(
        [
            "ensemble",
            "--model",
            str(paths[0]),
            "--model",
            str(paths[1]),
            "--out",
            str(tmp_path / "f.pt"),
            "--reference-data",
            str(tmp_path / "d"),
            "--json",
        ]
    )
    assert args.func(args) == 0
    assert '"reference_diameter": 6.0' in capsys.readouterr().out  # diameters 4 and 8
    assert load_checkpoint(tmp_path / "f.pt")[0].members[0].config.reference_diameter == 6.0
