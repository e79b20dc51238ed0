"""`fnlp slam` through the installed entry point: JSON on stdout only, errors naming the line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FNLP = shutil.which("fnlp", path=os.path.dirname(sys.executable)) or shutil.which("fnlp")


@pytest.mark.skipif(FNLP is None, reason="the fnlp entry point is not installed (pip install -e .)")
def test_fnlp_slam_json_and_recording(tmp_path) -> None:
    rrd, png = tmp_path / "w100.rrd", tmp_path / "w100.png"
    cmd = [FNLP, "slam", "--dataset", "w100.graph", "--outliers", "10", "--seed", "0", "--json",
           "--rrd", str(rrd), "--png", str(png)]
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
