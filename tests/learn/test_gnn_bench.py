"""`fnlp bench` (Table III) on a tiny generated set: every method finds a conflict; gnn-g1 is the unit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import torch

from gnn.batch import Vocabulary
from gnn.bench import METHODS, run_bench
from gnn.checkpoint import build_model, save_checkpoint
from gnn.dataset import load_dataset
from gtsam_fnlp.cli import main
from manip_factors.datagen import generate


def test_bench_on_a_tiny_dataset(tmp_path, capsys) -> None:
    generate(out=tmp_path / "d", setting="tiny", n=4, seed=22, max_conflicts=2, shard_size=2, progress=False)
    records = load_dataset(tmp_path / "d")
    torch.manual_seed(0)
    model = build_model("gnn", Vocabulary.from_records(records)).eval()  # untrained: Alg. 1 must still be exact
    result = run_bench(records, list(METHODS), model=model, progress=False)
    assert result["nlps"] == sum(bool(r.conflicts) for r in records) > 0
    for label, s in result["methods"].items():
        assert s["missed"] == 0, label  # each method found a minimal conflict on every infeasible NLP
        assert s["solves"] > 0 and s["seconds"] > 0
        assert 0 < s["verify_seconds"] < s["seconds"]  # every conflict returned was verified, inside the method's time
    assert result["methods"]["gnn-g1"]["solves_rel"] == 1.0
    assert result["methods"]["oracle"]["solves"] <= result["methods"]["deletion"]["solves"]

    path = tmp_path / "m.pt"
    save_checkpoint(path, model)
    assert (
        main(
            [
                "bench",
                "--data",
                str(tmp_path / "d"),
                "--model",
                str(path),
                "--methods",
                "quickxplain,gnn-g1",
                "--json",
                "--png",
                str(tmp_path / "b.png"),
                "--rows",
                str(tmp_path / "rows.json"),
            ]
        )
        == 0
    )
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert "loading and warming up the model took" in captured.err  # paid before any method's clock starts
    assert set(doc) == {"quickxplain", "gnn-g1"} and set(doc["gnn-g1"]) == {
        "solves",
        "seconds",
        "solves_rel",
        "seconds_rel",
        "missed",
        "certified_feasible",
        "excluded",
        "verify_seconds",
    }
    assert (tmp_path / "b.png").stat().st_size > 0
    rows = json.loads((tmp_path / "rows.json").read_text())  # one per infeasible NLP, each method's own numbers
    assert len(rows) == result["nlps"] and {r["seed"] for r in rows} == {r.meta["seed"] for r in records if r.conflicts}
    for method in ("quickxplain", "gnn-g1"):
        assert sum(r[method]["solves"] for r in rows) == doc[method]["solves"]
        assert all(r[method]["found"] == 1 and r[method]["seconds"] > 0 for r in rows)
    for r in result["rows"]:  # the GNN's methods pay for z⁰'s reach column; the others read none of it
        assert set(r["feature_cost"]) == {"solves", "seconds"}
        assert r["gnn-g1"]["seconds"] > r["feature_cost"]["seconds"]


def test_each_model_is_loaded_once_before_the_clock_and_handed_to_its_methods(tmp_path) -> None:
    from torch import nn

    from gnn.bench import _prepared
    from gtsam_fnlp.io import rebuild_record as rebuild

    generate(out=tmp_path / "d", setting="tiny", n=2, seed=22, max_conflicts=1, shard_size=2, progress=False)
    records = load_dataset(tmp_path / "d")
    torch.manual_seed(0)
    path = tmp_path / "m.pt"
    save_checkpoint(path, build_model("gnn", Vocabulary.from_records(records)).eval())
    runs = [("quickxplain", "quickxplain", None), ("gnn-g1", "gnn-g1", str(path)), ("gnn-e", "gnn-e", str(path))]
    prepared, seconds = _prepared(runs, rebuild(records[0]))
    assert seconds > 0 and prepared[0] == runs[0]
    assert isinstance(prepared[1][2], nn.Module) and prepared[1][2] is prepared[2][2]  # one load for both methods
    assert _prepared(runs[:1], rebuild(records[0])) == (runs[:1], 0.0)  # no GNN method: nothing to load


def test_bench_ab_of_two_models_runs_each_gnn_method_per_model_and_the_rest_once(tmp_path, capsys) -> None:
    generate(out=tmp_path / "d", setting="tiny", n=4, seed=22, max_conflicts=1, shard_size=2, progress=False)
    records = load_dataset(tmp_path / "d")
    paths = []
    for seed, name in ((0, "a"), (1, "b")):
        torch.manual_seed(seed)
        paths.append(tmp_path / f"{name}.pt")
        save_checkpoint(paths[-1], build_model("gnn", Vocabulary.from_records(records)).eval())
    argv = [
        "bench",
        "--data",
        str(tmp_path / "d"),
        "--model",
        str(paths[0]),
        "--model",
        str(paths[1]),
        "--methods",
        "quickxplain,gnn-g1,gnn-e",
        "--json",
    ]
    assert main(argv) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) == {"quickxplain", "gnn-g1@a", "gnn-g1@b", "gnn-e@a", "gnn-e@b"}
    assert doc["gnn-g1@a"]["solves_rel"] == 1.0 and all(row["missed"] == 0 for row in doc.values())
    same = ["bench", "--data", str(tmp_path / "d"), "--model", str(paths[0]), "--model", str(tmp_path / "x" / "a.pt")]
    assert main(same) != 0 and "distinct names" in capsys.readouterr().err


def test_a_method_that_proves_a_labelled_infeasible_nlp_feasible_is_not_counted_as_a_miss(tmp_path) -> None:
    import dataclasses

    generate(out=tmp_path / "d", setting="tiny", n=4, seed=22, max_conflicts=1, shard_size=2, progress=False)
    records = load_dataset(tmp_path / "d")
    feasible = next(r for r in records if r.feasible)
    infeasible = next(r for r in records if r.conflicts)
    wrong = dataclasses.replace(feasible, conflicts=[[0]], feasible=False)  # a planted wrong label
    torch.manual_seed(0)
    model = build_model("gnn", Vocabulary.from_records(records)).eval()
    result = run_bench([wrong, infeasible], ["quickxplain", "gnn-g1"], model=model, progress=False)
    assert result["proven_feasible"] == [wrong.meta["seed"]] and result["nlps"] == 1
    for label in ("quickxplain", "gnn-g1"):
        s = result["methods"][label]
        assert s["certified_feasible"] == 1 and s["missed"] == 0 and s["excluded"] == 1
        assert s["solves"] == result["rows"][1][label]["solves"] > 0  # the sums hold the real conflict's NLP only
        assert result["rows"][0][label]["certified_feasible"]  # the wrong label's row is kept


def test_tables_lays_out_the_issues_goal_ratios(tmp_path) -> None:
    """bench/tables.py divides what `fnlp bench` measured: speed-ups over QuickXplain and the Expert, and
    each method's seconds over the Oracle's, per set; a set without the Expert reads "—"."""

    def method(solves: int, seconds: float) -> dict:
        return {"solves": solves, "seconds": seconds, "solves_rel": 1.0, "seconds_rel": 1.0, "verify_seconds": 1.0}

    (tmp_path / "bench_train.json").write_text(
        json.dumps(
            {
                "quickxplain": method(100, 60.0),
                "expert": method(90, 50.0),
                "gnn-g1": method(40, 10.0),
                "oracle": method(30, 8.0),
            }
        )
    )
    (tmp_path / "bench_blocks.json").write_text(json.dumps({"gnn-g1": method(40, 12.0), "oracle": method(30, 6.0)}))
    script = Path(__file__).resolve().parents[2] / "bench" / "tables.py"
    out = subprocess.run(
        [sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, check=True
    ).stdout

    def row(title: str, name: str) -> list[str]:
        section = out.split(title, 1)[1]
        line = next(s for s in section.splitlines() if s.startswith(f"| {name} |"))
        return [c.strip() for c in line.strip("|").split("|")][1:]

    assert row("Speed-up over QuickXplain", "gnn-g1") == ["6.00x", "—"]
    assert row("Speed-up over the Expert", "gnn-g1") == ["5.00x", "—"]
    assert row("Seconds over the Oracle", "gnn-g1") == ["1.25", "2.00"]


def test_tables_lays_out_tables_one_and_two_on_both_labellings(tmp_path) -> None:
    """eval_{set}.json (one conflict per plan) and evalmc_{set}.json (every conflict) each get their Tables I-II."""

    def gnn(acc_feasible: float, acc_infeasible: float, conflicts: int) -> dict:
        return {
            "gnn": {
                "acc_feasible": acc_feasible,
                "acc_infeasible": acc_infeasible,
                "found_ratio": 0.9,
                "minimal_ratio": 0.8,
                "auc": 0.99,
                "counts": {"records": 10, "conflicts": conflicts},
            }
        }

    (tmp_path / "eval_train.json").write_text(json.dumps(gnn(0.95, 0.93, 6)))
    (tmp_path / "evalmc_train.json").write_text(json.dumps(gnn(0.96, 0.78, 8)))
    script = Path(__file__).resolve().parents[2] / "bench" / "tables.py"
    out = subprocess.run(
        [sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, check=True
    ).stdout
    one, every = out.split("labelled with every conflict", 1)
    assert "| gnn | (95.0, 93.0) |" in one and "| records / conflicts | 10 / 6 |" in one
    assert "| gnn | (96.0, 78.0) |" in every and "| records / conflicts | 10 / 8 |" in every
