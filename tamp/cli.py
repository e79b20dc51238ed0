"""`fnlp plan`: plan a goal in a scene with the conflict-driven loop, and report what each component cost."""

from __future__ import annotations

import argparse
from pathlib import Path

from gtsam_fnlp.cli import emit, log
from gtsam_fnlp.errors import FnlpError
from manip_factors.scene import Scene
from tamp.loop import PlanResult, plan_with_conflicts
from tamp.pddl import parse_goal

METHODS = ("gnn-e", "gnn", "expert", "quickxplain")


def load_scene(spec: str) -> Scene:
    """A scene file (JSON, `Scene.save`), "demo" (the `fnlp demo` scene), or SETTING:SEED (`fnlp generate`'s)."""
    if spec == "demo":
        from manip_factors.demo import demo_scene

        return demo_scene()[0]
    if ":" in spec and not Path(spec).exists():
        from manip_factors.generate import random_problem

        name, seed = spec.split(":", 1)
        try:
            return random_problem(name, int(seed))[0]
        except (KeyError, ValueError) as err:
            raise FnlpError(f"--scene {spec!r}: {err}") from err
    try:
        return Scene.load(spec)
    except OSError as err:
        raise FnlpError(f"--scene {spec!r}: {err}") from err


def record(path: str, scene: Scene, result: PlanResult) -> list[str]:
    """Rerun recordings: the final plan's keyframes at its solution at `path`, each refuted plan's conflict beside it."""
    from manip_factors.viz import record as record_plan

    out = []
    base = Path(path)
    if result.nlp is not None and result.actions:
        out.append(str(record_plan(base, scene, result.actions, result.nlp, values=result.values)))
    for i, r in enumerate(result.refuted, 1):
        if r.nlp is not None:
            where = base.with_name(f"{base.stem}.refuted-{i}{base.suffix or '.rrd'}")
            out.append(str(record_plan(where, scene, r.actions, r.nlp, r.found)))
    return out


def _text(doc: dict) -> str:
    lines = [f"goal: {doc['goal']}   method: {doc['method']}   {doc['status']}: {doc['reason']}"]
    for i, r in enumerate(doc["refuted"], 1):
        lines.append(f"refuted plan {i}: {'; '.join(r['plan'])}")
        for c in r["conflicts"]:
            lines.append("  " + c.get("text", c["headline"]).replace("\n", "\n  "))
    if doc["plan"]:
        lines.append("plan:")
        lines += [f"  {i}. {a}" for i, a in enumerate(doc["plan"], 1)]
        s = doc["solution"]
        lines.append(
            f"NLP: {s['variables']} variables, {s['constraints']} constraints; worst constraint "
            f"{s['worst_constraint']} at {s['worst_score']:.2e} of its tolerance"
        )
    lines.append("component        calls   solves  seconds")
    for name, c in doc["components"].items():
        lines.append(f"{name:<15}{c['calls']:6d} {c['solves']:8d} {c['seconds']:8.2f}")
    lines.append(
        f"total {doc['seconds']:.2f} s"
        + (f"   recordings: {', '.join(doc['recordings'])}" if doc["recordings"] else "")
    )
    return "\n".join(lines)


def _cmd(args: argparse.Namespace) -> int:
    scene = load_scene(args.scene)
    goal = parse_goal(args.goal, scene)
    log(f"fnlp plan: {goal} with {args.method} ...")
    result = plan_with_conflicts(
        scene,
        goal,
        method=args.method,
        max_plans=args.max_plans,
        time_limit=args.time_limit,
        max_length=args.max_length,
        keep_nlps=bool(args.rrd),
        seed=args.seed,
        progress=log,
    )
    doc = {"goal": str(goal), "method": args.method, "seed": args.seed, **result.to_dict()}
    doc["recordings"] = record(args.rrd, scene, result) if args.rrd else []
    emit(args, doc, _text(doc))
    return 0


def add_parser(subparsers) -> None:
    """Register `fnlp plan`."""
    p = subparsers.add_parser(
        "plan", help="plan a goal with the conflict-driven loop (symbolic plans refuted by their minimal conflicts)"
    )
    p.add_argument(
        "--scene", required=True, help="a scene JSON file (Scene.save), 'demo', or SETTING:SEED (e.g. blocks:3)"
    )
    p.add_argument("--goal", required=True, help='e.g. "on b1 b2, on b2 b3" (blocks on blocks or tables)')
    p.add_argument(
        "--method",
        default="gnn-e",
        help=f"conflict extraction: {', '.join(METHODS)}, deletion, or a GNN method with options "
        "(gnn[reduce=expert,calibrated=true]), as fnlp bench names them",
    )
    p.add_argument("--max-plans", type=int, default=50, help="stop after this many refuted plans")
    p.add_argument(
        "--time-limit", type=float, default=None, help="stop after this many seconds (checked between components)"
    )
    p.add_argument("--max-length", type=int, default=None, help="longest plan the planner considers (default: any)")
    p.add_argument("--seed", type=int, default=0, help="the seed of the solver's restarts (SolverConfig.seed)")
    p.add_argument("--rrd", default=None, help="write Rerun recordings: the final plan here, refuted plans beside it")
    p.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    p.set_defaults(func=_cmd)
