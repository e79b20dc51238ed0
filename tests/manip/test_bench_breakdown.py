"""bench/studies/error_breakdown.py: its counts add up and agree with the model's own predictions."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from gnn.cli import DEFAULT_MODEL
from gnn.dataset import load_dataset
from gnn.predict import load_model, predict
from manip_factors.datagen import generate

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "studies" / "error_breakdown.py"


def test_the_breakdown_adds_up_to_the_models_false_calls(tmp_path: Path) -> None:
    data = tmp_path / "d"
    generate(setting="tiny", n=4, seed=22, out=data, max_conflicts=2, shard_size=2, progress=False)
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(data), "--json", "--delta", "0.9"],
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    doc = json.loads(done.stdout)
    records = load_dataset(data)
    p = np.concatenate(predict(load_model(DEFAULT_MODEL), records))
    y = np.concatenate([r.labels for r in records]) > 0.5
    assert doc["false_infeasible"] == int(((p < 0.9) & y).sum())
    assert doc["false_feasible"] == int(((p >= 0.9) & ~y).sum())
    classes = doc["classes"].values()
    for key in ("false_infeasible", "false_feasible", "false_infeasible_in_feasible_plans", "infeasible"):
        assert sum(c[key] for c in classes) == doc[key]
    assert sum(c["feasible"] for c in classes) + doc["infeasible"] == doc["variables"] == y.size
    reach = doc["reach"]
    assert 0 <= reach["start_over_reach_under"] <= reach["false_infeasible_robots_at_a_switch"]
    assert reach["false_infeasible_robots_at_a_switch"] <= doc["classes"]["robot"]["false_infeasible"]
