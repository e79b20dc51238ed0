"""Scoring one NLP with a GNN on one torch thread against torch's default, in one process.

Alg. 1 scores one NLP per call: small matrices, where torch's thread pool costs more than it gives, and
its threads wait on each other when another process holds a core. The two settings alternate over the
NLPs and repetitions; the ratio is default / one thread of the median seconds per call. `--busy K` keeps
K other processes spinning meanwhile (a second bench, a training run), as on a shared machine.

    python bench/studies/bench_scoring_threads.py [--data data/sets/actions_test] [--n 8] [--reps 10] [--busy 1] [--model M] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import torch

from gnn.dataset import load_dataset
from gnn.method import resolve_model
from gnn.predict import scores


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="data/sets/actions_test", help="a dataset folder (fnlp generate)")
    ap.add_argument("--n", type=int, default=8, help="NLPs to score")
    ap.add_argument("--reps", type=int, default=10, help="calls per NLP and setting")
    ap.add_argument("--busy", type=int, default=0, help="other processes kept spinning during the measurement")
    ap.add_argument("--model", default=None, help="GNN checkpoint (default: the shipped one)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    model = resolve_model(args.model)
    default = torch.get_num_threads()
    records = load_dataset(args.data)[: args.n]  # scored as stored: what Alg. 1 reads is the same graph record
    settings = {"one thread": 1, f"torch default ({default})": None}
    times: dict[str, list[float]] = {name: [] for name in settings}
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    try:
        for record in records:
            scores(model, record)  # warm up on this graph's shapes
            for rep in range(args.reps):
                for name, threads in settings.items() if rep % 2 else reversed(settings.items()):
                    start = time.perf_counter()
                    scores(model, record, threads=threads)
                    times[name].append(time.perf_counter() - start)
    finally:
        for p in spinners:
            p.kill()
            p.wait()
    medians = {name: statistics.median(t) for name, t in times.items()}
    (one, one_t), (_, many_t) = medians.items()
    result = {
        "nlps": len(records),
        "calls": len(times[one]),
        "busy": args.busy,
        "median_ms": {k: 1000 * v for k, v in medians.items()},
        "min_ms": {k: 1000 * min(v) for k, v in times.items()},
        "default_over_one_thread": many_t / one_t,
    }
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        for name in settings:
            print(f"{name:>20}: median {result['median_ms'][name]:7.1f} ms, min {result['min_ms'][name]:7.1f} ms")
        print(f"torch's default takes {result['default_over_one_thread']:.2f}x one thread's median")


if __name__ == "__main__":
    main()
