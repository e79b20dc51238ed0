"""A user's mistake is one line `fnlp CMD: error: ...` (exit 2 for usage, 1 for bad input), never a traceback.

Every case runs the real `fnlp` in a subprocess; the API's side of each rule runs in-process. A malformed raw
`gtsam.CustomFactor` is evaluated in a child process, so that a segmentation fault fails the test instead of
ending pytest.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import subprocess
import sys
import textwrap
from concurrent.futures import ThreadPoolExecutor
from importlib.metadata import version
from pathlib import Path

import gtsam
import numpy as np
import pytest

import gtsam_fnlp
from gtsam_fnlp import (
    BadArgumentError,
    ChiSquareCriterion,
    Constraint,
    FactoredNLP,
    FileFormatError,
    FnlpError,
    JacobianShapeError,
    MalformedGraphError,
    MethodNotApplicableError,
    ResidualCriterion,
    custom_factor,
    find_conflicts,
    load_nlp,
    save_nlp,
)
from gtsam_fnlp.cli import build_parser, script_command
from gtsam_fnlp.factors import read_vector
from gtsam_fnlp.registry import method_needs
from slam_demo.outliers import LOCAL_WINDOW, candidate_pairs
from tests.planted import iso

ROOT = Path(__file__).resolve().parents[2]
HAS_LEARN = importlib.util.find_spec("torch") is not None
HAS_MANIP = importlib.util.find_spec("pinocchio") is not None
needs_manip = pytest.mark.skipif(not HAS_MANIP, reason="the manip extra (pinocchio) is not installed")


def fnlp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gtsam_fnlp.cli", *args], capture_output=True, text=True, timeout=180, cwd=ROOT
    )


def tiny_nlp() -> FactoredNLP:
    """Two Pose2 priors 3 m apart joined by a 1 m Between: infeasible, three factors."""
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.add(gtsam.PriorFactorPose2(1, gtsam.Pose2(), iso(3)))
    g.add(gtsam.BetweenFactorPose2(1, 2, gtsam.Pose2(1, 0, 0), iso(3)))
    g.add(gtsam.PriorFactorPose2(2, gtsam.Pose2(3, 0, 0), iso(3)))
    v.insert(1, gtsam.Pose2())
    v.insert(2, gtsam.Pose2(1, 0, 0))
    return FactoredNLP.from_gtsam(g, v)


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> dict[str, Path]:
    """The tiny NLP saved, and broken copies of it: each tolerance the format must refuse, binary data, a folder."""
    root = tmp_path_factory.mktemp("cli_errors")
    good = root / "tiny.json"
    save_nlp(tiny_nlp(), good)
    out = {"good": good, "missing": root / "missing.json", "folder": root}
    doc = json.loads(good.read_text())
    for name, tolerance in (("zero", 0), ("negative", -1e-3), ("nan", math.nan), ("text", "abc")):
        bad = json.loads(json.dumps(doc))
        bad["constraints"][1]["tolerance"] = tolerance
        out[f"tolerance_{name}"] = root / f"tolerance_{name}.json"
        out[f"tolerance_{name}"].write_text(json.dumps(bad))
    out["binary"] = root / "binary.json"
    out["binary"].write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    out["bad_field"] = root / "bad_field.json"
    out["bad_field"].write_text(json.dumps({**doc, "graph": 3}))
    return out


# ---------------------------------------------------------------------------------------------- every command
# case: (argv, exit code, what the one line says, extras it needs); FILE:name is a path of `files`, TMP a new one
CASES: dict[str, tuple[list[str], int, tuple[str, ...], tuple[str, ...]]] = {
    "find missing": (["find", "FILE:missing"], 1, ("FILE:missing", "no such file"), ()),
    "info missing": (["info", "FILE:missing"], 1, ("FILE:missing", "no such file"), ()),
    "find folder": (["find", "FILE:folder"], 1, ("FILE:folder", "is a folder"), ()),
    "find binary": (["find", "FILE:binary"], 1, ("FILE:binary", "not a gtsam-fnlp/1 file", "binary data"), ()),
    "info bad field": (["info", "FILE:bad_field"], 1, ("FILE:bad_field", "'graph' must be GTSAM's serialization"), ()),
    **{
        f"tolerance {name}": (
            ["find", f"FILE:tolerance_{name}"],
            1,
            (f"FILE:tolerance_{name}", "'BetweenFactorPose2#1' (factor 1): tolerance must be", f"got {shown}"),
            (),
        )
        for name, shown in (("zero", "0"), ("negative", "-0.001"), ("nan", "nan"), ("text", "'abc'"))
    },
    **{
        f"max-conflicts {v}": (
            ["find", "FILE:good", "--max-conflicts", v],
            2,
            ("argument --max-conflicts: must be an integer >= 1", repr(v)),
            (),
        )
        for v in ("0", "-1", "2.5", "many")
    },
    "method guided": (
        ["find", "FILE:good", "--method", "guided"],
        2,
        ("'guided' needs scores=", "fnlp find runs: deletion"),
        (),
    ),
    "method oracle": (
        ["find", "FILE:good", "--method", "oracle"],
        2,
        ("'oracle' needs label=", "fnlp find runs: deletion"),
        (),
    ),
    "method unknown": (["find", "FILE:good", "--method", "nope"], 2, ("unknown conflict method 'nope'",), ()),
    "method expert": (
        ["find", "FILE:good", "--method", "expert"],
        1,
        ("method 'expert' does not apply to this NLP",),
        ("manip",),
    ),
    "method gnn": (
        ["find", "FILE:good", "--method", "gnn"],
        1,
        ("method 'gnn' does not apply to this NLP",),
        ("learn",),
    ),
    "slam missing": (
        ["slam", "--g2o", "FILE:missing"],
        1,
        ("FILE:missing", "is neither a file nor a gtsam dataset"),
        (),
    ),
    "slam dataset": (["slam", "--dataset", "nonsense"], 1, ("'nonsense' is neither a file nor a gtsam dataset",), ()),
    "slam folder": (["slam", "--g2o", "FILE:folder"], 1, ("FILE:folder", "is a folder, not a pose-graph file"), ()),
    "slam no source": (["slam"], 2, ("one of the arguments --g2o --dataset is required",), ()),
    **{
        f"slam {option} {value}": (["slam", "--dataset", "w100.graph", option, value], 2, (option, rule), ())
        for option, value, rule in (
            ("--outliers", "-3", "an integer >= 0"),
            ("--confidence", "2", "(0, 1)"),
            ("--confidence", "1", "(0, 1)"),
            ("--group-size", "0", "an integer >= 1"),
            ("--seed", "-1", "an integer >= 0"),
        )
    },
    "slam outliers do not fit": (
        ["slam", "--dataset", "w100.graph", "--outliers", "1", "--group-size", "98"],
        1,
        ("w100.graph has too few poses (100) for groups of 98",),
        (),
    ),
    "slam unwritable": (["slam", "--dataset", "w100.graph", "--png", "FILE:good/plot.png"], 1, ("FILE:good",), ()),
    "generate n": (
        ["generate", "--setting", "tiny", "--n", "-2", "--out", "TMP"],
        2,
        ("--n: must be an integer >= 1",),
        ("manip",),
    ),
    "generate workers": (
        ["generate", "--setting", "tiny", "--n", "2", "--workers", "0", "--out", "TMP"],
        2,
        ("--workers: must be an integer >= 1",),
        ("manip",),
    ),
    "train epochs": (
        ["train", "--data", "TMP", "--out", "TMP", "--epochs", "0"],
        2,
        ("--epochs: must be an integer >= 1",),
        ("learn",),
    ),
    "train lr": (
        ["train", "--data", "TMP", "--out", "TMP", "--lr", "-1"],
        2,
        ("--lr: must be a finite number > 0",),
        ("learn",),
    ),
    "train val-fraction": (
        ["train", "--data", "TMP", "--out", "TMP", "--val-fraction", "nan"],
        2,
        ("--val-fraction: must be a number in [0, 1]",),
        ("learn",),
    ),
    "evaluate delta": (
        ["evaluate", "--data", "TMP", "--delta", "1.5"],
        2,
        ("--delta: must be a number in [0, 1]",),
        ("learn",),
    ),
    "evaluate rounds": (
        ["evaluate", "--data", "TMP", "--rounds", "0"],
        2,
        ("--rounds: must be an integer >= 1",),
        ("learn",),
    ),
    "bench limit": (
        ["bench", "--data", "TMP", "--limit", "-1"],
        2,
        ("--limit: must be an integer >= 0",),
        ("learn", "manip"),
    ),
    "demo unknown method": (
        ["demo", "--methods", "nosuch", "--rrd", "TMP"],
        1,
        ("no method could run: nosuch: unknown conflict method 'nosuch'",),
        ("manip", "learn", "viz"),
    ),
    "unknown command": (["nosuch"], 2, ("argument COMMAND: invalid choice: 'nosuch'",), ()),
}
INSTALLED = {"learn": HAS_LEARN, "manip": HAS_MANIP, "viz": importlib.util.find_spec("rerun") is not None}


def _resolve(text: str, files: dict[str, Path], tmp: Path) -> str:
    """A case's text with FILE:name (and what follows it) and TMP made paths."""
    text = re.sub(r"FILE:(\w+)", lambda m: str(files[m.group(1)]), text)
    return text.replace("TMP", str(tmp / "new"))


@pytest.fixture(scope="module")
def ran(files, tmp_path_factory) -> dict[str, subprocess.CompletedProcess]:
    """Every case's run, four at a time: most of each is the interpreter's start."""
    tmp = tmp_path_factory.mktemp("cli_cases")
    todo = {
        name: [_resolve(a, files, tmp) for a in argv]
        for name, (argv, _, _, extras) in CASES.items()
        if all(INSTALLED[e] for e in extras)
    }
    with ThreadPoolExecutor(max_workers=4) as pool:
        done = dict(zip(todo, pool.map(lambda argv: fnlp(*argv), todo.values())))
    assert not (tmp / "new").exists()  # no command that refused its arguments wrote anything
    return done


@pytest.mark.parametrize("case", list(CASES))
def test_a_mistake_is_one_line_with_its_exit_code(ran, files, tmp_path_factory, case: str) -> None:
    argv, code, said, extras = CASES[case]
    if case not in ran:
        pytest.skip(f"needs the {', '.join(extras)} extra(s)")
    command = "" if case == "unknown command" else f" {argv[0]}"
    out = ran[case]
    assert "Traceback" not in out.stderr, out.stderr
    assert out.returncode == code, (out.returncode, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"fnlp{command}: error: "), out.stderr
    for text in said:
        assert _resolve(text, files, Path("/unused")) in lines[0], (text, lines[0])
    assert out.stdout == ""


def test_find_still_finds_and_methods_marks_what_only_the_api_runs(files) -> None:
    out = fnlp("find", str(files["good"]), "--max-conflicts", "2", "--json")
    assert out.returncode == 0 and out.stderr == "", out.stderr
    assert [sorted(c["variables"]) for c in json.loads(out.stdout)["conflicts"]] == [[1, 2]]
    doc = json.loads(fnlp("methods", "--json").stdout)
    assert {"guided", "oracle"} <= set(doc["methods"]) and not {"guided", "oracle"} & set(doc["find"])
    assert doc["needs"]["guided"] == method_needs("guided")


def test_slam_prints_the_flagged_closures_and_their_conflicts_on_stdout() -> None:
    out = fnlp("slam", "--dataset", "w100.graph", "--outliers", "2", "--seed", "0")
    assert out.returncode == 0 and out.stderr == "", out.stderr
    lines = out.stdout.splitlines()
    assert "2 flagged" in lines[0] and "consistent without them: yes" in lines[0]
    flagged = re.findall(r"\d+-\d+", lines[1].split(":", 1)[1])
    conflicts = [line for line in lines if line.startswith("conflict ")]
    assert len(flagged) == 2 and conflicts
    for closure in flagged:  # every flagged closure is shown in a conflict, marked
        assert any(f"{closure}*" in line for line in conflicts), (closure, conflicts)
    assert "precision 1.00, recall 1.00" in lines[-1]


def test_more_outliers_than_the_graph_holds_are_refused_before_any_draw() -> None:
    # else minutes
    out = subprocess.run(
        [sys.executable, "-m", "gtsam_fnlp.cli", "slam", "--dataset", "w100.graph", "--outliers", "100000"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=ROOT,
    )
    assert out.returncode == 1 and out.stdout == ""
    assert out.stderr.splitlines() == [
        (
            "fnlp slam: error: 100000 outliers do not fit w100.graph: its 100 poses offer "
            "4851 pose pairs for random outliers"
        )
    ]


@pytest.mark.parametrize("mode", ["random", "local"])
def test_candidate_pairs_counts_the_pairs_an_outlier_can_join(mode: str) -> None:
    for n in range(1, 40):
        pairs = [(i, j) for i in range(n) for j in range(i + 2, n) if mode == "random" or j - i <= LOCAL_WINDOW]
        assert candidate_pairs(n, mode) == len(pairs), n


def test_version_and_help_defaults() -> None:
    out = fnlp("--version")
    assert out.returncode == 0 and out.stdout.strip() == f"fnlp {gtsam_fnlp.__version__}"
    pyproject = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M).group(1)
    assert gtsam_fnlp.__version__ == version("gtsam-fnlp") == pyproject
    subparsers = next(a for a in build_parser()._actions if a.dest == "command")
    shown = 0
    for name, parser in subparsers.choices.items():
        if not parser.add_help:  # a command whose extra is missing takes no options
            continue
        text = "".join(parser.format_help().split())  # --help wraps long defaults anywhere
        for action in parser._actions:
            if action.help and action.option_strings and action.default not in (None, False, [], "==SUPPRESS=="):
                assert "".join(f"(default: {action.default})".split()) in text, (name, action.dest)
                shown += 1
    assert shown >= 10


def test_license_is_bsd() -> None:
    assert "Copyright (c) the gtsam-fnlp authors" in (ROOT / "LICENSE").read_text()
    assert re.search(r'^license = "BSD-3-Clause"$', (ROOT / "pyproject.toml").read_text(), re.M)


def test_the_demo_names_rerun_where_it_is(monkeypatch) -> None:
    beside = Path(sys.executable).parent / "rerun"
    if not beside.exists():
        pytest.skip("no rerun beside this Python")
    monkeypatch.setenv("PATH", "")  # rerun not on PATH: the hint is its path
    monkeypatch.chdir(ROOT)
    assert Path(script_command("rerun")).resolve() == beside.resolve() and script_command("rerun") != "rerun"


# ---------------------------------------------------------------------------------------------- the API
def test_api_arguments_are_checked_naming_them() -> None:
    nlp = tiny_nlp()
    for bad in (0, -1, 2.5, True, "1"):
        with pytest.raises(
            BadArgumentError, match=f"max_conflicts must be an integer >= 1, got {re.escape(repr(bad))}"
        ):
            find_conflicts(nlp, max_conflicts=bad)
    assert issubclass(BadArgumentError, FnlpError) and issubclass(BadArgumentError, ValueError)
    assert len(find_conflicts(nlp, max_conflicts=np.int64(2))) == 1
    for bad in (0, -1e-3, math.nan, math.inf, "abc"):
        with pytest.raises(BadArgumentError, match="ResidualCriterion tolerance must be a finite number > 0"):
            ResidualCriterion(bad)
    for bad in (0, 1, 2, math.nan):
        with pytest.raises(BadArgumentError, match=r"ChiSquareCriterion confidence must be a number in \(0, 1\)"):
            ChiSquareCriterion(bad)
    with pytest.raises(BadArgumentError, match="gauge_dim"):
        ChiSquareCriterion(0.9, gauge_dim=-3)
    ResidualCriterion(np.float32(1e-2)), ChiSquareCriterion(0.5, np.int64(3))


@pytest.mark.parametrize("tolerance", [0, -1.0, math.nan, "abc", True])
def test_a_constraint_tolerance_is_checked(tolerance) -> None:
    nlp = tiny_nlp()
    constraints = list(nlp.constraints)
    c = constraints[1]
    constraints[1] = Constraint(c.index, c.kind, c.keys, c.name, tolerance)
    with pytest.raises(MalformedGraphError, match=r"'BetweenFactorPose2#1' \(factor 1\): tolerance must be"):
        FactoredNLP(nlp.graph, nlp.values, list(nlp.variables.values()), constraints)


def test_load_names_the_file(files) -> None:
    for which, said in (
        ("missing", "no such file"),
        ("folder", "is a folder"),
        ("binary", "binary data"),
        ("tolerance_nan", "tolerance must be"),
    ):
        with pytest.raises(FnlpError, match=re.escape(str(files[which])) + ".*" + said):
            load_nlp(files[which])
    with pytest.raises(FileFormatError):
        load_nlp(files["bad_field"])


@needs_manip
def test_the_expert_says_it_does_not_apply() -> None:
    with pytest.raises(MethodNotApplicableError, match="manipulation NLPs"):
        find_conflicts(tiny_nlp(), method="expert")


def test_save_respects_the_umask(tmp_path) -> None:
    nlp = tiny_nlp()
    before = os.umask(0o022)
    try:
        save_nlp(nlp, tmp_path / "shared.json")
        os.umask(0o077)
        save_nlp(nlp, tmp_path / "private.json")
    finally:
        os.umask(before)
    assert (tmp_path / "shared.json").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "private.json").stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["private.json", "shared.json"]  # no temporary left


# ---------------------------------------------------------------------------------------------- raw CustomFactors
RAW_FACTORS = textwrap.dedent("""
    import json, gtsam, numpy as np
    from gtsam_fnlp import FactoredNLP

    def error_function(jacobian, rows=2, fill=True, fail=False):
        def f(this, values, H):
            if fail:
                raise KeyError("no such thing")
            if H is not None and fill:
                H[0] = jacobian
            return values.atVector(1)[:rows]
        return f

    cases = {
        "wide": error_function(np.eye(3)),
        "transposed": error_function(np.ones((2, 1))),
        "unfilled": error_function(None, fill=False),
        "short_error": error_function(np.eye(1, 2), rows=1),
        "raises": error_function(None, fail=True),
        "right": error_function(np.eye(2)),
    }
    out = {}
    for name, function in cases.items():
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        graph.push_back(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, 1e-3), [1], function))
        graph.add(gtsam.PriorFactorVector(1, np.zeros(2), gtsam.noiseModel.Isotropic.Sigma(2, 1e-3)))
        values.insert(1, np.zeros(2))
        try:
            nlp = FactoredNLP.from_gtsam(graph, values)
            out[name] = ["accepted", nlp.is_feasible()]
        except Exception as err:
            out[name] = [type(err).__name__, str(err)]
    print(json.dumps(out))
""")


def test_a_malformed_raw_custom_factor_is_refused_without_crashing() -> None:
    run = subprocess.run([sys.executable, "-c", RAW_FACTORS], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert run.returncode == 0, f"exit {run.returncode} (-11: a segmentation fault): {run.stderr[-2000:]}"
    out = json.loads(run.stdout)
    assert out["wide"] == [
        "JacobianShapeError",
        "factor 0 (CustomFactor#0): Jacobian 0 has shape (3, 3), expected (2, 2)",
    ]
    assert out["transposed"][0] == "JacobianShapeError" and "(2, 1), expected (2, 2)" in out["transposed"][1]
    assert out["unfilled"][0] == "JacobianShapeError" and "(0, 0)" in out["unfilled"][1]
    assert out["short_error"] == [
        "JacobianShapeError",
        "factor 0 (CustomFactor#0): error has 1 rows, its noise model 2",
    ]
    assert out["raises"][0] == "MalformedGraphError" and "KeyError" in out["raises"][1]
    assert out["right"] == ["accepted", True]


def test_custom_factor_is_exported_and_checked() -> None:
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.push_back(custom_factor("Skewed", [1], [read_vector], [2], lambda x: (x, [np.eye(3)]), iso(2)))
    v.insert(1, np.zeros(2))
    with pytest.raises(JacobianShapeError, match=r"Skewed: Jacobian 0 has shape \(3, 3\), expected \(2, 2\)"):
        FactoredNLP.from_gtsam(g, v)
