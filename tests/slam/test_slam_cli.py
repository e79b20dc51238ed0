"""`fnlp slam` through the installed entry point: JSON on stdout only, errors naming the line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FNLP = shutil.which("fnlp", path=os.path.dirname(sys.executable)) or shutil.which("fnlp")


@pytest.mark.skipif(FNLP is None, reason="the fnlp entry point is not installed (pip install -e .)")
def test_fnlp_slam_json_and_recording(tmp_path) -> None:
    rrd, png = tmp_path / "w100.rrd", tmp_path / "w100.png"
    cmd = [
        FNLP,
        "slam",
        "--dataset",
        "w100.graph",
        "--outliers",
        "10",
        "--seed",
        "0",
        "--json",
        "--rrd",
        str(rrd),
        "--png",
        str(png),
    ]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True, timeout=120)
    doc = json.loads(out.stdout)  # the whole of stdout is one JSON document
    assert doc["precision"] >= 0.95 and doc["recall"] >= 0.95
    assert len(doc["flagged_edges"]) == 10 and doc["consistent_after"]
    assert rrd.stat().st_size > 0 and png.stat().st_size > 10_000


@pytest.mark.skipif(FNLP is None, reason="the fnlp entry point is not installed (pip install -e .)")
def test_fnlp_slam_bad_file(tmp_path) -> None:
    bad = tmp_path / "bad.g2o"
    bad.write_text("VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 x 0 1\n", encoding="utf-8")
    out = subprocess.run([FNLP, "slam", "--g2o", str(bad), "--json"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 1 and out.stdout == ""  # bad input: 1 (usage errors: 2)
    assert "bad.g2o:3" in out.stderr and "'x'" in out.stderr


def test_slam_bench_writes_runs_means_and_plot(tmp_path) -> None:
    """The one benchmark command on w100: one row per run, their means, ours against GNC, the plot."""
    cmd = [
        sys.executable,
        "-m",
        "slam_demo.bench",
        "--graphs",
        "w100.graph",
        "--rates",
        "0.05",
        "--modes",
        "random",
        "grouped",
        "--seeds",
        "1",
        "--gnc-limit",
        "60",
        "--out",
        str(tmp_path),
    ]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True, timeout=300)
    doc = json.loads((tmp_path / "slam_bench.json").read_text())
    assert [(r["mode"], r["group_size"], r["outliers"]) for r in doc["rows"]] == [("random", 1, 10), ("grouped", 5, 10)]
    for row in doc["summary"]:
        assert row["ours"]["precision"] >= 0.95 and row["ours"]["recall"] >= 0.95, row
        assert row["gnc"]["runs"] == 1 and row["gnc"]["seconds"] > 0
    assert "w100.graph" in out.stdout and "grouped" in out.stdout
    assert (tmp_path / "slam_bench.png").stat().st_size > 10_000


def test_slam_bench_help_shows_defaults() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "slam_demo.bench", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    )
    assert "--quick" in out.stdout and "default: 3" in out.stdout and "w10000.graph" in out.stdout
