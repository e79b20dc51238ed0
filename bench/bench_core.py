"""Benchmark of the core: oracle solve time, oracle false-infeasible rate, conflict extraction cost.

Everything runs in one process, so ratios are meaningful on a noisy shared machine:

1. **Solve time.** One random Pose3 pose graph (prior, odometry, loop chords; consistent by
   construction, initial values perturbed) is built twice: from GTSAM's built-in
   `BetweenFactorPose3`/`PriorFactorPose3`, and from Python `CustomFactor`s (through
   `gtsam_fnlp.factors.custom_factor`) computing the same residuals with analytic Jacobians.
   The two are checked against each other once, then solved by the oracle in interleaved
   repetitions (A, B, A, B, ...); the median time per solve and the ratio are reported.
2. **False-infeasible rate.** Random Point2/Pose2/Pose3 chains and rings, feasible by
   construction (penalty noise sigma 1e-3), start from far-off values (rotation errors up
   to ±π/2, then the same graphs up to ±π). Reported: the fraction judged infeasible by the
   default `SolverConfig`, by it with `restarts=0` and with `restarts=10`, and by one run of
   plain `gtsam.LevenbergMarquardtParams()` defaults judged by the same `ResidualCriterion`.
3. **Conflict extraction.** Pose2 graphs of 10 → 200 variables with one planted conflict (an
   inconsistent loop chord over a short cycle at a random position, consistent chords
   elsewhere): solves and seconds of `find_conflicts(method="deletion")` vs
   `method="quickxplain"`, and whether each returned exactly the planted conflict.

Usage:
    .venv/bin/python bench/bench_core.py                  # full run: tables on stdout, bench/bench_core.png
    .venv/bin/python bench/bench_core.py --quick --json   # small run, one JSON document on stdout
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from gtsam_fnlp import FactoredNLP, ResidualCriterion, RestartConfig, SolverConfig, find_conflicts
from gtsam_fnlp.factors import custom_factor, numerical_jacobians, read_pose3

SIGMA = 1e-3  # penalty noise of every constraint (the oracle's tolerance is 1e-3 too)
Residual = tuple[np.ndarray, list[np.ndarray]]


def log(message: str) -> None:
    """Progress goes to stderr; stdout carries only the result."""
    print(message, file=sys.stderr, flush=True)


# ---------------------------------------------------------------------------- the pure residuals
def pose3_local(measured: gtsam.Pose3, h: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    """GTSAM's `Local(measured, h) = Logmap(measured⁻¹ h)` and its derivative with respect to h."""
    d = measured.between(h)
    return gtsam.Pose3.Logmap(d), gtsam.Pose3.LogmapDerivative(d)


def between_residual(measured: gtsam.Pose3) -> Callable[[gtsam.Pose3, gtsam.Pose3], Residual]:
    """The residual of `BetweenFactorPose3`: Local(measured, T1⁻¹ T2), Jacobians in [ω, v], right."""

    def residual(t1: gtsam.Pose3, t2: gtsam.Pose3) -> Residual:
        h = t1.between(t2)
        error, d_h = pose3_local(measured, h)
        return error, [-d_h @ h.inverse().AdjointMap(), d_h]

    return residual


def prior_residual(prior: gtsam.Pose3) -> Callable[[gtsam.Pose3], Residual]:
    """The residual of `PriorFactorPose3`: Local(prior, T)."""

    def residual(t: gtsam.Pose3) -> Residual:
        error, d_t = pose3_local(prior, t)
        return error, [d_t]

    return residual


# ---------------------------------------------------------------------------- random graphs
@dataclass(frozen=True)
class Space:
    """A variable type: its factors, group operations, random steps and far-off perturbations."""

    name: str
    dim: int
    between_factor: Callable[..., gtsam.NonlinearFactor]
    prior_factor: Callable[..., gtsam.NonlinearFactor]
    compose: Callable[[Any, Any], Any]
    between: Callable[[Any, Any], Any]
    step: Callable[[np.random.Generator], Any]  # a random odometry increment
    tangent: Callable[[np.random.Generator, float, float], np.ndarray]  # (rng, rotation, translation)


def _axis_angle(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    return axis / np.linalg.norm(axis) * rng.uniform(-max_angle, max_angle)


POINT2 = Space(
    "Point2",
    2,
    gtsam.BetweenFactorPoint2,
    gtsam.PriorFactorPoint2,
    lambda a, b: a + b,
    lambda a, b: b - a,
    lambda rng: rng.uniform(-1.0, 1.0, size=2),
    lambda rng, rot, trans: rng.uniform(-trans, trans, size=2),
)
POSE2 = Space(
    "Pose2",
    3,
    gtsam.BetweenFactorPose2,
    gtsam.PriorFactorPose2,
    lambda a, b: a.compose(b),
    lambda a, b: a.between(b),
    lambda rng: gtsam.Pose2(rng.uniform(0.5, 1.0), rng.uniform(-0.3, 0.3), rng.uniform(-0.5, 0.5)),
    lambda rng, rot, trans: np.array([*rng.uniform(-trans, trans, size=2), rng.uniform(-rot, rot)]),
)
POSE3 = Space(
    "Pose3",
    6,
    gtsam.BetweenFactorPose3,
    gtsam.PriorFactorPose3,
    lambda a, b: a.compose(b),
    lambda a, b: a.between(b),
    lambda rng: gtsam.Pose3(
        gtsam.Rot3.Expmap(_axis_angle(rng, 0.5)), np.array([rng.uniform(0.5, 1.0), *rng.uniform(-0.3, 0.3, 2)])
    ),
    lambda rng, rot, trans: np.concatenate([_axis_angle(rng, rot), rng.uniform(-trans, trans, size=3)]),
)
SPACES = (POINT2, POSE2, POSE3)


def key(i: int) -> int:
    """The gtsam key of variable i."""
    return gtsam.symbol("x", i)


@dataclass
class GraphSpec:
    """A graph as data: ground truth, a prior on variable 0, and relative measurements.

    Factor 0 is the prior; factor 1 + e is edge e. The same spec builds built-in or custom
    factors, so both graphs have identical measurements, indices and initial values.
    """

    space: Space
    truth: list[Any]
    edges: list[tuple[int, int, Any]] = field(default_factory=list)  # (i, j, measured T_i⁻¹ T_j)

    def add_edge(self, i: int, j: int, offset: Any = None) -> int:
        """Add the true measurement i → j (composed with `offset` to make it wrong); its factor index."""
        measured = self.space.between(self.truth[i], self.truth[j])
        if offset is not None:
            measured = self.space.compose(measured, offset)
        self.edges.append((i, j, measured))
        return len(self.edges)

    def initial(self, rng: np.random.Generator, rotation: float, translation: float) -> gtsam.Values:
        """Ground truth, each variable retracted by a random step within the given bounds."""
        truth, delta = gtsam.Values(), gtsam.VectorValues()
        for i, value in enumerate(self.truth):
            truth.insert(key(i), value)
            delta.insert(key(i), self.space.tangent(rng, rotation, translation))
        return truth.retract(delta)


def chain(space: Space, n: int, rng: np.random.Generator, ring: bool = False) -> GraphSpec:
    """Odometry chain of n variables from a random start (closed into a ring when `ring`)."""
    truth = [space.step(rng)]
    for _ in range(n - 1):
        truth.append(space.compose(truth[-1], space.step(rng)))
    spec = GraphSpec(space, truth)
    for i in range(n - 1):
        spec.add_edge(i, i + 1)
    if ring:
        spec.add_edge(n - 1, 0)
    return spec


def builtin_graph(spec: GraphSpec) -> gtsam.NonlinearFactorGraph:
    """The spec with GTSAM's C++ prior and Between factors."""
    noise = gtsam.noiseModel.Isotropic.Sigma(spec.space.dim, SIGMA)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(spec.space.prior_factor(key(0), spec.truth[0], noise))
    for i, j, measured in spec.edges:
        graph.add(spec.space.between_factor(key(i), key(j), measured, noise))
    return graph


def custom_graph(spec: GraphSpec) -> gtsam.NonlinearFactorGraph:
    """The same Pose3 spec with Python factors (`custom_factor` over the pure residuals above)."""
    if spec.space is not POSE3:
        raise ValueError("custom factors are written for Pose3 only")
    noise = gtsam.noiseModel.Isotropic.Sigma(6, SIGMA)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(custom_factor("Prior", [key(0)], [read_pose3], [6], prior_residual(spec.truth[0]), noise))
    for i, j, measured in spec.edges:
        graph.add(
            custom_factor("Between", [key(i), key(j)], [read_pose3] * 2, [6, 6], between_residual(measured), noise)
        )
    return graph


def pose_graph(n_poses: int, n_chords: int, rng: np.random.Generator) -> GraphSpec:
    """A consistent Pose3 pose graph: an odometry chain plus loop chords of span 2..10."""
    spec = chain(POSE3, n_poses, rng)
    for _ in range(n_chords):
        i = int(rng.integers(0, n_poses - 2))
        spec.add_edge(i, min(n_poses - 1, i + int(rng.integers(2, 11))))
    return spec


# ---------------------------------------------------------------------------- 1. solve time
def check_custom(
    spec: GraphSpec, builtin: gtsam.NonlinearFactorGraph, custom: gtsam.NonlinearFactorGraph, values: gtsam.Values
) -> dict[str, float]:
    """Largest differences custom vs built-in: residuals, linearized systems, numerical Jacobians."""
    error_diff = max(
        float(np.max(np.abs(builtin.at(i).unwhitenedError(values) - custom.at(i).unwhitenedError(values))))
        for i in range(builtin.size())
    )
    a_builtin, b_builtin = builtin.linearize(values).jacobian()
    a_custom, b_custom = custom.linearize(values).jacobian()
    i, j, measured = spec.edges[-1]
    residual = between_residual(measured)
    args = [values.atPose3(key(i)), values.atPose3(key(j))]
    numeric = numerical_jacobians(residual, args)
    return {
        "max_residual_diff": error_diff,
        "max_linearized_jacobian_diff": float(np.max(np.abs(a_builtin - a_custom))) * SIGMA,
        "max_linearized_rhs_diff": float(np.max(np.abs(b_builtin - b_custom))) * SIGMA,
        "max_numerical_jacobian_diff": max(float(np.max(np.abs(a - n))) for a, n in zip(residual(*args)[1], numeric)),
    }


def bench_solve_time(rng: np.random.Generator, n_poses: int, n_chords: int, reps: int) -> dict[str, Any]:
    """Median oracle solve time of the same pose graph with built-in vs custom factors, interleaved."""
    spec = pose_graph(n_poses, n_chords, rng)
    values = spec.initial(rng, rotation=0.2, translation=0.2)
    graphs = {"builtin": builtin_graph(spec), "custom": custom_graph(spec)}
    check = check_custom(spec, graphs["builtin"], graphs["custom"], values)
    nlps = {name: FactoredNLP.from_gtsam(g, values) for name, g in graphs.items()}
    times: dict[str, list[float]] = {name: [] for name in nlps}
    linearize: dict[str, list[float]] = {name: [] for name in nlps}
    last: dict[str, Any] = {}
    for rep in range(reps):
        for name, nlp in nlps.items():  # A, B, A, B, ...
            start = time.perf_counter()
            last[name] = nlp.solve()
            times[name].append(time.perf_counter() - start)
            start = time.perf_counter()
            graphs[name].linearize(values)
            linearize[name].append(time.perf_counter() - start)
        log(f"  solve rep {rep + 1}/{reps}: " + ", ".join(f"{n} {times[n][-1] * 1e3:.1f} ms" for n in nlps))
    out: dict[str, Any] = {
        "variables": n_poses,
        "factors": graphs["builtin"].size(),
        "reps": reps,
        "check": check,
    }
    for name in nlps:
        out[name] = {
            "median_ms": statistics.median(times[name]) * 1e3,
            "min_ms": min(times[name]) * 1e3,
            "linearize_median_ms": statistics.median(linearize[name]) * 1e3,
            "iterations": last[name].iterations,
            "runs": last[name].runs,
            "feasible": last[name].feasible,
        }
    out["ratio"] = out["custom"]["median_ms"] / out["builtin"]["median_ms"]
    out["linearize_ratio"] = out["custom"]["linearize_median_ms"] / out["builtin"]["linearize_median_ms"]
    return out


# ---------------------------------------------------------------------------- 2. false infeasible
def gtsam_default_solve(nlp: FactoredNLP) -> tuple[bool, int]:
    """One LM run with `LevenbergMarquardtParams()` defaults, judged by the default criterion."""
    optimizer = gtsam.LevenbergMarquardtOptimizer(nlp.graph, nlp.values, gtsam.LevenbergMarquardtParams())
    result = optimizer.optimize()
    verdict = ResidualCriterion().judge(nlp, nlp.induced_constraints(), result)
    return verdict.feasible, optimizer.iterations()


def oracle_solve(config: SolverConfig) -> Callable[[FactoredNLP], tuple[bool, int]]:
    """The oracle with `config`, as (feasible, iterations)."""

    def run(nlp: FactoredNLP) -> tuple[bool, int]:
        result = nlp.solve(config=config)
        return result.feasible, result.iterations

    return run


ROTATION_LEVELS = (math.pi / 2, math.pi)  # largest initial rotation error; the brief's level first


def bench_false_infeasible(rng: np.random.Generator, n_graphs: int) -> dict[str, Any]:
    """Fraction of feasible-by-construction graphs judged infeasible, per stopping rule and start.

    The same graphs are started from far-off values at each rotation level (translations
    up to ±2 m, about two odometry steps).
    """
    solvers: dict[str, Callable[[FactoredNLP], tuple[bool, int]]] = {
        "default": oracle_solve(SolverConfig()),
        "restarts0": oracle_solve(SolverConfig(restarts=RestartConfig(count=0))),
        "restarts10": oracle_solve(SolverConfig(restarts=RestartConfig(count=10))),
        "gtsam_default": gtsam_default_solve,
    }
    specs = [
        chain(SPACES[g % len(SPACES)], int(rng.integers(5, 21)), rng, ring=bool(g // len(SPACES) % 2))
        for g in range(n_graphs)
    ]
    levels = []
    for rotation in ROTATION_LEVELS:
        records: dict[str, list[tuple[str, bool, int, float]]] = {name: [] for name in solvers}
        for spec in specs:
            nlp = FactoredNLP.from_gtsam(builtin_graph(spec), spec.initial(rng, rotation=rotation, translation=2.0))
            for name, solver in solvers.items():
                start = time.perf_counter()
                feasible, iterations = solver(nlp)
                records[name].append((spec.space.name, feasible, iterations, time.perf_counter() - start))
        log(f"  judged {n_graphs} feasible graphs from rotations up to {rotation:.2f} rad")
        configs = {}
        for name, rows in records.items():
            wrong = [r for r in rows if not r[1]]
            configs[name] = {
                "infeasible": len(wrong),
                "rate": len(wrong) / len(rows),
                "by_space": {s.name: sum(1 for r in wrong if r[0] == s.name) for s in SPACES},
                "median_iterations": statistics.median(r[2] for r in rows),
                "median_ms": statistics.median(r[3] for r in rows) * 1e3,
            }
        levels.append({"max_rotation": rotation, "max_translation": 2.0, "configs": configs})
    return {"graphs": n_graphs, "rings": sum(len(s.edges) == len(s.truth) for s in specs), "levels": levels}


# ---------------------------------------------------------------------------- 3. conflict extraction
def planted_conflict(n: int, size: int, rng: np.random.Generator) -> tuple[GraphSpec, frozenset[int], frozenset[int]]:
    """A Pose2 chain of n variables with consistent chords and one wrong chord over `size` variables.

    The wrong chord spans variables i..i+size-1; consistent chords stay on either side of that
    span, so the only infeasible cycle is the planted one and the minimal conflict is unique:
    those variables, their odometry edges and the wrong chord. Returns (spec, keys, factors).
    """
    spec = chain(POSE2, n, rng)
    first = int(rng.integers(1, n - size + 1))
    last = first + size - 1
    planted_factor = spec.add_edge(first, last, gtsam.Pose2(0.5, -0.5, 0.5))
    sides = [(0, first), (last, n - 1)]
    for _ in range(n // 5):
        lo, hi = sides[int(rng.integers(0, 2))]
        if hi - lo >= 2:
            i = int(rng.integers(lo, hi - 1))
            spec.add_edge(i, min(hi, i + int(rng.integers(2, 9))))
    variables = frozenset(key(i) for i in range(first, last + 1))
    factors = frozenset(1 + e for e, (i, j, _) in enumerate(spec.edges) if first <= min(i, j) and max(i, j) <= last)
    assert planted_factor in factors and len(factors) == size
    return spec, variables, factors


METHODS = ("deletion", "quickxplain")


def bench_conflicts(rng: np.random.Generator, sizes: Sequence[int], size: int, trials: int) -> dict[str, Any]:
    """Solves, seconds and exactness of each method as the graph grows (same graphs for both)."""
    rows = []
    for n in sizes:
        stats: dict[str, list[tuple[int, float, bool]]] = {m: [] for m in METHODS}
        factors = 0
        for _ in range(trials):
            spec, variables, constraints = planted_conflict(n, size, rng)
            graph = builtin_graph(spec)
            factors = graph.size()
            nlp = FactoredNLP.from_gtsam(graph, spec.initial(rng, rotation=0.05, translation=0.05))
            for method in METHODS:
                found = find_conflicts(nlp, method=method, max_conflicts=1)
                exact = len(found) == 1 and found[0].variables == variables and found[0].constraints == constraints
                stats[method].append((found.stats.solves, found.stats.seconds, exact))
        for method in METHODS:
            runs = stats[method]
            rows.append(
                {
                    "variables": n,
                    "factors": factors,
                    "method": method,
                    "trials": trials,
                    "solves": statistics.mean(r[0] for r in runs),
                    "seconds": statistics.median(r[1] for r in runs),
                    "recovered": sum(r[2] for r in runs),
                }
            )
        log(f"  conflicts n={n}: " + ", ".join(f"{r['method']} {r['solves']:.0f} solves" for r in rows[-2:]))
    return {"conflict_size": size, "rows": rows}


# ---------------------------------------------------------------------------- report
def format_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table, right-aligned columns."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def report(result: dict[str, Any]) -> str:
    """All three tables as text."""
    st = result["solve_time"]
    solve = format_table(
        ["factors", "build", "median ms", "min ms", "linearize ms", "LM iters", "feasible"],
        [
            [
                st["factors"],
                name,
                f"{st[name]['median_ms']:.2f}",
                f"{st[name]['min_ms']:.2f}",
                f"{st[name]['linearize_median_ms']:.3f}",
                st[name]["iterations"],
                st[name]["feasible"],
            ]
            for name in ("builtin", "custom")
        ],
    )
    fi = result["false_infeasible"]
    rates = format_table(
        [
            "max rotation",
            "stopping rule",
            "judged infeasible",
            "rate",
            "Point2/Pose2/Pose3",
            "median iters",
            "median ms",
        ],
        [
            [
                f"{level['max_rotation']:.2f}",
                name,
                f"{c['infeasible']}/{fi['graphs']}",
                f"{c['rate']:.3f}",
                "/".join(str(c["by_space"][s.name]) for s in SPACES),
                c["median_iterations"],
                f"{c['median_ms']:.2f}",
            ]
            for level in fi["levels"]
            for name, c in level["configs"].items()
        ],
    )
    cf = result["conflicts"]
    conflicts = format_table(
        ["variables", "factors", "method", "solves", "seconds", "recovered"],
        [
            [
                r["variables"],
                r["factors"],
                r["method"],
                f"{r['solves']:.1f}",
                f"{r['seconds']:.3f}",
                f"{r['recovered']}/{r['trials']}",
            ]
            for r in cf["rows"]
        ],
    )
    return (
        f"1. oracle solve time, Pose3 pose graph, {st['reps']} interleaved reps: "
        f"custom/built-in = {st['ratio']:.2f} (linearize {st['linearize_ratio']:.2f})\n{solve}\n\n"
        f"2. false-infeasible rate on {fi['graphs']} feasible chains/rings ({fi['rings']} rings; sigma {SIGMA:g};\n"
        f"   start: rotation error up to ±max rotation rad about a random axis, translation up to ±2 m)\n"
        f"{rates}\n\n"
        f"3. find_conflicts(max_conflicts=1), planted conflict of {cf['conflict_size']} variables (Pose2)\n"
        f"{conflicts}"
    )


def plot(result: dict[str, Any], path: Path) -> None:
    """Solves and seconds vs graph size for both methods, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for method in METHODS:
        rows = [r for r in result["conflicts"]["rows"] if r["method"] == method]
        sizes = [r["variables"] for r in rows]
        axes[0].plot(sizes, [r["solves"] for r in rows], "o-", label=method)
        axes[1].plot(sizes, [r["seconds"] for r in rows], "o-", label=method)
    for ax, label in zip(axes, ("NLPs solved", "seconds")):
        ax.set_xlabel("variables")
        ax.set_ylabel(label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"find_conflicts, one planted conflict of {result['conflicts']['conflict_size']} variables")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """All three benchmarks with the sizes `args` asks for."""
    rng = np.random.default_rng(args.seed)
    quick = args.quick
    sizes = [10, 25, 50] if quick else [10, 25, 50, 100, 200]
    started = time.perf_counter()
    log("1. solve time, built-in vs custom factors")
    solve_time = bench_solve_time(rng, n_poses=120, n_chords=180, reps=3 if quick else args.reps)
    log("2. false-infeasible rate")
    false_infeasible = bench_false_infeasible(rng, n_graphs=12 if quick else args.graphs)
    log("3. conflict extraction vs graph size")
    conflicts = bench_conflicts(rng, sizes, args.conflict_size, trials=1 if quick else args.trials)
    return {
        "seed": args.seed,
        "quick": quick,
        "environment": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "gtsam": getattr(gtsam, "__version__", "unknown"),
        },
        "solve_time": solve_time,
        "false_infeasible": false_infeasible,
        "conflicts": conflicts,
        "seconds": time.perf_counter() - started,
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON document on stdout (tables go to stderr)")
    parser.add_argument("--png", type=Path, default=Path(__file__).with_suffix(".png"), help="where to save the plot")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="small fast run (a few seconds)")
    parser.add_argument("--reps", type=int, default=30, help="interleaved solve repetitions per build")
    parser.add_argument("--graphs", type=int, default=102, help="feasible graphs for the false-infeasible rate")
    parser.add_argument("--trials", type=int, default=3, help="planted-conflict graphs per size")
    parser.add_argument("--conflict-size", type=int, default=3, help="variables in the planted conflict (>= 3)")
    args = parser.parse_args(argv)
    if args.conflict_size < 3:
        parser.error("--conflict-size must be at least 3 (a cycle)")
    result = run(args)
    plot(result, args.png)
    result["png"] = str(args.png)
    text = report(result)
    if args.json:
        log(text)
        print(json.dumps(result, indent=2))
    else:
        print(text)
        print(f"\nplot: {args.png}   ({result['seconds']:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
