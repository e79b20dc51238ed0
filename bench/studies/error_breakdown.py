"""Where a model's wrong calls lie on a labelled manipulation set, and what the reach error could still correct.

Per semantic class of z⁰ (`manip_factors.features.CLASSES`): the feasible variables the model calls infeasible at
δ (all, and those in feasible plans) and the infeasible ones it calls feasible. Then the headroom of a reach-error
column (`manip_factors.reach`): of the false "infeasible" robots at a pick or release, how many have a start error
over the threshold but a reach error under it, the one pattern that column tells apart. One process, no training.

    python bench/studies/error_breakdown.py DATA_DIR/train_tail_mc10 [--model M] [--delta 0.5] [--limit N] [--json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from bench_reach import THRESHOLD, robot_errors

from gnn.cli import DEFAULT_MODEL
from gnn.dataset import load_dataset
from gnn.predict import load_model, predict
from manip_factors.features import CLASSES


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--model", default=str(DEFAULT_MODEL))
    ap.add_argument("--delta", type=float, default=0.5, help="threshold on p(feasible), as fnlp evaluate's")
    ap.add_argument("--limit", type=int, default=0, help="the first N records (0: all)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    records = load_dataset(args.data)
    records = records[: args.limit] if args.limit else records
    p = np.concatenate(predict(load_model(args.model), records))
    y = np.concatenate([r.labels for r in records]) > 0.5
    cls = np.concatenate([r.features[:, : len(CLASSES)].argmax(1) for r in records])
    in_feasible_plan = np.concatenate([np.full(r.num_variables, not r.conflicts) for r in records])
    false_inf, false_feas = (p < args.delta) & y, (p >= args.delta) & ~y
    doc = {
        "data": args.data,
        "model": args.model,
        "delta": args.delta,
        "records": len(records),
        "feasible_plans": int(sum(not r.conflicts for r in records)),
        "variables": int(y.size),
        "infeasible": int((~y).sum()),
        "false_infeasible": int(false_inf.sum()),
        "false_feasible": int(false_feas.sum()),
        "false_infeasible_in_feasible_plans": int((false_inf & in_feasible_plan).sum()),
        "classes": {},
    }
    for c, name in enumerate(CLASSES):
        m = cls == c
        doc["classes"][name] = {
            "feasible": int((m & y).sum()),
            "false_infeasible": int((m & false_inf).sum()),
            "false_infeasible_in_feasible_plans": int((m & false_inf & in_feasible_plan).sum()),
            "infeasible": int((m & ~y).sum()),
            "false_feasible": int((m & false_feas).sum()),
        }
    offsets = np.cumsum([0] + [r.num_variables for r in records])
    robots = fixable = 0
    for rec, off in zip(records, offsets):
        for i, start, reach in robot_errors(rec)[0]:
            if false_inf[off + i]:
                robots += 1
                fixable += start > THRESHOLD >= reach
    doc["reach"] = {
        "threshold": THRESHOLD,
        "false_infeasible_robots_at_a_switch": robots,
        "start_over_reach_under": fixable,
    }
    if args.json:
        print(json.dumps(doc, indent=1))
        return
    print(
        f"{args.data}: {doc['records']} plans ({doc['feasible_plans']} feasible), {doc['variables']} variables "
        f"({doc['infeasible']} infeasible); at δ = {args.delta}: {doc['false_infeasible']} false infeasible "
        f"({doc['false_infeasible_in_feasible_plans']} in feasible plans), {doc['false_feasible']} false feasible"
    )
    print(
        f"  {'class':10} {'false inf.':>10} {'in feas. plans':>14} {'of feasible':>11} {'false feas.':>11} {'of infeas.':>10}"
    )
    for name, d in doc["classes"].items():
        print(
            f"  {name:10} {d['false_infeasible']:>10} {d['false_infeasible_in_feasible_plans']:>14} "
            f"{d['feasible']:>11} {d['false_feasible']:>11} {d['infeasible']:>10}"
        )
    r = doc["reach"]
    print(
        f"  false infeasible robots at a pick or release: {r['false_infeasible_robots_at_a_switch']}, of which start "
        f"error > {THRESHOLD:g} >= reach error (what a reach column could correct): {r['start_over_reach_under']}"
    )


if __name__ == "__main__":
    main()
