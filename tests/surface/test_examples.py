"""Every script of examples/ runs as a user runs it and prints what its docstring promises."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
# each example -> lines its output must hold (the conflict it finds, the verdicts it reports)
EXPECTED = {
    "01_feasibility.py": ["feasible: False", "without x1: True", "conflict: variables ['x1', 'x2']"],
    "02_custom_factor.py": ["conflict: ['a'] ['OnCircle', 'PriorFactorPoint2']", "refused: Skewed: Jacobian 0"],
    "03_noisy_graph_chi2.py": [
        "consistent ring, residual criterion: False",
        "consistent ring, chi-square: True",
        "with a wrong closure, chi-square: False",
        "in every conflict: ['BetweenFactorPose2 [2, 5]']",
    ],
    "04_manipulation_conflict.py": ["minimal conflict: 4 variables", "place b3 on t3 with r2"],
    "05_extending.py": [
        "feasible: False",
        "busiest-first: conflict ['p', 'q', 'r']",
        "quickxplain: conflict ['p', 'q', 'r']",
    ],
}


def test_every_example_is_tested() -> None:
    assert sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py")) == sorted(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_runs(name: str) -> None:
    command = [sys.executable, str(EXAMPLES / name)]
    done = subprocess.run(command, check=False, capture_output=True, text=True, timeout=120, cwd=EXAMPLES.parent)
    assert done.returncode == 0, done.stderr
    for line in EXPECTED[name]:
        assert line in done.stdout, f"{name}: {line!r} not in\n{done.stdout}"


def test_readme_snippets_run_in_order() -> None:
    """The README's Python blocks, run one after another as a reader would paste them."""
    readme = (EXAMPLES.parent / "README.md").read_text()
    code = "\n".join(re.findall(r"```python\n(.*?)```", readme, re.DOTALL))
    command = [sys.executable, "-c", code]
    done = subprocess.run(command, check=False, capture_output=True, text=True, timeout=120, cwd=EXAMPLES.parent)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("False\n[1, 2] [0, 1, 2]"), done.stdout
    assert "minimal conflict:" in done.stdout, done.stdout
