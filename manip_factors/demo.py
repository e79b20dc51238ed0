"""`fnlp demo`: a built-in two-arm scene whose plan is infeasible, its minimal conflict explained.

Two Pandas face each other across a small workspace. The plan: r1 stacks b1 on b2; r2 picks
b3 and places it on table t3 — which stands beyond r2's reach.
The demo finds the minimal conflict with each method, prints it in the plan's names with
solves and time per method, and writes a Rerun recording.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from gnn.presets import is_gnn, method_spec
from gtsam_fnlp import FactoredNLP, find_conflicts
from gtsam_fnlp.cli import emit, progress, script_command
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.registry import split_methods
from manip_factors.actions import Action
from manip_factors.builder import build_nlp
from manip_factors.describe import conflict_by_step, describe_conflict, headline
from manip_factors.scene import MovableObject, RobotPlacement, Scene, Table

DEFAULT_RRD = "out/demo.rrd"
# the user's methods, named as in `fnlp bench` and find_conflicts (gnn.presets); a GNN method takes options too,
# "gnn[reduce=quickxplain]"
METHODS = ("quickxplain", "expert", "gnn-g1", "gnn-e", "gnn")


def demo_scene() -> tuple[Scene, list[Action]]:
    """The built-in scene and its (infeasible) plan."""
    scene = Scene(
        tables=(
            Table("t1", (0.3, -0.25, -0.025, 0.0), (0.35, 0.35, 0.05)),
            Table("t2", (-0.3, 0.25, -0.025, 0.0), (0.35, 0.35, 0.05)),
            Table("t3", (-1.3, 0.9, -0.025, 0.3), (0.3, 0.3, 0.05)),
        ),
        objects=(
            MovableObject("b1", "block", (0.05, 0.05, 0.05), "t1", (-0.06, 0.05, 0.2)),
            MovableObject("b2", "block", (0.05, 0.05, 0.06), "t1", (0.08, -0.06, -0.4)),
            MovableObject("b3", "block", (0.045, 0.05, 0.05), "t2", (0.08, -0.08, 0.5)),
            MovableObject("o1", "obstacle", (0.12, 0.12, 0.2), "t2", (-0.1, 0.1, 0.0)),
        ),
        robots=(
            RobotPlacement("r1", (0.0, -0.55, 0.0, math.pi / 2)),
            RobotPlacement("r2", (0.0, 0.55, 0.0, -math.pi / 2)),
        ),
        seed=None,
    )
    actions = [
        Action("pick", "r1", "b1"),
        Action("place", "r1", "b1", support="b2"),
        Action("pick", "r2", "b3"),
        Action("place", "r2", "b3", support="t3"),
    ]
    return scene, actions


def run_demo(rrd: str | Path = DEFAULT_RRD, methods: tuple[str, ...] = METHODS) -> dict:
    """Build, extract with each method, record; the JSON-ready report."""
    scene, actions = demo_scene()
    nlp = build_nlp(scene, actions)
    results = {}
    first = None
    runs = {m: _method(m) for m in methods}
    model_seconds = _load_model(nlp) if any(isinstance(r, tuple) and is_gnn(r[0]) for r in runs.values()) else None
    for method, run in runs.items():
        if isinstance(run, FnlpError):
            results[method] = {"unavailable": str(run)}
            continue
        name, options = run
        start = time.perf_counter()
        try:
            conflicts = find_conflicts(nlp, method=name, **options)
        except FnlpError as err:  # e.g. no shipped GNN model in this checkout
            results[method] = {"unavailable": str(err)}
            continue
        seconds, solves = time.perf_counter() - start, conflicts.stats.solves
        if is_gnn(name):  # the GNN reads z⁰, whose reach column was solved when the plan was built
            seconds += nlp.meta["feature_cost"]["seconds"]
            solves += nlp.meta["feature_cost"]["solves"]
        results[method] = {"solves": solves, "seconds": seconds}
        if first is None and conflicts:
            first = conflicts[0]
        if conflicts and first is not None and conflicts[0].variables != first.variables:
            results[method]["note"] = "found a different minimal conflict"
    report: dict = {
        "plan": [str(a) for a in actions],
        "nlp": {"variables": len(nlp), "constraints": len(nlp.constraints)},
    }
    if all("unavailable" in r for r in results.values()):
        raise FnlpError("no method could run: " + "; ".join(f"{m}: {r['unavailable']}" for m, r in results.items()))
    report["feasible"] = first is None
    if first is not None:
        solved = nlp.solve(first.variables)
        from manip_factors.viz import record

        path = record(rrd, scene, actions, nlp, [first], values=nlp.solve().values)
        report["conflict"] = {
            "headline": headline(nlp, first),
            "text": describe_conflict(nlp, first),
            "variables": [nlp.variables[k].name for k in nlp.keys if k in first.variables],
            "constraints": [nlp.constraints[i].name for i in sorted(first.constraints)],
            "by_step": conflict_by_step(nlp, first),
            "worst_constraint": nlp.constraints[solved.worst_constraint].name,
        }
        report["recording"] = str(path)
    report["methods"] = results
    if model_seconds is not None:
        report["model_load_seconds"] = model_seconds
        report["feature_cost"] = nlp.meta["feature_cost"]
    return report


def _method(spec: str) -> tuple[str, dict] | FnlpError:
    """`find_conflicts`' method and options for one of the demo's methods, or why it cannot run (an unknown name,
    an extra missing), which its row reports."""
    try:
        return method_spec(spec)
    except FnlpError as err:
        return err


def _load_model(nlp: FactoredNLP) -> float | None:
    """Load and warm up the shipped GNN before any method is timed; its seconds (once per process), or None without it.

    Otherwise torch's import and the first forward pass (about 1.4 s) would be charged to the first GNN method.
    """
    try:
        from gnn.method import prepare_model

        return prepare_model(None, nlp)[1]
    except FnlpError:  # no shipped model in this checkout: the GNN methods report it themselves
        return None


def _relative(base: float, seconds: float) -> str:
    """'2.1x faster than' or '3.4x slower than': a ratio a reader takes in at a glance."""
    return f"{base / seconds:.1f}x faster than" if seconds <= base else f"{seconds / base:.1f}x slower than"


def _text(report: dict) -> str:
    lines = ["plan:"] + [f"  {i}. {a}" for i, a in enumerate(report["plan"], 1)]
    lines.append(f"Factored-NLP: {report['nlp']['variables']} variables, {report['nlp']['constraints']} constraints")
    if report["feasible"]:
        lines.append("the plan is feasible")
        return "\n".join(lines)
    c = report["conflict"]
    lines += ["", "INFEASIBLE — " + c["headline"], c["text"], ""]
    base = report["methods"].get("quickxplain")
    for method, r in report["methods"].items():
        if "unavailable" in r:
            lines.append(f"{method:>12}: unavailable ({r['unavailable']})")
            continue
        rel = f"  ({_relative(base['seconds'], r['seconds'])} quickxplain)" if base and method != "quickxplain" else ""
        lines.append(f"{method:>12}: {r['solves']:4d} NLPs solved, {r['seconds'] * 1e3:8.1f} ms{rel}")
    if "model_load_seconds" in report:
        lines.append(
            f"{'':>12}  (the GNN's model load and warm-up, {report['model_load_seconds'] * 1e3:.0f} ms, is paid once "
            "per process and counted in no method; the GNN's rows include the "
            f"{report['feature_cost']['solves']} small NLPs of z⁰'s reach column, "
            f"{report['feature_cost']['seconds'] * 1e3:.0f} ms)"
        )
    lines.append(f"\nrecording: {report['recording']}  (open with: {script_command('rerun')} {report['recording']})")
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    progress("fnlp demo: building and solving the demo scene ...")
    report = run_demo(args.rrd, tuple(split_methods(args.methods)))
    emit(args, report, _text(report))
    return 0


def add_parser(subparsers) -> None:
    """Register `fnlp demo`."""
    p = subparsers.add_parser("demo", help="find and explain the conflict of a built-in infeasible manipulation plan")
    p.add_argument("--rrd", default=DEFAULT_RRD, help="where to write the Rerun recording")
    p.add_argument(
        "--methods",
        default=",".join(METHODS),
        help="comma-separated extraction methods to compare, as fnlp bench names them "
        "(a GNN method with options: gnn[reduce=quickxplain])",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd)
