"""The core benchmark runs end to end in --quick mode and recovers every planted conflict."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "bench" / "bench_core.py"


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
