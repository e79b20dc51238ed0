"""The core benchmark runs end to end in --quick mode and recovers every planted conflict."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "bench_core.py"


def test_bench_core_quick_json(tmp_path: Path) -> None:
    png = tmp_path / "bench.png"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--json", "--seed", "1", "--png", str(png)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    result = json.loads(done.stdout)  # stdout holds the JSON document and nothing else
    assert {"seed", "quick", "solve_time", "false_infeasible", "conflicts", "png"} <= set(result)
    assert result["quick"] is True and result["seed"] == 1
    assert png.stat().st_size > 0

    solve = result["solve_time"]
    assert solve["factors"] == 300
    assert max(solve["check"].values()) < 1e-6  # custom residuals and Jacobians match the built-ins
    for build in ("builtin", "custom"):
        assert solve[build]["feasible"] and solve[build]["median_ms"] > 0 and solve[build]["iterations"] > 0
    assert solve["custom"]["iterations"] == solve["builtin"]["iterations"]
    assert solve["ratio"] > 0

    rates = result["false_infeasible"]
    assert rates["levels"]
    for level in rates["levels"]:
        assert {"default", "restarts0", "gtsam_default"} <= set(level["configs"])
        for config in level["configs"].values():
            assert 0.0 <= config["rate"] <= 1.0

    rows = result["conflicts"]["rows"]
    assert {r["method"] for r in rows} == {"deletion", "quickxplain"}
    for row in rows:
        assert row["recovered"] == row["trials"], row
        assert row["solves"] >= 1 and row["seconds"] > 0


def test_phase_timing_counts_every_solve_under_the_phase_that_asked_for_it() -> None:
    """bench/studies/bench_phases.py's solve log: its solves add up to the oracle's, each under a phase of the search."""
    studies = str(SCRIPT.parent / "studies")
    sys.path.insert(0, studies)
    try:
        from bench_phases import timed_solves
    finally:
        sys.path.remove(studies)
    from gtsam_fnlp import FeasibilityOracle, find_conflicts
    from tests.planted import point2_chain_with_chords

    nlp, planted = point2_chain_with_chords()
    scores = {k: 0.1 if k in (3, 4, 5) else 0.99 if k == 6 else 0.995 for k in nlp.keys}
    run = FeasibilityOracle._run
    log: list = []
    with timed_solves(log):
        oracle = FeasibilityOracle(nlp, screen=True)
        found = find_conflicts(nlp, method="guided", scores=scores, reduce="deletion", oracle=oracle)
    assert FeasibilityOracle._run is run  # restored
    assert found[0].variables in planted
    assert sum(solves for *_, solves in log) == oracle.solves > 0
    phases = {phase for phase, *_ in log}
    assert {"narrowed", "deletion_filter"} <= phases and "other" not in phases
