"""An ensemble checkpoint averages its members' logits, round-trips, refuses mismatched members, and drives Alg. 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from gnn.batch import Vocabulary
from gnn.checkpoint import build_model, load_checkpoint, save_checkpoint, save_ensemble
from gnn.dataset import DatasetWriter
from gnn.errors import ModelMismatchError
from gnn.predict import predict
from gtsam_fnlp import find_conflicts, verify_conflict
from gtsam_fnlp.records import GraphRecord
from manip_factors.actions import Action
from manip_factors.builder import build_nlp
from manip_factors.datagen import SCHEMA
from tests.learn.test_gnn import SMALL_GNN, SMALL_MLP, _cli
from tests.manip.test_manip_builder import FEASIBLE_PLANS, two_arm_scene

INFEASIBLE = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")]


@pytest.fixture(scope="module")
def nlps():
    return [build_nlp(two_arm_scene(), INFEASIBLE), build_nlp(two_arm_scene(), FEASIBLE_PLANS["stack"])]


def members(
    nlps, tmp_path: Path, arches=("gnn", "gnn", "gnn"), weights=((7.5, 0.5), (7.0, 0.5), (8.0, 0.5))
) -> list[Path]:
    """Untrained models of distinct seeds, saved as `fnlp train` saves them (with class weights: seeds split alike
    data differently, so they differ a little)."""
    vocab = Vocabulary.from_records([GraphRecord.from_nlp(n) for n in nlps])
    paths = []
    for seed, arch in enumerate(arches):
        torch.manual_seed(seed)
        model = build_model(arch, vocab, SMALL_GNN if arch == "gnn" else SMALL_MLP).eval()
        paths.append(tmp_path / f"m{seed}.pt")
        save_checkpoint(paths[-1], model, {"class_weights": list(weights[seed])})
    return paths


def test_the_ensemble_is_the_mean_of_its_members_logits(nlps, tmp_path: Path) -> None:
    paths = members(nlps, tmp_path)
    save_ensemble(tmp_path / "e.pt", paths)
    ensemble, doc = load_checkpoint(tmp_path / "e.pt")
    assert ensemble.arch == "ensemble" and len(doc["members"]) == 3
    w_inf, w_feas = ensemble.class_weights  # the geometric means: the mean logit offset log(w_feas / w_inf)
    assert w_inf == pytest.approx((7.5 * 7.0 * 8.0) ** (1 / 3)) and w_feas == pytest.approx(0.5)
    records = [GraphRecord.from_nlp(n) for n in nlps]
    logit = lambda p: torch.logit(torch.as_tensor(p, dtype=torch.float64))  # noqa: E731
    each = [predict(load_checkpoint(p)[0], records) for p in paths]
    for j, got in enumerate(predict(ensemble, records)):
        mean = torch.stack([logit(e[j]) for e in each]).mean(0)
        assert torch.allclose(logit(got), mean, atol=1e-4)
    alone = tmp_path / "one.pt"
    save_ensemble(alone, paths[:1])  # one member: that model's scores exactly
    assert all((a == b).all() for a, b in zip(predict(load_checkpoint(alone)[0], records), each[0]))


def test_mismatched_members_are_refused_and_nothing_is_written(nlps, tmp_path: Path) -> None:
    paths = members(nlps, tmp_path, arches=("gnn", "mlp"))
    with pytest.raises(ModelMismatchError, match=r"share architecture and vocabulary: gnn .* against mlp"):
        save_ensemble(tmp_path / "e.pt", paths)
    other = GraphRecord.from_nlp(nlps[0])
    other.constraint_kinds = ["Equal"] * len(other.constraint_kinds)  # a vocabulary of one kind
    torch.manual_seed(0)
    save_checkpoint(tmp_path / "v.pt", build_model("gnn", Vocabulary.from_records([other]), SMALL_GNN))
    with pytest.raises(ModelMismatchError, match="share architecture and vocabulary"):
        save_ensemble(tmp_path / "e.pt", [paths[0], tmp_path / "v.pt"])
    balanced, tempered = members(nlps, tmp_path / "w", arches=("gnn", "gnn"), weights=((12.0, 0.52), (3.47, 0.72)))
    with pytest.raises(ModelMismatchError, match="other class weights"):  # another --class-balance
        save_ensemble(tmp_path / "e.pt", [balanced, tempered])
    save_ensemble(tmp_path / "pair.pt", paths[:1])
    with pytest.raises(ModelMismatchError, match="pass its members' checkpoints instead"):
        save_ensemble(tmp_path / "e.pt", [paths[0], tmp_path / "pair.pt"])
    with pytest.raises(ModelMismatchError, match="no such model file"):
        save_ensemble(tmp_path / "e.pt", [paths[0], tmp_path / "missing.pt"])
    assert not (tmp_path / "e.pt").exists()


def test_alg1_with_an_ensemble_gives_a_minimal_conflict_and_the_command_writes_one_with_its_curves(
    nlps, tmp_path: Path, capsys
) -> None:
    paths = members(nlps, tmp_path)
    out = tmp_path / "e.pt"
    args = _cli(["ensemble", *(a for p in paths for a in ("--model", str(p))), "--out", str(out), "--json"])
    assert args.func(args) == 0
    curve = out.with_suffix(".png")
    assert json.loads(capsys.readouterr().out) == {
        "model": str(out),
        "members": [str(p) for p in paths],
        "member_arch": "gnn",
        "curve": str(curve),
    }
    assert curve.read_bytes().startswith(b"\x89PNG\r\n\x1a\n")  # every member's training curve
    infeasible, feasible = nlps
    found = find_conflicts(infeasible, method="gnn", model=str(out), reduce="deletion")
    assert len(found) == 1 and verify_conflict(infeasible, found[0].variables).ok
    assert find_conflicts(feasible, method="gnn", model=str(out)).feasible

    records = [
        GraphRecord.from_nlp(infeasible, [found[0].variables], meta={"name": "far place"}),
        GraphRecord.from_nlp(feasible, [], feasible=True, meta={"name": "stack"}),
    ]
    DatasetWriter(str(tmp_path / "d"), {"test": "ensemble"}, 2, 2, SCHEMA).write(0, records)
    args = _cli(["evaluate", "--data", str(tmp_path / "d"), "--model", str(out), "--json"])
    assert args.func(args) == 0
    assert list(json.loads(capsys.readouterr().out)) == ["gnn"]  # Tables I–II's key: an ensemble of GNNs is the GNN
