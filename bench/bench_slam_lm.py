"""The SLAM detector with and without a change to its cycle solves' LM settings, in one process.

Each case (a graph or its first `--poses` poses, planted wrong closures at `--rate`, a seed) is
detected both ways, the order alternating from case to case so that the load of this shared
machine falls on both alike. Reports seconds, solves, precision and recall each way, the speed-up,
and whether the very same closures are flagged.

    python bench/bench_slam_lm.py [--graph w10000.graph] [--poses 3000] [--rates 0.05] [--seeds 2]
        [--change stop_out_of_reach=false] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

from gtsam_fnlp.registry import option_value
from slam_demo.detect import detect
from slam_demo.io import load
from slam_demo.noise import calibrated, window
from slam_demo.outliers import inject_outliers, precision_recall


def parse_change(items: list[str]) -> dict[str, Any]:
    """`name=value` pairs of `LMConfig` fields, as `SolverConfig.replace`'s `lm` argument."""
    out = {}
    for item in items:
        name, _, value = item.partition("=")
        if not value:
            raise SystemExit(f"--change wants NAME=VALUE, got {item!r}")
        out[name] = option_value(value)
    return out


def case(graph: str, poses: int | None, rate: float, seed: int, change: dict[str, Any], flip: bool) -> dict:
    base = load(graph)
    if poses:
        base = window(base, poses)
    k = max(1, round(rate * len(base.loop_closures)))
    injection = inject_outliers(base, k, seed)
    prepared = calibrated(injection.graph)
    out: dict[str, Any] = {"graph": graph, "poses": len(base.keys), "rate": rate, "seed": seed, "outliers": k}
    ways = [("default", None), ("changed", {"lm": change})]
    for name, solver in reversed(ways) if flip else ways:
        start = time.perf_counter()
        found = detect(prepared, solver=solver)
        p, r = precision_recall(found.flagged, injection.outliers)
        out[name] = {"seconds": time.perf_counter() - start, "solves": found.solves, "precision": p, "recall": r}
        out[name + "_flagged"] = found.flagged
    out["same_flagged"] = out.pop("default_flagged") == out.pop("changed_flagged")
    out["speedup"] = out["changed"]["seconds"] / out["default"]["seconds"]
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--graph", default="w10000.graph")
    parser.add_argument("--poses", type=int, default=3000, help="the graph's first N poses (0: all)")
    parser.add_argument("--rates", type=float, nargs="+", default=[0.05])
    parser.add_argument("--seeds", type=int, default=2, help="seeds 0..N-1 per rate")
    parser.add_argument("--change", nargs="+", default=["stop_out_of_reach=false"], help="LMConfig NAME=VALUE")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    change = parse_change(args.change)
    rows = []
    for rate in args.rates:
        for seed in range(args.seeds):
            row = case(args.graph, args.poses or None, rate, seed, change, flip=len(rows) % 2 == 1)
            rows.append(row)
            d, c = row["default"], row["changed"]
            print(
                f"{row['graph']} {row['poses']} poses, {rate:.0%} ({row['outliers']}), seed {seed}: "
                f"default {d['seconds']:.1f} s {d['solves']} solves P {d['precision']:.3f} R {d['recall']:.3f} | "
                f"{args.change} {c['seconds']:.1f} s {c['solves']} solves P {c['precision']:.3f} R {c['recall']:.3f} | "
                f"changed/default {row['speedup']:.2f}x, same flagged: {row['same_flagged']}",
                flush=True,
            )
    if args.json:
        print(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
