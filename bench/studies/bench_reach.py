"""Does the reach error (manip_factors.reach) tell infeasible robots from feasible ones better than z⁰'s start error?

On a labelled set, for every robot variable at a keyframe where it picks or releases a block: the AUC of each
error for "this variable is infeasible" (label 0), the share of feasible and infeasible variables whose error
exceeds a threshold, and the seconds of the reach errors against those of building the NLPs (what wiring them
into the builder would add to a build), in one process. The clear reach error is the reach error of the same
small NLP with the arm and the block kept clear of the tables and resting objects (`reach_errors(clear=True)`).

    python bench/studies/bench_reach.py DATA_DIR/train_test_mc10 [--limit N] [--json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from gnn.dataset import load_dataset
from gnn.evaluate import ranking_auc
from gtsam_fnlp.records import GraphRecord
from manip_factors.actions import Action, simulate
from manip_factors.builder import build_nlp
from manip_factors.reach import REACHED, reach_errors, switched
from manip_factors.robot import Robot
from manip_factors.scene import Scene
from manip_factors.warmstart import plan_start

THRESHOLD = REACHED  # an LM error above this misses the target


def robot_errors(rec: GraphRecord, clear: bool = False) -> tuple[list[tuple[int, float, float]], float]:
    """(variable index, start error, reach error) of each robot variable of `rec` at a pick or release, and the
    seconds its reach errors took; with `clear`, the reach error clear of the fixed bodies."""
    scene, actions = plan_of(rec)
    frames = simulate(scene, actions)
    robots = {r.name: Robot(r.pose3) for r in scene.robots}
    poses, starts = plan_start(scene, frames, robots)  # the builder's warm start again (not timed)
    t0 = time.perf_counter()
    errors = reach_errors(scene, frames, poses, robots, starts, clear=clear)
    seconds = time.perf_counter() - t0
    steps, entities = rec.meta["steps"], rec.meta["entities"]
    out = [
        (i, starts[steps[i]][entities[i]][1], errors[steps[i]][entities[i]])
        for i, kind in enumerate(rec.variable_kinds)
        if kind == "robot_q" and switched(frames, steps[i], entities[i])
    ]
    return out, seconds


def plan_of(rec: GraphRecord) -> tuple[Scene, list[Action]]:
    """The scene and actions a manipulation record was built from."""
    spec = rec.meta["builder"]["spec"]
    return Scene.from_dict(spec["scene"]), [Action.from_dict(a) for a in spec["actions"]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--limit", type=int, default=0, help="the first N records (0: all)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    records = load_dataset(args.data)
    records = records[: args.limit] if args.limit else records
    start, reach, clear, infeasible = [], [], [], []
    build_s = reach_s = clear_s = 0.0
    for rec in records:
        t0 = time.perf_counter()
        build_nlp(*plan_of(rec))
        build_s += time.perf_counter() - t0
        rows, seconds = robot_errors(rec)
        reach_s += seconds
        clear_rows, seconds = robot_errors(rec, clear=True)
        clear_s += seconds
        for (i, s, e), (_, _, c) in zip(rows, clear_rows):
            start.append(s)
            reach.append(e)
            clear.append(c)
            infeasible.append(rec.labels[i] < 0.5)
    start_e, reach_e, clear_e = np.array(start), np.array(reach), np.array(clear)
    inf = np.array(infeasible, dtype=bool)
    doc = {
        "data": args.data,
        "records": len(records),
        "variables": int(inf.size),
        "infeasible": int(inf.sum()),
        "threshold": THRESHOLD,
        "reach_seconds_over_build": reach_s / build_s if build_s else None,
        "clear_reach_seconds_over_build": clear_s / build_s if build_s else None,
    }
    for name, e in (("start_error", start_e), ("reach_error", reach_e), ("clear_reach_error", clear_e)):
        doc[name] = {
            "auc": ranking_auc(-e, inf),  # a larger error ranks a variable as more likely infeasible
            "feasible_over_threshold": float(np.mean(e[~inf] > THRESHOLD)) if (~inf).any() else None,
            "infeasible_over_threshold": float(np.mean(e[inf] > THRESHOLD)) if inf.any() else None,
        }
    if args.json:
        print(json.dumps(doc, indent=1))
        return
    print(
        f"{args.data}: {doc['variables']} robot variables at a pick or release ({doc['infeasible']} infeasible), "
        f"reach errors cost {doc['reach_seconds_over_build']:.2f}x the builds, clear ones "
        f"{doc['clear_reach_seconds_over_build']:.2f}x"
    )
    for name in ("start_error", "reach_error", "clear_reach_error"):
        d = doc[name]
        print(
            f"  {name:17} AUC {d['auc']:.3f}  over {THRESHOLD:g}: feasible {d['feasible_over_threshold']:.3f}, "
            f"infeasible {d['infeasible_over_threshold']:.3f}"
        )


if __name__ == "__main__":
    main()
