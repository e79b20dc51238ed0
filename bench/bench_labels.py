"""How trustworthy are the labels? Label NLPs as `fnlp generate` does, then attack each conflict.

A labelled conflict is *fake* when an independent, stronger search finds G[C] feasible after
all: LM with 40 restarts from another seed, or LM on C started from a fresh full solve of each
one-smaller subset C \\ {v} (a start that already satisfies everything but v's constraints),
or (with --local) 20 local restarts from another seed (`SolverConfig.restarts.hops`).
Feasible answers are certified by the criterion, so a fake conflict is a proven labelling
error; a conflict that survives is infeasible as far as LM can tell. Also reports the share of
whole plans the default solve calls infeasible that the 40-restart solve finds feasible.

    python bench/bench_labels.py --setting train --n 8 --seed 5000 --max-conflicts 3 --json
    python bench/bench_labels.py --data DATA_DIR/train_test --local --json     # the labels of a dataset
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import gtsam

from gtsam_fnlp import FactoredNLP
from gtsam_fnlp.solver import RestartConfig, SolverConfig, solve, solve_component
from manip_factors.builder import build_nlp
from manip_factors.datagen import label_nlp
from manip_factors.generate import random_problem

CHECK = SolverConfig(seed=777, restarts=RestartConfig(count=40))
LOCAL_CHECK = SolverConfig(seed=777, restarts=RestartConfig(count=20, hops=1, cycle=3))


def fake(nlp: FactoredNLP, conflict: frozenset[int], local: bool = False) -> bool:
    """True when the independent search (with `local`, local restarts too) proves G[conflict] feasible.

    Every solve of the attack uses GTSAM's fixed-factor LM damping, whatever the labeller's, so an
    attack on labels made with other LM settings is the same attack.
    """
    keys = sorted(conflict)
    if solve(nlp, keys, CHECK).feasible or (local and solve(nlp, keys, LOCAL_CHECK).feasible):
        return True
    subsets = nlp.config.replace(lm={"adaptive_lambda": False, "diagonal_damping": False})
    for v in keys:
        rest = solve(nlp, [k for k in keys if k != v], subsets)
        if rest.feasible:
            start = gtsam.Values(nlp.values)
            start.update(rest.values)
            if solve_component(nlp, keys, subsets.replace(restarts={"count": 0}), start).feasible:
                return True
    return False


def run(setting: str, n: int, seed: int, max_conflicts: int, local: bool = False) -> dict:
    rows = []
    for i in range(n):
        scene, actions = random_problem(setting, seed + i)
        nlp = build_nlp(scene, actions)
        plan_feasible = nlp.solve().feasible
        plan_strong = plan_feasible or solve(nlp, None, CHECK).feasible
        start = time.perf_counter()
        found, oracle = label_nlp(nlp, max_conflicts)
        seconds = time.perf_counter() - start
        fakes = [fake(nlp, c, local) for c, _ in found]
        rows.append(
            {
                "seed": seed + i,
                "variables": len(nlp),
                "plan_feasible": plan_feasible,
                "plan_strong_feasible": plan_strong,
                "conflicts": len(found),
                "fake": sum(fakes),
                "sizes": [len(c) for c, _ in found],
                "solves": oracle.solves,
                "seconds": round(seconds, 2),
            }
        )
        print(f"[{setting} {i + 1}/{n}] {rows[-1]}", file=sys.stderr, flush=True)
    conflicts = sum(r["conflicts"] for r in rows)
    return {
        "setting": setting,
        "n": n,
        "seed": seed,
        "max_conflicts": max_conflicts,
        "plans_infeasible_default": sum(not r["plan_feasible"] for r in rows),
        "plans_false_infeasible": sum(r["plan_strong_feasible"] and not r["plan_feasible"] for r in rows),
        "conflicts": conflicts,
        "fake_conflicts": sum(r["fake"] for r in rows),
        "fake_share": sum(r["fake"] for r in rows) / conflicts if conflicts else None,
        "solves_per_nlp": sum(r["solves"] for r in rows) / n,
        "seconds_per_nlp": sum(r["seconds"] for r in rows) / n,
        "rows": rows,
    }


def attack_dataset(folder: str, limit: int = 0, local: bool = False, plans: bool = False) -> dict:
    """The attack on the labelled conflicts of an existing dataset (no relabelling): fake share by position and size.

    With `plans`, each whole plan labelled infeasible is also solved with 20 local restarts: one
    found feasible is an NLP whose every label is wrong.
    """
    from gnn.dataset import load_dataset
    from gtsam_fnlp.io import rebuild_record as rebuild

    records = load_dataset(folder, allow_partial=True)
    records = [r for r in records if r.conflicts][: limit or None]
    rows, feasible_plans = [], []
    for r in records:
        nlp = rebuild(r)
        for position, c in enumerate(r.conflicts):
            rows.append(
                {
                    "seed": r.meta.get("seed"),
                    "position": position,
                    "size": len(c),
                    "fake": fake(nlp, frozenset(nlp.keys[i] for i in c), local),
                }
            )
            print(f"[attack] {rows[-1]}", file=sys.stderr, flush=True)
        if plans and solve(nlp, None, LOCAL_CHECK).feasible:
            feasible_plans.append(r.meta.get("seed"))
            print(f"[plans] {r.meta.get('seed')}: feasible after all", file=sys.stderr, flush=True)
    share = lambda rs: sum(x["fake"] for x in rs) / len(rs) if rs else None  # noqa: E731
    return {
        "plans_feasible_after_all": feasible_plans if plans else None,
        "data": folder,
        "local": local,
        "nlps": len(records),
        "conflicts": len(rows),
        "fake_conflicts": sum(x["fake"] for x in rows),
        "fake_share": share(rows),
        "fake_share_by_position": {
            p: share([x for x in rows if x["position"] == p]) for p in sorted({x["position"] for x in rows})
        },
        "fake_share_size_le_8": share([x for x in rows if x["size"] <= 8]),
        "fake_share_size_gt_8": share([x for x in rows if x["size"] > 8]),
        "rows": rows,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setting", default="train")
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--max-conflicts", type=int, default=3)
    ap.add_argument("--data", default=None, help="attack the labels of this dataset instead of labelling afresh")
    ap.add_argument("--limit", type=int, default=0, help="with --data: the first N infeasible NLPs (0: all)")
    ap.add_argument("--local", action="store_true", help="attack with 20 local restarts as well")
    ap.add_argument("--plans", action="store_true", help="with --data: also solve each infeasible-labelled whole plan")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    out = (
        attack_dataset(args.data, args.limit, args.local, args.plans)
        if args.data
        else run(args.setting, args.n, args.seed, args.max_conflicts, args.local)
    )
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        print({k: v for k, v in out.items() if k != "rows"})


if __name__ == "__main__":
    main()
