"""The `fnlp` command line: help, one JSON document on stdout, errors that name the problem."""

from __future__ import annotations

import json
import subprocess
import sys

from gtsam_fnlp import save_nlp
from gtsam_fnlp.cli import main
from gtsam_fnlp.rerun_log import recording_summary
from tests.planted import two_disjoint_conflicts


def fnlp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gtsam_fnlp.cli", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_subcommands() -> None:
    out = fnlp("--help")
    assert out.returncode == 0
    for cmd in ("find", "info", "methods", "demo", "slam"):
        assert cmd in out.stdout


def test_find_json_on_a_saved_nlp(tmp_path, capsys) -> None:
    nlp, planted = two_disjoint_conflicts()
    path = tmp_path / "nlp.json"
    save_nlp(nlp, path)
    assert main(["find", str(path), "--method", "deletion", "--max-conflicts", "5", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["feasible"] is False and doc["solves"] > 0
    assert {frozenset(c["variables"]) for c in doc["conflicts"]} == planted


def test_bad_file_is_a_clear_error(tmp_path, capsys) -> None:
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    assert main(["find", str(path)]) == 1
    assert "not valid JSON" in capsys.readouterr().err


def test_demo_with_no_method_that_can_run_says_why_instead_of_calling_the_plan_feasible(tmp_path) -> None:
    out = fnlp("demo", "--methods", "nosuch", "--rrd", str(tmp_path / "demo.rrd"))
    assert out.returncode != 0 and "no method could run" in out.stderr and "unknown conflict method" in out.stderr
    assert "feasible" not in out.stdout


def test_demo_json(tmp_path) -> None:
    rrd = tmp_path / "demo.rrd"
    out = fnlp("demo", "--json", "--rrd", str(rrd))
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)  # stdout holds exactly one JSON document
    assert doc["feasible"] is False
    conflict = doc["conflict"]
    assert "q[r2]@4" in conflict["variables"] and "X[b3]@4" in conflict["variables"]
    assert any(name.startswith("Pos(b3 on t3)") for name in conflict["constraints"])
    assert "place b3 on t3 with r2" in conflict["text"]
    for method in ("quickxplain", "expert"):
        assert doc["methods"][method]["solves"] > 0 and doc["methods"][method]["seconds"] > 0
    gnn = doc["methods"]["gnn-g1"]  # Alg. 1 with the shipped model, which must read today's features
    assert "unavailable" not in gnn, gnn
    assert gnn["solves"] > 0 and doc["model_load_seconds"] > 0  # loaded before the clocks, reported apart
    assert doc["recording"] == str(rrd) and "/factor_graph" in recording_summary(rrd)


def test_find_says_how_far_a_long_extraction_has_got_on_a_terminal(tmp_path, capsys, monkeypatch) -> None:
    import itertools

    from gtsam_fnlp import FeasibilityOracle, find_conflicts
    from gtsam_fnlp import cli as cli_module

    nlp, _ = two_disjoint_conflicts()
    seen: list[int] = []
    oracle = FeasibilityOracle(nlp, screen=True)
    oracle.on_solve = lambda o, size: seen.append(o.solves)
    find_conflicts(nlp, method="deletion", max_conflicts=5, oracle=oracle)
    assert seen == list(range(1, oracle.solves + 1))  # once per counted solve

    lines: list[str] = []
    ticks = itertools.count(0.0, 2.0)  # a clock 2 s on at every reading
    report = cli_module.solve_progress("fnlp find", every=5.0, say=lines.append, clock=lambda: next(ticks))
    for size in (3, 9, 4, 2, 5, 1):
        report(oracle, size)
    assert len(lines) == 2 and "the largest of 9 variables" in lines[0]  # at 6 s and at 12 s, not every solve
    assert f"{oracle.solves} NLPs solved" in lines[0]

    path = tmp_path / "nlp.json"
    save_nlp(nlp, path)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    monkeypatch.setattr(
        cli_module, "solve_progress", lambda name: lambda o, size: print(f"{name}: {o.solves}", file=sys.stderr)
    )
    assert main(["find", str(path), "--method", "deletion", "--json"]) == 0
    err = capsys.readouterr().err
    assert "fnlp find: 1" in err  # the reporter is attached to the oracle find uses
