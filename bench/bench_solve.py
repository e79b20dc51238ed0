"""One oracle solve of a manipulation NLP three ways in one process, interleaved per NLP.

- batched: as every solve runs it (a keyframe's Python terms in one packed factor, `gtsam_fnlp.batch`);
- per-term: the same constraints, one `CustomFactor` each (the same NLP without its terms);
- floor: GTSAM's built-in factors on the same topology (every variable a Pose3; a prior for each unary
  constraint, a chain of Betweens over the keys of each other one), LM for a fixed number of iterations.

Reports median seconds per solve (feasible and infeasible NLPs apart), median milliseconds per LM
iteration, the ratios per-term / batched and batched / floor, and whether both ways gave the same verdict.

    python bench/bench_solve.py --setting train --n 10 --seed 1000 [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP
from manip_factors.builder import build_nlp
from manip_factors.generate import SETTINGS, random_problem

FLOOR_ITERATIONS = 10


def per_term(nlp: FactoredNLP) -> FactoredNLP:
    """The same NLP solved with one factor per constraint (no terms to batch)."""
    return FactoredNLP(nlp.graph, nlp.values, list(nlp.variables.values()), nlp.constraints, nlp.config, nlp.meta)


def floor_graph(nlp: FactoredNLP, rng: np.random.Generator) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """Built-in factors on the NLP's topology, with random measurements and initial poses."""
    noise = gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
    graph = gtsam.NonlinearFactorGraph()
    for c in nlp.constraints:
        if len(c.keys) == 1:
            graph.add(gtsam.PriorFactorPose3(c.keys[0], gtsam.Pose3.Expmap(rng.normal(size=6) * 0.3), noise))
        for a, b in zip(c.keys, c.keys[1:]):
            graph.add(gtsam.BetweenFactorPose3(a, b, gtsam.Pose3.Expmap(rng.normal(size=6) * 0.3), noise))
    values = gtsam.Values()
    for k in nlp.keys:
        values.insert(k, gtsam.Pose3.Expmap(rng.normal(size=6) * 0.5))
    return graph, values


def floor_iteration_seconds(nlp: FactoredNLP, rng: np.random.Generator) -> float:
    graph, values = floor_graph(nlp, rng)
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(0.0)
    params.setErrorTol(0.0)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    start = time.perf_counter()
    for _ in range(FLOOR_ITERATIONS):
        optimizer.iterate()
    return (time.perf_counter() - start) / FLOOR_ITERATIONS


def timed_solve(nlp: FactoredNLP) -> dict:
    start = time.perf_counter()
    result = nlp.solve()
    seconds = time.perf_counter() - start
    return {
        "feasible": result.feasible,
        "seconds": seconds,
        "iterations": result.iterations,
        "ms_per_iteration": 1000 * seconds / result.iterations if result.iterations else None,
    }


def median(xs: list[float]) -> float | None:
    xs = [x for x in xs if x is not None]
    return statistics.median(xs) if xs else None


def run(setting: str, n: int, seed: int) -> dict:
    rows = []
    rng = np.random.default_rng(seed)
    for i in range(n):
        nlp = build_nlp(*random_problem(setting, seed + i))
        plain = per_term(nlp)
        ways = (
            {"per_term": timed_solve(plain), "batched": timed_solve(nlp)}
            if i % 2
            else {"batched": timed_solve(nlp), "per_term": timed_solve(plain)}
        )
        row = {
            "seed": seed + i,
            "variables": len(nlp),
            "constraints": len(nlp.constraints),
            **ways,
            "floor_ms_per_iteration": 1000 * floor_iteration_seconds(nlp, rng),
        }
        rows.append(row)
        print(
            f"[{setting} {i + 1}/{n}] seed {seed + i}: batched {ways['batched']['seconds']:.3f} s "
            f"({ways['batched']['iterations']} it), per-term {ways['per_term']['seconds']:.3f} s "
            f"({ways['per_term']['iterations']} it)",
            file=sys.stderr,
            flush=True,
        )

    def summary(way: str) -> dict:
        return {
            "median_seconds_feasible": median([r[way]["seconds"] for r in rows if r[way]["feasible"]]),
            "median_seconds_infeasible": median([r[way]["seconds"] for r in rows if not r[way]["feasible"]]),
            "median_ms_per_iteration": median([r[way]["ms_per_iteration"] for r in rows]),
            "iterations": sum(r[way]["iterations"] for r in rows),
            "seconds": sum(r[way]["seconds"] for r in rows),
        }

    out = {
        "setting": setting,
        "n": n,
        "seed": seed,
        "batched": summary("batched"),
        "per_term": summary("per_term"),
        "floor_median_ms_per_iteration": median([r["floor_ms_per_iteration"] for r in rows]),
        "same_verdict": sum(r["batched"]["feasible"] == r["per_term"]["feasible"] for r in rows),
    }
    b, p = out["batched"], out["per_term"]
    out["per_term_over_batched_seconds"] = p["seconds"] / b["seconds"]
    out["per_term_over_batched_ms_per_iteration"] = p["median_ms_per_iteration"] / b["median_ms_per_iteration"]
    out["batched_over_floor_ms_per_iteration"] = b["median_ms_per_iteration"] / out["floor_median_ms_per_iteration"]
    out["rows"] = rows
    return out


def report(out: dict) -> str:
    b, p = out["batched"], out["per_term"]

    def ms(x: float | None) -> str:
        return "-" if x is None else f"{1000 * x:.0f} ms"

    lines = [
        f"{out['setting']}, {out['n']} NLPs from seed {out['seed']} (same verdict: {out['same_verdict']}/{out['n']})",
        "| | per-term | batched | ratio |",
        "|---|---|---|---|",
        f"| median solve, feasible | {ms(p['median_seconds_feasible'])} | {ms(b['median_seconds_feasible'])} | "
        f"{(p['median_seconds_feasible'] or 0) / (b['median_seconds_feasible'] or 1):.2f} |",
        f"| median solve, infeasible | {ms(p['median_seconds_infeasible'])} | {ms(b['median_seconds_infeasible'])} | "
        f"{(p['median_seconds_infeasible'] or 0) / (b['median_seconds_infeasible'] or 1):.2f} |",
        f"| median ms per LM iteration | {p['median_ms_per_iteration']:.1f} | {b['median_ms_per_iteration']:.1f} | "
        f"{out['per_term_over_batched_ms_per_iteration']:.2f} |",
        f"| all solves | {p['seconds']:.2f} s, {p['iterations']} it | {b['seconds']:.2f} s, {b['iterations']} it | "
        f"{out['per_term_over_batched_seconds']:.2f} |",
        f"built-in floor: {out['floor_median_ms_per_iteration']:.1f} ms per iteration; "
        f"batched / floor = {out['batched_over_floor_ms_per_iteration']:.2f}",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--setting", choices=sorted(SETTINGS), default="train")
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", action="store_true", help="print the result as JSON (rows included)")
    args = ap.parse_args()
    out = run(args.setting, args.n, args.seed)
    print(json.dumps(out, indent=1) if args.json else report(out))


if __name__ == "__main__":
    main()
