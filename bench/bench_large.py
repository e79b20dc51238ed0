"""Plans larger than any setting: does `find_conflicts` answer each within a time limit?

Each plan has 4 robots, 6 blocks, 4 tables and 12-14 steps (`LARGE`, drawn by `random_scene` and
`random_sequence` from its seed). Every plan runs in a process of its own, ended at `--limit` seconds, so one
slow plan does not hold up the rest. Reports per plan its size, the build's seconds, the answer (feasible, a
verified conflict of k variables, unsettled, or out of time) and the extraction's seconds and solves.

    python bench/bench_large.py [--n 10] [--seed 1] [--method gnn[key=value,...]] [--reduce quickxplain] [--limit 60] [--json]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from queue import Empty
from typing import Any

import numpy as np

from manip_factors.actions import Action
from manip_factors.generate import Setting, random_scene, random_sequence
from manip_factors.scene import Scene

LARGE = Setting("large", blocks=6, robots=4, tables=4, min_length=12, max_length=14)


def large_plan(seed: int) -> tuple[Scene, list[Action]]:
    """The scene and plan of large plan `seed`."""
    rng = np.random.default_rng([seed, sum(map(ord, LARGE.name))])
    scene = random_scene(LARGE, rng, seed=seed)
    return scene, random_sequence(scene, int(rng.integers(LARGE.min_length, LARGE.max_length + 1)), rng)


def _plan(seed: int, method: str, options: dict[str, Any], out: Any) -> None:
    from gtsam_fnlp import FeasibilityOracle, find_conflicts
    from gtsam_fnlp.errors import FnlpError
    from manip_factors.builder import build_nlp

    scene, actions = large_plan(seed)
    start = time.perf_counter()
    nlp = build_nlp(scene, actions)
    row: dict[str, Any] = {
        "seed": seed,
        "steps": len(actions),
        "variables": len(nlp),
        "constraints": len(nlp.constraints),
        "build_seconds": time.perf_counter() - start,
    }
    out.put(row)  # what is known before the extraction, should it run out of time
    oracle = FeasibilityOracle(nlp, screen=True)
    start = time.perf_counter()
    try:
        found = find_conflicts(nlp, method=method, oracle=oracle, **options)
        row["answer"] = "feasible" if found.feasible else f"conflict of {len(found[0].variables)} variables"
    except FnlpError as err:
        row["answer"] = type(err).__name__
    row.update(seconds=time.perf_counter() - start, solves=oracle.solves)
    out.put(row)


def run(n: int, seed: int, method: str, options: dict[str, Any], limit: float) -> list[dict[str, Any]]:
    rows = []
    for s in range(seed, seed + n):
        queue: mp.Queue = mp.Queue()
        worker = mp.Process(target=_plan, args=(s, method, options, queue))
        worker.start()
        worker.join(limit)
        row: dict[str, Any] = {"seed": s}
        while True:  # the last row the plan's process sent
            try:
                row = queue.get(timeout=0.5)
            except Empty:
                break
        if worker.is_alive():
            worker.terminate()
            worker.join()
            row.update(answer=f"no answer within {limit:g} s", seconds=None, solves=None)
        rows.append(row)
        print(f"[large {s - seed + 1}/{n}] {row}", file=sys.stderr, flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--method", default="gnn", help="a method, or NAME[key=value,...] with its options")
    ap.add_argument("--reduce", help="the method's reducer, where it takes one (e.g. quickxplain, deletion)")
    ap.add_argument("--limit", type=float, default=60.0, help="seconds each plan may take, build included")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    from gtsam_fnlp.registry import parse_method

    method, options = parse_method(args.method)
    if args.reduce:
        options["reduce"] = args.reduce
    rows = run(args.n, args.seed, method, options, args.limit)
    answered = [r for r in rows if r.get("seconds") is not None]
    summary = {
        "method": args.method,
        **options,
        "limit": args.limit,
        "plans": len(rows),
        "answered": len(answered),
        "max_seconds": max((r["seconds"] + r["build_seconds"] for r in answered), default=None),
        "rows": rows,
    }
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        print(
            f"{summary['answered']} of {summary['plans']} plans answered within {args.limit:g} s "
            f"({args.method}{', ' + args.reduce if args.reduce else ''}); slowest answer "
            f"{summary['max_seconds'] if summary['max_seconds'] is None else round(summary['max_seconds'], 1)} s"
        )
        for r in rows:
            print(
                f"  seed {r['seed']}: {r.get('variables', '?')} variables, {r['answer']}"
                + (f", {r['seconds']:.1f} s, {r['solves']} solves" if r.get("seconds") is not None else "")
            )


if __name__ == "__main__":
    main()
