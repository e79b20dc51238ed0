"""Labelling throughput of `fnlp generate`: per setting, 1 vs 2 workers (local and Ray), and the paper-size estimate.

Per setting: N NLPs labelled with up to K conflicts on `--workers` local processes — NLPs/s
(wall), solves per NLP, labelling seconds per NLP. Scaling: the same small set (default the
`tiny` setting) with 1 and 2 workers, local and Ray, in this one run. The estimate of the
paper-size set (4800 Train + 500 of each evaluation setting) divides the measured per-NLP
seconds of each setting by the measured 2-worker speed-up.

    python bench/bench_datagen.py [--n 4] [--max-conflicts 3] [--scaling-setting tiny] [--json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import tempfile
import time

from gnn.dataset import labelling_cost
from manip_factors.datagen import PAPER_SETTINGS, PAPER_SIZE, generate, paper_size_hours


def measure(setting: str, n: int, seed: int, max_conflicts: int, workers: int, backend: str = "local") -> dict:
    """One fresh `generate` run; wall time includes starting the workers."""
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        manifest = generate(
            setting,
            n,
            seed,
            out,
            workers=workers,
            backend=backend,
            max_conflicts=max_conflicts,
            shard_size=max(n, 1),
            progress=False,
        )
        wall = time.perf_counter() - start
    cost = labelling_cost(manifest)
    return {
        "setting": setting,
        "n": n,
        "workers": workers,
        "backend": backend,
        "wall_s": wall,
        "nlps_per_s": n / wall,
        **{k: cost[k] for k in ("solves_per_nlp", "label_s_per_nlp", "feasible", "conflicts")},
        "skipped": manifest["skipped"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4, help="NLPs per setting")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-conflicts", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2, help="workers of the per-setting runs")
    ap.add_argument("--settings", nargs="*", default=list(PAPER_SETTINGS))
    ap.add_argument("--scaling-setting", default="tiny")
    ap.add_argument("--scaling-n", type=int, default=8)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    scaling = []
    backends = ["local"] + (["ray"] if importlib.util.find_spec("ray") else [])
    for backend in backends:
        for w in (1, 2):
            scaling.append(measure(args.scaling_setting, args.scaling_n, args.seed, args.max_conflicts, w, backend))
            print(json.dumps(scaling[-1]), file=sys.stderr, flush=True)
    per_setting = []
    for s in args.settings:
        per_setting.append(measure(s, args.n, args.seed, args.max_conflicts, args.workers))
        print(json.dumps(per_setting[-1]), file=sys.stderr, flush=True)
    speedup = {
        b: next(r["nlps_per_s"] for r in scaling if r["backend"] == b and r["workers"] == 2)
        / next(r["nlps_per_s"] for r in scaling if r["backend"] == b and r["workers"] == 1)
        for b in backends
    }
    label = {r["setting"]: r["label_s_per_nlp"] for r in per_setting}
    serial = paper_size_hours(label) * 3600
    estimate = {
        "nlps": {s: PAPER_SIZE[s] for s in label if s in PAPER_SIZE},
        "serial_hours": serial / 3600,
        "two_worker_hours": serial / speedup["local"] / 3600,
        "max_conflicts": args.max_conflicts,
    }
    doc = {
        "per_setting": per_setting,
        "scaling": scaling,
        "speedup_2_workers": speedup,
        "paper_size_estimate": estimate,
    }
    if args.json:
        print(json.dumps(doc, indent=2))
        return
    print(f"{'setting':8} {'n':>3} {'NLP/s':>7} {'solves/NLP':>10} {'s/NLP':>7} feasible conflicts skipped")
    for r in per_setting:
        print(
            f"{r['setting']:8} {r['n']:3d} {r['nlps_per_s']:7.3f} {r['solves_per_nlp']:10.1f} "
            f"{r['label_s_per_nlp']:7.2f} {r['feasible']:8d} {r['conflicts']:9d} {r['skipped']:7d}"
        )
    for r in scaling:
        print(f"scaling {r['backend']:5} workers={r['workers']}: {r['nlps_per_s']:.3f} NLP/s ({r['wall_s']:.1f} s)")
    print("2-worker speed-up: " + ", ".join(f"{b} {v:.2f}x" for b, v in speedup.items()))
    print(
        f"paper-size set {estimate['nlps']} at K={args.max_conflicts}: {estimate['serial_hours']:.1f} h serial, "
        f"{estimate['two_worker_hours']:.1f} h on 2 workers"
    )


if __name__ == "__main__":
    main()
