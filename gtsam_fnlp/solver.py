"""The feasibility oracle: Levenberg–Marquardt on a variable-induced subgraph, judged by a criterion.

Constraints are GTSAM factors with high-weight noise models (penalties), so "feasible" is
decided after the solve: by default every constraint's unwhitened residual must be within
its tolerance (`ResidualCriterion`); graphs with real noise use a chi-square consistency
test on the optimised error (`ChiSquareCriterion`). When the first LM run does not reach
the criterion, LM restarts from randomly perturbed initial values.

Stopping rule. GTSAM's default relative/absolute decrease tolerances stop LM early on
penalty problems, where progress is slow but steady (measured: 20 of 60 reachable Panda
IK targets judged infeasible with defaults). We step LM from Python and stop on our own
rule instead: success as soon as the error is below the level at which the criterion is
guaranteed to hold (derived from the criterion and the noise models); failure when the
error fell by less than 0.1 % over the last 10 iterations (a window, not one step, so a
slow valley is not mistaken for a minimum), when LM rejects its step at the largest
damping, or at the iteration cap. Restarts get a smaller cap; verification starts the first run's.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Protocol

import gtsam
import numpy as np

from gtsam_fnlp.values import perturbed

if TYPE_CHECKING:
    from gtsam_fnlp.nlp import FactoredNLP


@dataclass(frozen=True)
class Verdict:
    """What a criterion says of a solved subgraph."""

    feasible: bool
    worst_constraint: int | None  # factor index in the original graph
    worst_score: float  # <= 1 means within tolerance


class Criterion(Protocol):
    """Decides feasibility of optimised values; gives LM an error level that already suffices."""

    def judge(self, nlp: FactoredNLP, factors: Sequence[int], values: gtsam.Values) -> Verdict: ...

    def sufficient_error(self, nlp: FactoredNLP, factors: Sequence[int]) -> float: ...


@dataclass(frozen=True)
class ResidualCriterion:
    """Feasible iff every constraint's unwhitened residual (max-norm) is within its tolerance."""

    tolerance: float = 1e-3

    def __post_init__(self) -> None:
        """A zero, negative or NaN tolerance would divide by zero, switch constraints off, or call anything infeasible."""
        from gtsam_fnlp.checks import POSITIVE, check

        check("ResidualCriterion tolerance", self.tolerance, POSITIVE)

    def tolerance_of(self, nlp: FactoredNLP, index: int) -> float:
        tol = nlp.constraints[index].tolerance
        return self.tolerance if tol is None else tol

    def judge(self, nlp: FactoredNLP, factors: Sequence[int], values: gtsam.Values) -> Verdict:
        worst, worst_score = None, 0.0
        for i, r in zip(factors, nlp.unwhitened_errors(factors, values)):
            score = float(np.max(np.abs(r))) / self.tolerance_of(nlp, i) if r.size else 0.0
            if not math.isfinite(score):
                score = math.inf
            if worst is None or score > worst_score:
                worst, worst_score = i, score
        return Verdict(worst_score <= 1.0, worst, worst_score)

    def sufficient_error(self, nlp: FactoredNLP, factors: Sequence[int]) -> float:
        # Whitened error E = 0.5 Σ (r/σ)², so |r_j| <= σ_max sqrt(2E): E <= 0.5 (tol/σ_max)² suffices.
        bound = math.inf
        for i in factors:
            sigma = _max_sigma(nlp, i)
            if sigma is None:
                return 0.0
            bound = min(bound, 0.5 * (self.tolerance_of(nlp, i) / sigma) ** 2)
        return 0.0 if bound == math.inf else bound


@lru_cache(maxsize=4096)
def chi2_quantile(confidence: float, dof: int) -> float:
    """The chi-square quantile (cached: the same few degrees of freedom recur in every extraction)."""
    from scipy.stats import chi2

    return float(chi2.ppf(confidence, dof))


@dataclass(frozen=True)
class ChiSquareCriterion:
    """Consistent iff 2·error <= the chi-square quantile for the subgraph's degrees of freedom.

    dof = residual rows − variable dims, plus `gauge_dim` when the (connected) subgraph has no
    unary factor: a pose graph without its prior can move rigidly at no cost (3 in 2-D, 6 in 3-D),
    so a lone consistent cycle is tested with its true dof, not 0.
    """

    confidence: float = 0.95
    gauge_dim: int = 0

    def __post_init__(self) -> None:
        """A confidence of 0 or 1 (or beyond) makes every subgraph inconsistent, or every one consistent."""
        from gtsam_fnlp.checks import NON_NEGATIVE_INT, PROBABILITY, check

        check("ChiSquareCriterion confidence", self.confidence, PROBABILITY)
        check("ChiSquareCriterion gauge_dim", self.gauge_dim, NON_NEGATIVE_INT)

    def threshold(self, nlp: FactoredNLP, factors: Sequence[int]) -> float:
        read = [nlp.constraints[i].keys for i in factors]
        keys = set(itertools.chain.from_iterable(read))
        dof = sum(map(nlp.rows.__getitem__, factors)) - sum(map(nlp.dims.__getitem__, keys))
        if self.gauge_dim and not any(len(r) == 1 for r in read):
            dof += self.gauge_dim
        return chi2_quantile(self.confidence, max(dof, 1))

    def judge(self, nlp: FactoredNLP, factors: Sequence[int], values: gtsam.Values) -> Verdict:
        errors = [2.0 * nlp.factor(i).error(values) for i in factors]
        if not errors:
            return Verdict(True, None, 0.0)
        score = sum(errors) / self.threshold(nlp, factors)
        worst = factors[int(np.argmax(errors))]
        return Verdict(score <= 1.0, worst, score)

    def sufficient_error(self, nlp: FactoredNLP, factors: Sequence[int]) -> float:
        return 0.5 * self.threshold(nlp, factors) if factors else 0.0


class Sampler(Protocol):
    """Domain restarts: a start for G[keys] (a `gtsam.Values` holding at least `keys`) drawn with `rng`."""

    def __call__(self, nlp: FactoredNLP, keys: Sequence[int], rng: np.random.Generator) -> gtsam.Values: ...


class StartSet(Protocol):
    """Domain verification starts: a fixed list of starts for G[keys] (each a `gtsam.Values` holding `keys`)."""

    def __call__(self, nlp: FactoredNLP, keys: Sequence[int]) -> list[gtsam.Values]: ...


class SearchSolve(Protocol):
    """One solve a `Search` asks for: G[subset] from `start`, afresh or not; the solution or None."""

    def __call__(self, subset: Sequence[int], start: gtsam.Values, fresh: bool = False) -> gtsam.Values | None: ...


class Search(Protocol):
    """A domain's search for a solution of G[keys] that LM from the plain starts missed.

    `solve(subset, start)` is one counted LM run on G[subset] from `start` (a `gtsam.Values` holding at
    least `subset`): the solution when it satisfies the criterion, else None; a subset already known feasible
    may be answered with the solution on record. `solve(subset, start, True)` always runs from `start`: a
    search that backtracks needs another solution, not the remembered one. The search may solve smaller
    sets on the way (a plan keyframe by keyframe, say) and returns True iff it solved G[keys] itself.
    """

    def __call__(self, nlp: FactoredNLP, keys: Sequence[int], solve: SearchSolve) -> bool: ...


@dataclass(frozen=True)
class LMConfig:
    """One Levenberg–Marquardt run: its iteration caps, its stall rule and its damping."""

    max_iterations: int = 100  # cap of the first run
    restart_iterations: int = 30  # cap of each restart
    # Cap of each verification start (None: the first run's). A verification start is a claim's last test, and LM from
    # a far start is slow but steady: 5 of 14 starts that refuted manipulation conflicts ran past 30 iterations,
    # while a failing start stalls after about 20 either way (bench/studies/bench_restart_length.py, docs/verification.md).
    verify_iterations: int | None = None
    stall_window: int = 10  # a run stops when its error fell by less than stall_decrease
    stall_decrease: float = 1e-3  # (relative) over the last stall_window iterations
    # Stop the first run (from the warm start) when its error, falling at its last step's rate until the iteration cap,
    # would still be above the criterion's sufficient level: it ends infeasible unless LM speeds up. Pose-graph LM from
    # its odometry start slows as it converges; from a far start, or on a manipulation plan, it may speed up after a
    # plateau, so restarts never stop this way and it is off by default (docs/slam.md, "Runs out of reach").
    stop_out_of_reach: bool = False
    lambda_initial: float = 1e-3
    lambda_upper_bound: float = 1e7
    # GTSAM's default damping is a fixed factor 10 on lambda and lambda * I. With `adaptive_lambda` lambda follows
    # the gain ratio of each step (Nielsen's rule); with `diagonal_damping` it scales diag(JᵀJ) (Marquardt's), so
    # joint angles and poses of different scales are damped alike.
    adaptive_lambda: bool = False
    diagonal_damping: bool = False


@dataclass(frozen=True)
class RestartConfig:
    """The runs after a failed first one: how many, and from where."""

    count: int = 2  # LM runs from perturbed initial values when the first fails
    perturbation: float = 0.5  # tangent-space std of restart r's perturbation: a multiple of this
    cycle: int = 0  # 0: restart r's std is r × perturbation; k > 0: 1..k × perturbation, repeated
    # None: a restart perturbs every variable of the set; h >= 0: only those within h hops of the best
    # run's worst constraint (0: that constraint's own variables), the rest kept at that run's values.
    hops: int | None = None
    sampler: Sampler | None = None  # a domain's restarts: every even restart draws its start from it


@dataclass(frozen=True)
class VerifyConfig:
    """What a conflict must fail before an extractor returns it: its confirmation, then its verification."""

    confirm_restarts: int = 30  # restarts before a conflict's infeasibility is confirmed (once per conflict)
    confirm_subsets: int = 0  # one-smaller subsets solved afresh as confirmation starts (stronger, slower)
    # Global restarts a conflict must also fail (`FeasibilityOracle.verify`): every variable perturbed by
    # r × perturbation, r = 1..n, from a seed stream of their own. Local restarts keep most of a failed run and miss
    # solutions far from it: 12 of these proved 8 of the 11 labelled Train conflicts feasible that
    # bench/bench_labels.py's attack proves feasible (0: off).
    restarts: int = 0
    # More global restarts for a conflict of more than `large_conflict` variables (0: no more). LM's false
    # "infeasible" answers grow with the set: on the held-out Train set's ten-conflict labels the 40-restart attack
    # of bench/bench_labels.py proved 14 of 19 conflicts over 8 variables feasible, and none of the 35 smaller ones.
    restarts_large: int = 0
    large_conflict: int = 8
    # Starts a domain knows to try (`StartSet`), after the global restarts: for manipulation, every held block's
    # grasp turned to another face (`manip_factors.restarts.grasp_turns`), which Gaussian perturbation almost never
    # reaches (None: none).
    starts: StartSet | None = None
    search: Search | None = None  # a domain's search the conflict must also survive, tried first (None: none)


@dataclass(frozen=True)
class ExtractionPolicy:
    """How hard an extractor works on a set before it calls it unsettled."""

    # A domain's search for a solution (`Search`), tried on a set before it is called unsettled: LM calls it
    # infeasible, yet no minimal conflict inside survives its checks. A solution found is a certificate.
    search: Search | None = None
    # A cheaper search for a set that an extractor would otherwise reduce as it is though it holds most of the problem
    # (`guided_conflicts`' `search_share`): there a search that fails costs more than anywhere else (None: `search`).
    probe: Search | None = None
    # The search also runs once on the whole problem when a reduced conflict is first refuted: a refutation says
    # LM's infeasible answers on this problem are unreliable, and a solution of the whole settles every set in it.
    search_on_refutation: bool = True
    # Reductions an extractor tries before it calls a set unsettled (`reduce_confirmed`): first on
    # provisional answers (while screening), then on full answers only; each result is confirmed and verified.
    screened_attempts: int = 3
    strict_attempts: int = 2
    # After a reduction's conflict is refuted, one LM run on the whole set from that conflict's solution
    # (the other variables at their initial values; `FeasibilityOracle.solve_from`). On 12 Train plans that
    # the labeller skipped as unsettled it solved 4, which are then labelled feasible; on 12 labelled ones it
    # changed no conflict and cost 3 solves (bench/bench_label_speed.py's variant "no_retry" turns it off).
    retry_from_refuted: bool = True
    # Reductions of the set where the search stalled (`FeasibilityOracle.stalled`) before a set is called unsettled.
    # Each refuted one steers the next: its solution is certified, and the screening answers on its supersets,
    # which LM gave from the start that failed on it, are dropped.
    stalled_attempts: int = 3


_CONCERNS = {"lm": LMConfig, "restarts": RestartConfig, "verify": VerifyConfig, "policy": ExtractionPolicy}


@dataclass(frozen=True)
class SolverConfig:
    """How the oracle solves and judges a subgraph, by concern. Frozen: share it freely."""

    criterion: Criterion = field(default_factory=ResidualCriterion)
    lm: LMConfig = field(default_factory=LMConfig)
    restarts: RestartConfig = field(default_factory=RestartConfig)
    verify: VerifyConfig = field(default_factory=VerifyConfig)
    policy: ExtractionPolicy = field(default_factory=ExtractionPolicy)
    seed: int = 0

    def replace(self, **changes: Any) -> SolverConfig:
        """A copy with some fields changed; a concern takes its new value or a dict of the fields that change in it:
        `config.replace(lm={"max_iterations": 50}, restarts={"count": 0}, seed=1)`."""
        out: dict[str, Any] = {}
        for name, value in changes.items():
            if name in _CONCERNS and isinstance(value, dict):
                unknown = sorted(set(value) - {f.name for f in fields(_CONCERNS[name])})
                if unknown:
                    raise TypeError(f"{_CONCERNS[name].__name__} has no field {', '.join(unknown)}")
                out[name] = dataclasses.replace(getattr(self, name), **value)
            else:
                out[name] = value
        return dataclasses.replace(self, **out)


@dataclass
class SolveResult:
    """The outcome of one oracle call on G[X']."""

    feasible: bool
    worst_constraint: int | None
    worst_score: float
    error: float
    iterations: int
    runs: int
    seconds: float
    values: gtsam.Values


def _max_sigma(nlp: FactoredNLP, index: int) -> float | None:
    cache = nlp.__dict__.setdefault("_max_sigma_cache", {})
    if index not in cache:
        try:
            cache[index] = float(np.max(nlp.factor(index).noiseModel().sigmas()))  # type: ignore[attr-defined]
        except (AttributeError, RuntimeError, TypeError):
            cache[index] = None
    return cache[index]


def _lm_params(config: SolverConfig, error_tol: float) -> gtsam.LevenbergMarquardtParams:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(config.lm.max_iterations)
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(0.0)
    params.setErrorTol(error_tol)
    params.setlambdaInitial(config.lm.lambda_initial)
    params.setlambdaUpperBound(config.lm.lambda_upper_bound)
    params.setUseFixedLambdaFactor(not config.lm.adaptive_lambda)
    params.setDiagonalDamping(config.lm.diagonal_damping)
    return params


def _run_lm(
    graph: gtsam.NonlinearFactorGraph,
    start: gtsam.Values,
    params: gtsam.LevenbergMarquardtParams,
    config: SolverConfig,
    cap: int,
    out_of_reach: bool = False,
) -> tuple[gtsam.Values, int]:
    """LM step by step under our stopping rule; returns the values and the iterations used.

    Stops when the error reaches the criterion's sufficient level, when LM's own rule stops
    it (a rejected step at the largest damping), at the iteration cap, when the error fell
    by less than `stall_decrease` (relative) over the last `stall_window` iterations, or, with
    `out_of_reach`, when the last step's rate kept up to the cap would not reach that level.
    """
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, params)
    threshold = params.getErrorTol()
    history = [optimizer.error()]
    while len(history) <= cap and history[-1] > threshold:
        optimizer.iterate()
        error = optimizer.error()
        if error >= history[-1] and optimizer.lambda_() >= config.lm.lambda_upper_bound:
            break
        history.append(error)
        if out_of_reach and _out_of_reach(history, cap, threshold):
            break
        if len(history) > config.lm.stall_window:
            before = history[-1 - config.lm.stall_window]
            if before - error < config.lm.stall_decrease * before:
                break
    return optimizer.values(), optimizer.iterations()


def _out_of_reach(history: Sequence[float], cap: int, level: float) -> bool:
    """Whether the errors so far, falling on at the last step's rate for the iterations left to `cap`, stay above `level`."""
    error, before = history[-1], history[-2]
    return 0.0 < error < before and error * (error / before) ** (cap + 1 - len(history)) > level


def restart_scale(config: SolverConfig, run: int) -> float:
    """The perturbation std of restart `run` >= 1: growing with r, or cycling through 1..k multiples.

    Linear growth (the default) turns late restarts of a long confirmation into random noise
    (std 15 at r = 30 for joint angles and rotations); a cycle keeps drawing fresh starts at
    useful scales. On 36 labelled Train conflicts, 30 cycled restarts proved feasible 18 of the
    20 that bench/bench_labels.py's attack proves feasible, and none of the other 16.
    """
    k = config.restarts.cycle
    return config.restarts.perturbation * (run if k <= 0 else 1 + (run - 1) % k)


def _seed_for(config: SolverConfig, keys: Sequence[int], run: int, stream: int = 0) -> np.random.Generator:
    """The generator of restart `run` on these keys: the same whichever runs came before it.

    `stream` > 0 gives another family of generators (the verification's) for the same runs.
    """
    return np.random.default_rng([config.seed, keys_digest(keys), run] + ([stream] if stream else []))


def keys_digest(keys: Iterable[int]) -> int:
    """A stable 32-bit digest of a set of keys: the part of a generator's seed that names the set."""
    return zlib.crc32(np.asarray(sorted(keys), dtype=np.int64).tobytes())


_VERIFY_STREAM = 1


def verification_count(config: SolverConfig, size: int) -> int:
    """Global verification restarts for a set of `size` variables: `verify.restarts`, more for a large one."""
    if size > config.verify.large_conflict:
        return max(config.verify.restarts, config.verify.restarts_large)
    return config.verify.restarts


def verification_starts(nlp: FactoredNLP, keys: Sequence[int], config: SolverConfig) -> list[gtsam.Values]:
    """The verification starts of G[keys]: `verification_count` global ones (the initial values, every key
    perturbed), then the domain's (`config.verify.starts`).

    Seeded by the keys on a stream apart from the restarts', so a conflict's verification is the
    same whenever it is asked for and does not repeat a start its solves already tried.
    """
    keys = sorted(keys)
    count = verification_count(config, len(keys))
    initial = nlp.values.extract(keys)
    starts = [
        perturbed(initial, keys, config.restarts.perturbation * run, _seed_for(config, keys, run, _VERIFY_STREAM))
        for run in range(1, count + 1)
    ]
    if config.verify.starts is not None:
        starts += [start.extract(keys) for start in config.verify.starts(nlp, keys)]
    return starts


def solve(
    nlp: FactoredNLP, variables: Iterable[int] | None, config: SolverConfig, stop_at_infeasible: bool = False
) -> SolveResult:
    """Solve G[X'] and judge it with `config.criterion`, one connected component at a time.

    Components are independent problems; solving them apart keeps one LM damping schedule,
    one stopping test and one restart budget per problem, so the verdict on a component never
    depends on what else was in the subgraph (which a joint LM run does). Feasible iff every
    component is; with `stop_at_infeasible`, components after the first infeasible one are skipped.
    """
    start = time.perf_counter()
    chosen = nlp.keys if variables is None else sorted(set(variables))
    parts: list[SolveResult] = []
    for component in sorted(nlp.connected_components(chosen), key=len):
        parts.append(solve_component(nlp, sorted(component), config))
        if stop_at_infeasible and not parts[-1].feasible:
            break
    if len(parts) == 1:
        parts[0].seconds = time.perf_counter() - start
        return parts[0]
    values = gtsam.Values()
    for p in parts:
        values.insert(p.values)
    worst = max(parts, key=lambda p: p.worst_score)
    return SolveResult(
        all(p.feasible for p in parts),
        worst.worst_constraint,
        worst.worst_score,
        sum(p.error for p in parts),
        sum(p.iterations for p in parts),
        sum(p.runs for p in parts),
        time.perf_counter() - start,
        values,
    )


def solve_component(
    nlp: FactoredNLP,
    chosen: list[int],
    config: SolverConfig,
    warm: gtsam.Values | None = None,
    runs: Sequence[int | gtsam.Values] | None = None,
    stuck: SolveResult | None = None,
    start_cap: int | None = None,
) -> SolveResult:
    """LM (plus restarts) on G[chosen] as one problem; `chosen` should be connected.

    The first run starts from `warm` (a warm start holding every key; default: the NLP's
    initial values); restart r perturbs the NLP's own initial values by `restart_scale(config, r)`,
    with a generator seeded by the keys, so a run is the same whenever it is asked for.
    `runs` lists the runs to try in order until one succeeds (default 0..restarts): an int is
    run r, a `gtsam.Values` a start of its own (holding every key; a restart's iteration cap).
    The oracle screens with run 0 alone and confirms a conflict with witness starts and restarts.
    A start of its own runs under `start_cap` iterations (default: a restart's cap); verification gives it more.

    Local restarts (`config.restarts.hops` not None): a restart re-draws only the variables within that
    many hops of the best run's worst constraint (from the initial values, perturbed) and keeps the
    rest where the best run left them; `stuck`, a failed result on this very set from an earlier
    call, is the best run to begin with. On a large set a global restart breaks far more than it
    mends: on Train NLPs less one variable (59-95 variables; an ad-hoc measurement), 30 cycled
    global restarts never succeeded where run 0 had failed.
    """
    start = time.perf_counter()
    factors = nlp.induced_constraints(chosen)
    if not factors:
        return SolveResult(True, None, 0.0, 0.0, 0, 0, time.perf_counter() - start, nlp.values.extract(chosen))
    graph = nlp.subgraph(factors)
    keys = sorted({k for i in factors for k in nlp.constraints[i].keys})
    initial = nlp.values.extract(keys)
    first = initial if warm is None else warm.extract(keys)
    params = _lm_params(config, config.criterion.sufficient_error(nlp, factors))

    best: tuple[Verdict, float, gtsam.Values] | None = None
    if stuck is not None and not stuck.feasible and stuck.worst_constraint is not None:
        # a copy: the values returned below get the free keys inserted, and `stuck` stays the caller's
        best = (Verdict(False, stuck.worst_constraint, stuck.worst_score), stuck.error, stuck.values.extract(keys))
    iterations = used_runs = 0
    for run in range(1 + config.restarts.count) if runs is None else runs:
        # restarts and starts of their own begin far away, where LM may speed up late: never stopped out of reach
        cap, out_of_reach = config.lm.restart_iterations, False
        if isinstance(run, gtsam.Values):
            start_values = run.extract(keys)
            cap = cap if start_cap is None else start_cap
        elif run > 0 and config.restarts.sampler is not None and run % 2 == 0:
            start_values = config.restarts.sampler(nlp, keys, _seed_for(config, keys, run)).extract(keys)
        elif run > 0 and config.restarts.hops is not None and best is not None and best[0].worst_constraint is not None:
            worst = nlp.constraints[best[0].worst_constraint]
            around = nlp.neighborhood(worst.keys, config.restarts.hops, keys)
            redrawn = perturbed(initial, around, restart_scale(config, run), _seed_for(config, keys, run))
            start_values = best[2].extract(keys)
            start_values.update(redrawn.extract(around))
        elif run > 0:
            rng = _seed_for(config, keys, run)
            start_values = perturbed(initial, keys, restart_scale(config, run), rng)
        else:
            start_values, cap, out_of_reach = first, config.lm.max_iterations, config.lm.stop_out_of_reach
        result, used = _run_lm(graph, start_values, params, config, cap, out_of_reach)
        iterations += used
        used_runs += 1
        verdict = config.criterion.judge(nlp, factors, result)
        if best is None or verdict.worst_score < best[0].worst_score:
            best = (verdict, graph.error(result), result)
        if verdict.feasible:
            break
    assert best is not None  # the loop runs at least once
    verdict, error, values = best
    solved = set(keys)
    free = [k for k in chosen if k not in solved]
    if free:
        values.insert(nlp.values.extract(free))
    return SolveResult(
        verdict.feasible,
        verdict.worst_constraint,
        verdict.worst_score,
        error,
        iterations,
        used_runs,
        time.perf_counter() - start,
        values,
    )
