"""How many starts does the probe need per keyframe? `find_conflicts(method="gnn")` with the probe uncapped and capped.

Alg. 1 hands a set of most of a plan to the probe (`SolverConfig.policy.probe`, manipulation's `grown_search`)
before it would reduce it. The probe grows the set keyframe by keyframe, and a keyframe gets one start per discrete
choice (robots kept, grasps and holds turned), each a solve of the whole prefix. Each plan is extracted twice, the
order alternating: once with every start (recorded: at which start each keyframe solved, or how many it tried when
none did) and once with the shipped probe, capped at `search.PROBE_STARTS`. Reports the histograms, and per plan
both answers, seconds and solves.

    python bench/studies/bench_probe_starts.py --settings actions robots blocks --n 12 --seed 9900000 --large 10
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # bench_large, the suite's large plans

from bench_large import large_plan

from gtsam_fnlp import FactoredNLP, find_conflicts
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.solver import SearchSolve
from manip_factors.builder import build_nlp
from manip_factors.generate import random_problem
from manip_factors.search import PROBE_STARTS, keyframe_search


class RecordingProbe:
    """The probe with every start, recording each keyframe's solves: (starts tried, whether the last one solved)."""

    def __init__(self) -> None:
        self.keyframes: list[tuple[int, bool]] = []

    def __call__(self, nlp: FactoredNLP, keys: Any, solve: SearchSolve) -> bool:
        last: int | None = None  # the size of the prefix solved last: the probe grows its prefixes one by one

        def recorded(subset: Any, start: Any, fresh: bool = False) -> Any:
            nonlocal last
            found = solve(subset, start, fresh)
            if last == len(subset):  # one more start of the same prefix
                tried, _ = self.keyframes[-1]
                self.keyframes[-1] = (tried + 1, found is not None)
            else:
                self.keyframes.append((1, found is not None))
            last = len(subset)
            return found

        return keyframe_search(nlp, keys, recorded, thorough=False)


def extract(nlp: FactoredNLP) -> dict[str, Any]:
    start = time.perf_counter()
    try:
        found = find_conflicts(nlp, method="gnn")
        answer = "feasible" if found.feasible else f"conflict of {len(found[0].variables)}"
        solves = found.stats.solves
    except FnlpError as err:
        answer, solves = type(err).__name__, None
    return {"answer": answer, "seconds": round(time.perf_counter() - start, 2), "solves": solves}


def one(name: str, plan: tuple[Any, Any], uncapped_first: bool) -> tuple[dict[str, Any], list[tuple[int, bool]]]:
    """Both ways on one plan, each on an NLP of its own (no cache carried over but the arm's kinematics memo)."""
    probe = RecordingProbe()
    row: dict[str, Any] = {"plan": name}
    for way in ("uncapped", "capped") if uncapped_first else ("capped", "uncapped"):
        nlp = build_nlp(*plan)
        if way == "uncapped":
            nlp.config = nlp.config.replace(policy={"probe": probe})
        row["variables"], row[way] = len(nlp), extract(nlp)
    return row, probe.keyframes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", nargs="*", default=["actions", "robots", "blocks"])
    ap.add_argument("--n", type=int, default=12, help="plans per setting")
    ap.add_argument("--seed", type=int, default=9900000)
    ap.add_argument("--large", type=int, default=10, help="bench_large.py's plans 1..N too")
    ap.add_argument("--json", type=Path, help="write the rows and histograms here")
    args = ap.parse_args()
    plans = [
        (f"{s} {args.seed + i}", lambda s=s, i=i: random_problem(s, args.seed + i))
        for s in args.settings
        for i in range(args.n)
    ]
    plans += [(f"large {k}", lambda k=k: large_plan(k)) for k in range(1, args.large + 1)]
    rows, solved_at, unsolved = [], Counter(), Counter()
    for n, (name, make) in enumerate(plans):
        row, keyframes = one(name, make(), uncapped_first=n % 2 == 0)
        for tried, ok in keyframes:
            (solved_at if ok else unsolved)[tried] += 1
        rows.append(row)
        print(f"[{n + 1}/{len(plans)}] {json.dumps(row)}", file=sys.stderr, flush=True)
    same = sum(r["uncapped"]["answer"] == r["capped"]["answer"] for r in rows)
    total = {w: sum(r[w]["seconds"] for r in rows) for w in ("uncapped", "capped")}
    print(f"probe keyframes solved at start k: {dict(sorted(solved_at.items()))}")
    print(f"probe keyframes no start solved, by starts tried: {dict(sorted(unsolved.items()))}")
    print(
        f"cap {PROBE_STARTS}: same answer on {same}/{len(rows)} plans; seconds uncapped {total['uncapped']:.1f}, "
        f"capped {total['capped']:.1f}"
    )
    for r in rows:
        if (r["uncapped"]["answer"], r["uncapped"]["solves"]) != (r["capped"]["answer"], r["capped"]["solves"]):
            print(f"  {r['plan']}: uncapped {r['uncapped']}, capped {r['capped']}")
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "solved_at": solved_at, "unsolved": unsolved}, indent=1))


if __name__ == "__main__":
    main()
