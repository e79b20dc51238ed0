"""The robot_bodies memo: linearizing a Train NLP with and without it, in one process.

The two versions alternate over 40 repetitions; each repetition linearizes the graph at two
points in turn, so the factors' last-evaluation memos always miss and the collision factors run.

    python bench/studies/bench_robot_bodies.py [--seed 7]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import manip_factors.constraints as C
from gtsam_fnlp.values import perturbed
from manip_factors.builder import build_nlp
from manip_factors.generate import random_problem


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--reps", type=int, default=40)
    args = ap.parse_args()
    memoised = C.robot_bodies

    def recomputed(robot, q):
        return C._placed_bodies(robot, robot.arm.collision_state(q))

    scene, plan = random_problem("train", args.seed)
    nlp = build_nlp(scene, plan)
    points = [nlp.values, perturbed(nlp.values, nlp.keys, 0.01, np.random.default_rng(0))]
    times: dict[str, list[float]] = {"memoised": [], "recomputed": []}
    try:
        for rep in range(args.reps):
            order = [("memoised", memoised), ("recomputed", recomputed)]
            for name, fn in order if rep % 2 else order[::-1]:
                C.robot_bodies = fn
                start = time.perf_counter()
                for v in points:
                    nlp.graph.linearize(v)
                times[name].append(time.perf_counter() - start)
    finally:
        C.robot_bodies = memoised
    median = {k: statistics.median(v) for k, v in times.items()}
    print({"variables": len(nlp), "median_seconds": median, "speedup": median["recomputed"] / median["memoised"]})


if __name__ == "__main__":
    main()
