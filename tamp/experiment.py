"""The paper's TAMP experiment (§VI-E): goals per setting, each planned with every conflict extractor.

    python -m tamp.experiment --settings blocks robots actions --goals 10 --seed 0 \\
        --methods gnn-e,gnn,expert,quickxplain --time-limit 120 --json out.json

Goal i of a setting is planned in scene `manip_factors.generate.random_problem(setting, seed·1000 + i)`
(the generator of that setting's data sets): even goals build a tower, odd ones rearrange blocks onto
other tables; +Actions goals also move the tower's base, so their plans are longer. Every method plans
every goal in one process, so their seconds compare. The table sums, over the goals, the seconds and
NLPs of the conflict-extraction component (the paper's figure), and gives the total planning time
and the goals solved. Each finished run is written to --json at once; Ctrl-C stops with what is done.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from gnn.presets import is_gnn, method_spec
from gtsam_fnlp.cli import log
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.files import atomic_write
from gtsam_fnlp.registry import split_methods
from manip_factors.generate import random_problem
from manip_factors.scene import Scene
from tamp.loop import plan_with_conflicts
from tamp.pddl import Goal

PAPER = {  # §VI-E: conflict extraction summed over 10 goals (seconds, NLPs)
    "actions": {"gnn-e": (8.33, 511), "expert": (24.2, 731)},
    "robots": {"gnn-e": (9.83, 603), "expert": (38.7, 1116)},
    "blocks": {"gnn-e": (63.9, 1979), "expert": (137.9, 2554)},
}


def make_goal(setting: str, scene: Scene, i: int, rng: np.random.Generator) -> Goal:
    """Goal i of a setting: a tower (even i) or a rearrangement (odd i) of the scene's blocks."""
    blocks = [b.name for b in scene.blocks]
    tables = [t.name for t in scene.tables]
    start = {b.name: b.table for b in scene.blocks}
    if i % 2 == 0:
        size = min(len(blocks), 3 if setting != "blocks" else 4)
        tower = [str(b) for b in rng.permutation(blocks)[:size]]
        on = [(tower[k], tower[k + 1]) for k in range(size - 1)]
        if setting == "actions":  # the base moves too: a longer plan
            base = tower[-1]
            on.append((base, str(rng.choice([t for t in tables if t != start[base]]))))
        return Goal(tuple(on))
    count = 3 if setting == "actions" else 2
    moved = [str(b) for b in rng.permutation(blocks)[:count]]
    return Goal(tuple((b, str(rng.choice([t for t in tables if t != start[b]]))) for b in moved))


def problems(setting: str, goals: int, seed: int) -> list[tuple[int, Scene, Goal]]:
    """(scene seed, scene, goal) for each goal of a setting."""
    out = []
    for i in range(goals):
        scene_seed = seed * 1000 + i
        scene = random_problem(setting, scene_seed)[0]
        rng = np.random.default_rng([seed, i, sum(map(ord, setting))])
        out.append((scene_seed, scene, make_goal(setting, scene, i, rng)))
    return out


def summarise(rows: list[dict]) -> dict:
    """Per setting and method: extraction seconds and NLPs, total seconds, goals solved / proved without plan."""
    table: dict = {}
    for r in rows:
        s = table.setdefault(r["setting"], {}).setdefault(
            r["method"],
            {
                "goals": 0,
                "solved": 0,
                "no_plan": 0,
                "limit": 0,
                "extraction_seconds": 0.0,
                "extraction_nlps": 0,
                "extractions": 0,
                "total_seconds": 0.0,
                "plans_tried": 0,
            },
        )
        s["goals"] += 1
        s["solved"] += r["status"] == "feasible"
        s["no_plan"] += r["status"] == "no_plan"
        s["limit"] += r["status"] == "limit"
        s["extraction_seconds"] += r["components"]["extraction"]["seconds"]
        s["extraction_nlps"] += r["components"]["extraction"]["solves"]
        s["extractions"] += r["components"]["extraction"]["calls"]
        s["total_seconds"] += r["seconds"]
        s["plans_tried"] += r["plans_tried"]
    return table


def table_text(table: dict) -> str:
    """The summary as a Markdown table, with the paper's figures where it gives them."""
    header = (
        "| setting | method | extraction s | extraction NLPs | s per extraction | total s | plans | solved | no plan "
        "| limit | paper (s, NLPs) |"
    )
    lines = [header, "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for setting, methods in table.items():
        for m, s in methods.items():
            paper = PAPER.get(setting, {}).get(m)
            lines.append(
                f"| {setting} | {m} | {s['extraction_seconds']:.1f} | {s['extraction_nlps']} | "
                f"{s['extraction_seconds'] / max(s['extractions'], 1):.2f} | {s['total_seconds']:.1f} | "
                f"{s['plans_tried']} | {s['solved']}/{s['goals']} | {s['no_plan']} | {s['limit']} | "
                f"{f'{paper[0]}, {paper[1]}' if paper else '—'} |"
            )
    return "\n".join(lines)


def run(
    settings: list[str],
    goals: int,
    seed: int,
    methods: list[str],
    time_limit: float,
    max_plans: int,
    out: Path | None,
    progress=print,
) -> dict:
    """Every goal of every setting with every method; the rows and the summary (written after each run)."""
    rows: list[dict] = []
    doc: dict = {
        "settings": settings,
        "goals": goals,
        "seed": seed,
        "methods": methods,
        "time_limit": time_limit,
        "max_plans": max_plans,
        "rows": rows,
        "complete": False,
    }

    def save() -> None:
        doc["summary"] = summarise(rows)
        if out is not None:
            atomic_write(out, json.dumps(doc, indent=1).encode())

    try:
        for setting in settings:
            for i, (scene_seed, scene, goal) in enumerate(problems(setting, goals, seed)):
                for method in methods:
                    clock = time.perf_counter()
                    result = plan_with_conflicts(
                        scene,
                        goal,
                        method=method,
                        max_plans=max_plans,
                        time_limit=time_limit,
                        progress=lambda line: progress(f"  {line}"),
                    )
                    row = {
                        "setting": setting,
                        "goal_index": i,
                        "scene_seed": scene_seed,
                        "goal": str(goal),
                        "method": method,
                        **result.to_dict(),
                    }
                    row["seconds"] = time.perf_counter() - clock
                    rows.append(row)
                    ext = result.components["extraction"]
                    progress(
                        f"{setting} goal {i + 1}/{goals} [{goal}] {method}: {result.status} after "
                        f"{row['plans_tried']} plan(s), extraction {ext.solves} NLPs {ext.seconds:.1f} s, "
                        f"total {row['seconds']:.1f} s"
                    )
                    save()
        doc["complete"] = True
    except KeyboardInterrupt:
        progress("interrupted: the table holds the runs finished so far")
    save()
    return doc


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tamp.experiment", description=__doc__.split("\n\n")[0])
    p.add_argument("--settings", nargs="+", default=["blocks", "robots", "actions"])
    p.add_argument("--goals", type=int, default=10, help="goals per setting")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--methods",
        default="gnn-e,gnn,expert,quickxplain",
        help="comma-separated, named as `fnlp bench` names them (a GNN method with options: gnn[narrow=true])",
    )
    p.add_argument("--time-limit", type=float, default=120.0, help="seconds per goal and method")
    p.add_argument("--max-plans", type=int, default=50, help="refuted plans per goal and method before giving up")
    p.add_argument("--json", type=Path, default=None, help="write the rows and the summary here (after every run)")
    args = p.parse_args(argv)
    methods = split_methods(args.methods)
    try:
        names = [method_spec(m)[0] for m in methods]
    except FnlpError as err:
        p.error(str(err))
    if any(is_gnn(name) for name in names):  # the model's load and warm-up is paid once, before any timing
        from gnn.method import prepare_model
        from manip_factors.builder import build_nlp

        scene, actions = random_problem(args.settings[0], 0)
        prepare_model(None, build_nlp(scene, actions))
    doc = run(args.settings, args.goals, args.seed, methods, args.time_limit, args.max_plans, args.json, log)
    print(table_text(doc["summary"]))
    return 0 if doc["complete"] else 130


if __name__ == "__main__":
    sys.exit(main())
