"""Learning on pose graphs: the GNN trained on small synthetic graphs with planted wrong closures, used in Alg. 1 on real ones.

A synthetic graph is a 2-D Manhattan-world walk (1 m steps, 90° turns, as w100), with noisy
odometry, correct loop closures between poses the walk brings near each other, and initial
values by dead reckoning. Wrong closures are planted with `slam_demo.outliers`, the noise is
left as drawn (the true σ; see `labelled_records`) and the FactoredNLP is built exactly as the SLAM pipeline builds it
(`slam_demo.nlp.build_nlp`); QuickXplain's minimal conflicts are the labels.

The pipeline's NLP carries no variable features, so every variable would look alike to the
GNN; `featured` adds four per variable, all scale-free and computed without any conflict
search (one least-squares solve of the whole graph):

- closure a_n: [1, log1p(χ² of closure n at the least-squares estimate), log1p(|i − j|), 0];
- pose: [0, log1p(largest χ² of a closure reading it), 0, log1p(number of closures reading it)].
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import gtsam
import numpy as np
from torch import nn

from gnn.train import TrainResult, train
from gtsam_fnlp import find_conflicts, verify_conflict
from gtsam_fnlp.nlp import FactoredNLP
from gtsam_fnlp.records import GraphRecord
from slam_demo.io import LOOP_CLOSURE, ODOMETRY, Edge, PoseGraph, relative_error
from slam_demo.nlp import build_nlp, closure_key, is_closure_key
from slam_demo.noise import calibrated
from slam_demo.outliers import inject_outliers, optimised
from slam_demo.pipeline import prepare

ODOMETRY_SIGMAS = (0.05, 0.05, math.radians(1.0))  # x, y (m), θ (rad) of one 1 m step
CLOSURE_SIGMAS = (0.1, 0.1, math.radians(2.0))
NEAR = 1.5  # m: a correct closure joins poses at most this far apart (true positions)
FEATURES = 4


def _noisy(rng: np.random.Generator, pose: gtsam.Pose2, sigmas: Sequence[float]) -> gtsam.Pose2:
    d = rng.normal(0.0, sigmas)
    return pose.compose(gtsam.Pose2(d[0], d[1], d[2]))


def synthetic_pose_graph(n_poses: int, n_closures: int, seed: int) -> PoseGraph:
    """A random 2-D Manhattan walk of `n_poses` with noisy odometry and up to `n_closures` correct loop closures."""
    if n_poses < 5:
        raise ValueError("a synthetic pose graph needs at least 5 poses")
    rng = np.random.default_rng(seed)
    truth = [gtsam.Pose2(0.0, 0.0, 0.0)]
    for _ in range(n_poses - 1):
        turn = rng.choice([0.0, math.pi / 2, -math.pi / 2], p=[0.5, 0.25, 0.25])
        truth.append(truth[-1].compose(gtsam.Pose2(1.0, 0.0, float(turn))))
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array(ODOMETRY_SIGMAS))
    lc_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array(CLOSURE_SIGMAS))
    edges = []
    initial = gtsam.Values()
    initial.insert(0, truth[0])
    for k in range(n_poses - 1):
        measured = _noisy(rng, truth[k].between(truth[k + 1]), ODOMETRY_SIGMAS)
        edges.append(Edge(k, k + 1, measured, odo_noise, ODOMETRY))
        initial.insert(k + 1, initial.atPose2(k).compose(measured))
    xy = np.array([[p.x(), p.y()] for p in truth])
    near = [(i, j) for i in range(n_poses) for j in range(i + 3, n_poses) if np.linalg.norm(xy[i] - xy[j]) <= NEAR]
    if not near:  # a walk that never comes back: close a few arbitrary pairs instead
        near = [(i, j) for i in range(n_poses) for j in range(i + 3, n_poses)]
    chosen = rng.permutation(len(near))[:n_closures]
    for c in sorted(int(c) for c in chosen):
        i, j = near[c]
        edges.append(Edge(i, j, _noisy(rng, truth[i].between(truth[j]), CLOSURE_SIGMAS), lc_noise, LOOP_CLOSURE))
    return PoseGraph(f"synthetic{n_poses}x{n_closures}s{seed}", False, initial, tuple(edges), {"seed": seed})


def featured(nlp: FactoredNLP, graph: PoseGraph) -> FactoredNLP:
    """`nlp` (from `build_nlp(graph)`) with the four per-variable features of the module docstring."""
    estimate = optimised(graph)
    chi2: dict[int, float] = {}
    per_pose: dict[int, list[float]] = {}
    feats: dict[int, np.ndarray] = {}
    for n, e in enumerate(graph.edges):
        if e.kind != LOOP_CLOSURE:
            continue
        x = math.log1p(relative_error(e, estimate))
        chi2[n] = x
        feats[closure_key(n)] = np.array([1.0, x, math.log1p(abs(e.i - e.j)), 0.0])
        for k in (e.i, e.j):
            per_pose.setdefault(k, []).append(x)
    for k in graph.keys:
        xs = per_pose.get(k, [])
        feats[k] = np.array([0.0, max(xs, default=0.0), 0.0, math.log1p(len(xs))])
    variables = [replace(v, features=feats[v.key]) for v in nlp.variables.values()]
    return FactoredNLP(nlp.graph, nlp.values, variables, nlp.constraints, config=nlp.config)


def pose_graph_nlp(graph: PoseGraph, confidence: float = 0.99) -> FactoredNLP:
    """The pipeline's FactoredNLP of `graph` (noise already calibrated), with features."""
    return featured(build_nlp(graph, confidence), graph)


def labelled_records(
    count: int,
    seed: int,
    poses: tuple[int, int] = (15, 30),
    closures: tuple[int, int] = (4, 10),
    outliers: tuple[int, int] = (1, 3),
    max_conflicts: int = 3,
    confidence: float = 0.99,
    calibrate: bool = False,
) -> list[GraphRecord]:
    """`count` synthetic graphs with planted wrong closures, labelled with up to `max_conflicts` QuickXplain conflicts.

    The synthetic σ are the true ones, so `calibrate` (the pipeline's noise calibration) is off by
    default: on 15–30 poses with few closures it has too few redundant rows and ran to its floor
    (scale 1e-6), which made every closure inconsistent.
    """
    rng = np.random.default_rng(seed)
    records = []
    for r in range(count):
        s = int(rng.integers(2**31))
        graph = synthetic_pose_graph(
            int(rng.integers(poses[0], poses[1] + 1)), int(rng.integers(closures[0], closures[1] + 1)), s
        )
        k = int(rng.integers(outliers[0], outliers[1] + 1))
        try:
            injection = inject_outliers(graph, k, s, spread=1.0)
        except RuntimeError:  # too few wrong pairs on a small walk: keep it clean
            injection = None
        planted = injection.outliers if injection is not None else ()
        graph = injection.graph if injection is not None else graph
        graph = calibrated(graph) if calibrate else graph
        nlp = pose_graph_nlp(graph, confidence)
        found = find_conflicts(nlp, method="quickxplain", max_conflicts=max_conflicts)
        meta = {"name": graph.name, "outliers": list(planted), "solves": found.stats.solves, "index": r}
        records.append(GraphRecord.from_nlp(nlp, [c.variables for c in found], meta=meta))
    return records


def train_model(records: Sequence[GraphRecord], seed: int = 0, epochs: int = 30, **options: Any) -> nn.Module:
    """The GNN trained on `records` with gnn's own recipe (`gnn.train.train`), best validation epoch."""
    return train_result(records, seed, epochs, **options).model


def train_result(records: Sequence[GraphRecord], seed: int = 0, epochs: int = 30, **options: Any) -> TrainResult:
    """`gnn.train.train(records, arch="gnn", ...)`: the model with its history and metrics."""
    return train(list(records), arch="gnn", epochs=epochs, seed=seed, **options)


def _one(nlp: FactoredNLP, method: str, **options: Any) -> dict[str, Any]:
    start = time.perf_counter()
    found = find_conflicts(nlp, method=method, max_conflicts=1, **options)
    seconds = time.perf_counter() - start
    row: dict[str, Any] = {"solves": found.stats.solves, "seconds": round(seconds, 4), "found": len(found)}
    if found:
        c = found[0]
        row["size"] = len(c.variables)
        row["closures"] = sorted(int(gtsam.Symbol(k).index()) for k in c.variables if is_closure_key(k))
        row["verified"] = bool(verify_conflict(nlp, c.variables, witnesses=found.oracle).ok)
    return row


def compare(
    model: nn.Module, dataset_name: str = "w100.graph", outliers: int = 5, seed: int = 0, confidence: float = 0.99
) -> dict[str, Any]:
    """One conflict of the real graph by QuickXplain and by GNN+QuickXplain (Alg. 1): solves, seconds, verified."""
    graph, planted = prepare(dataset_name, outliers, seed)
    nlp = pose_graph_nlp(graph, confidence)
    qx = _one(nlp, "quickxplain")
    gnn = _one(nlp, "gnn", model=model, reduce="quickxplain")
    planted_set = set(planted or ())
    for row in (qx, gnn):
        if "closures" in row:
            row["planted_closures"] = sorted(set(row["closures"]) & planted_set)
    return {
        "dataset": graph.name,
        "variables": len(nlp.keys),
        "constraints": len(nlp.constraints),
        "planted": list(planted or ()),
        "quickxplain": qx,
        "gnn+quickxplain": gnn,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m slam_demo.learn --train 60 --seed 0 --dataset w100.graph --outliers 5 --json`."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", type=int, default=60, help="synthetic training graphs")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int, default=40)
    p.add_argument("--dataset", default="w100.graph")
    p.add_argument("--outliers", type=int, default=5)
    p.add_argument("--trials", type=int, default=1, help="outlier seeds seed..seed+trials-1 on the real graph")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    start = time.perf_counter()
    records = labelled_records(a.train, a.seed)
    label_s = time.perf_counter() - start
    result = train_result(records, a.seed, a.epochs)
    h = result.history
    runs = [compare(result.model, a.dataset, a.outliers, a.seed + t) for t in range(a.trials)]
    summary = {
        "train_records": len(records),
        "train_variables_max": max(r.num_variables for r in records),
        "train_variables_mean": round(float(np.mean([r.num_variables for r in records])), 1),
        "train_conflicts": sum(len(r.conflicts) for r in records),
        "label_seconds": round(label_s, 2),
        "loss_first": round(h[0]["train_loss"], 4) if h else None,
        "loss_best_val": round(result.metrics.get("val_loss", float("nan")), 4),
        "epochs_run": len(h),
        "val_acc_feasible": result.metrics.get("val_acc_feasible"),
        "val_acc_infeasible": result.metrics.get("val_acc_infeasible"),
        "runs": runs,
        "solves_quickxplain": [r["quickxplain"]["solves"] for r in runs],
        "solves_gnn": [r["gnn+quickxplain"]["solves"] for r in runs],
    }
    if a.json:
        print(json.dumps(summary, indent=2))
    else:
        for r in runs:
            print(
                f"{r['dataset']}: QuickXplain {r['quickxplain']['solves']} solves, "
                f"GNN+QuickXplain {r['gnn+quickxplain']['solves']} solves"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
