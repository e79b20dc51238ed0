"""Manipulation NLPs on the oracle: solve time, iterations, infeasible share, false-infeasible rate.

For N random problems of a setting, one default oracle solve each; every NLP the default
oracle calls infeasible is solved again by a much stronger solver (10 restarts, 5x the
iterations). An NLP either run solves is feasible (its solution is the witness), so

    false-infeasible rate = (default says infeasible, strong found a witness) / (feasible NLPs)

is a lower bound on the oracle's true rate (feasible NLPs neither solver cracks are missed).
With --conflicts, also the size (variables) of one minimal conflict of each infeasible NLP.

    python bench/bench_manip.py --setting train --n 30 --seed 1000 [--conflicts --method expert] [--no-strong] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from gtsam_fnlp import LMConfig, RestartConfig, SolverConfig, find_conflicts
from manip_factors.builder import build_nlp
from manip_factors.generate import SETTINGS, random_problem

STRONG = SolverConfig(
    restarts=RestartConfig(count=10), lm=LMConfig(max_iterations=500, restart_iterations=150, stall_decrease=1e-4)
)


def median(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def run(
    setting: str, n: int, seed: int, conflicts: bool, strong: bool = True, method: str = "expert", prefix: int = 0
) -> dict:
    rows = []
    for i in range(n):
        scene, actions = random_problem(setting, seed + i)
        if prefix:
            actions = actions[:prefix]
        nlp = build_nlp(scene, actions)
        start = time.perf_counter()
        r = nlp.solve()
        seconds = time.perf_counter() - start
        row = {
            "seed": seed + i,
            "variables": len(nlp),
            "constraints": len(nlp.constraints),
            "length": len(actions),
            "feasible": r.feasible,
            "seconds": seconds,
            "iterations": r.iterations,
            "strong_feasible": r.feasible,
        }
        if not r.feasible:
            row["strong_feasible"] = nlp.solve(config=STRONG).feasible if strong else None
            if conflicts and not row["strong_feasible"]:
                found = find_conflicts(nlp, method=method)
                row["conflict_size"] = len(found[0].variables) if found else None
                row["conflict_solves"] = found.stats.solves
                row["conflict_seconds"] = found.stats.seconds
        rows.append(row)
        print(f"[{setting} {i + 1}/{n}] {row}", file=sys.stderr, flush=True)
    feasible = [r for r in rows if r["strong_feasible"] or r["feasible"]]
    false_inf = [r for r in feasible if not r["feasible"]]
    sizes = [r["conflict_size"] for r in rows if r.get("conflict_size")]
    return {
        "setting": setting,
        "prefix": prefix,
        "n": n,
        "seed": seed,
        "infeasible_share": 1 - len(feasible) / n,
        "false_infeasible": len(false_inf) if strong else None,
        "feasible": len(feasible),
        "false_infeasible_rate": len(false_inf) / len(feasible) if feasible and strong else None,
        "median_seconds_feasible": median([r["seconds"] for r in rows if r["feasible"]]),
        "median_iterations_feasible": median([r["iterations"] for r in rows if r["feasible"]]),
        "median_seconds_infeasible": median([r["seconds"] for r in rows if not r["feasible"]]),
        "median_iterations_infeasible": median([r["iterations"] for r in rows if not r["feasible"]]),
        "median_variables": median([r["variables"] for r in rows]),
        "conflict_sizes": sorted(sizes),
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setting", default="train", choices=sorted(SETTINGS))
    ap.add_argument("--n", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conflicts", action="store_true", help="also extract one conflict per infeasible NLP")
    ap.add_argument("--method", default="expert", help="the extraction method for --conflicts")
    ap.add_argument("--no-strong", action="store_true", help="skip the strong re-solve (no false-infeasible estimate)")
    ap.add_argument("--prefix", type=int, default=0, help="keep only the first K actions of each plan (0: all)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = run(args.setting, args.n, args.seed, args.conflicts, not args.no_strong, args.method, args.prefix)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        summary = {k: v for k, v in out.items() if k != "rows"}
        for k, v in summary.items():
            print(f"{k:>30}: {v}")


if __name__ == "__main__":
    main()
