"""How often extracted conflicts verify as minimal, on manipulation NLPs of a setting.

For each NLP: conflicts by `--method` (up to --max-conflicts), each checked with
`verify_conflict(..., witnesses=oracle)`: G[C] infeasible by a fresh solve, and every
one-smaller subgraph feasible by a fresh solve or by a stored solution of a solved superset.
LM is a local solver, so a "needless" variable means the extractor trusted a verdict a fresh
solve does not reproduce; this measures how often that happens.

    python bench/studies/bench_minimality.py --setting train --seeds 1001 1005 --method expert [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from gtsam_fnlp import FeasibilityOracle, find_conflicts, verify_conflict
from manip_factors.builder import build_nlp
from manip_factors.generate import SETTINGS, random_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setting", default="tiny", choices=sorted(SETTINGS))
    ap.add_argument("--seeds", type=int, nargs=2, default=(10, 30), metavar=("FIRST", "STOP"))
    ap.add_argument("--method", default="expert")
    ap.add_argument("--max-conflicts", type=int, default=2)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = []
    for seed in range(*args.seeds):
        nlp = build_nlp(*random_problem(args.setting, seed))
        oracle = FeasibilityOracle(nlp)
        start = time.perf_counter()
        found = find_conflicts(nlp, method=args.method, max_conflicts=args.max_conflicts, oracle=oracle)
        for c in found:
            check = verify_conflict(nlp, c.variables, witnesses=oracle)
            rows.append(
                {
                    "seed": seed,
                    "size": len(c.variables),
                    "infeasible": check.infeasible,
                    "minimal": check.minimal,
                    "needless": [nlp.variables[k].name for k in check.needless],
                }
            )
            print(f"seed {seed}: {rows[-1]}", file=sys.stderr, flush=True)
        print(
            f"seed {seed}: {len(found)} conflict(s), {found.stats.solves} solves, {time.perf_counter() - start:.1f} s",
            file=sys.stderr,
            flush=True,
        )
    ok = sum(r["infeasible"] and r["minimal"] for r in rows)
    out = {
        "setting": args.setting,
        "seeds": list(args.seeds),
        "method": args.method,
        "conflicts": len(rows),
        "verified_minimal": ok,
        "rows": rows,
    }
    print(json.dumps(out, indent=1) if args.json else f"{ok}/{len(rows)} conflicts verified infeasible and minimal")


if __name__ == "__main__":
    main()
