"""`fnlp generate`: random manipulation NLPs of a setting, labelled with their minimal conflicts.

NLP number i of a run with --seed S is `random_problem(setting, S + i)`, so the dataset is
the same whatever the workers or backend. Each NLP gets up to --max-conflicts minimal
conflicts from a hitting-set tree over the Expert reducer (temporal-prefix search, then
QuickXplain), all through one `FeasibilityOracle` that answers supersets of a known-infeasible
set and subsets of a known-feasible one without solving. Results go to a resumable dataset
folder (`gnn.dataset`), each labelled NLP synced to disk as it is done: a rerun of the same
command continues where it stopped, and an interrupt or a kill loses only the NLPs in progress.

    python -m manip_factors.datagen --setting train --n 4800 --seed 0 --out data/train --workers 2
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from gnn.dataset import DatasetWriter, Schema, labelling_cost, load_dataset
from gtsam_fnlp import FactoredNLP, FeasibilityOracle, SolverConfig
from gtsam_fnlp.errors import FnlpError
from gtsam_fnlp.extras import missing_extra
from gtsam_fnlp.records import GraphRecord
from manip_factors.features import FEATURE_DIM
from manip_factors.generate import SETTINGS
from manip_factors.kinds import CONSTRAINT_KINDS, VARIABLE_KINDS

SCHEMA = Schema(VARIABLE_KINDS, CONSTRAINT_KINDS, FEATURE_DIM)
PAPER_SETTINGS = ("train", "blocks", "robots", "actions")
PAPER_SIZE = {"train": 4800, "blocks": 500, "robots": 500, "actions": 500}  # NLPs per setting in the paper
# NLPs per setting of the paper-size commands (docs/results.md): the paper's sets and a held-out Train set of 500
PAPER_COMMANDS = {**PAPER_SIZE, "train": PAPER_SIZE["train"] + 500}


def paper_size_hours(seconds_per_nlp: Mapping[str, float], counts: Mapping[str, int] = PAPER_SIZE) -> float:
    """Hours for `counts` NLPs per setting (the paper's sets by default), at these seconds per NLP."""
    return sum(counts[s] * t for s, t in seconds_per_nlp.items() if s in counts) / 3600


def label_nlp(
    nlp: FactoredNLP,
    max_conflicts: int,
    reducer: str = "expert",
    whole_first: bool = True,
    max_solves: int | None = None,
    known: Sequence[frozenset[int]] = (),
) -> tuple[list, FeasibilityOracle]:
    """Up to `max_conflicts` minimal conflicts (with their stats) and the oracle that found them.

    `whole_first` (Expert only; the default): the plan's restarts before the prefix search, not
    only when no prefix is infeasible (`manip_factors.expert.expert_reducer`). `max_solves`: the
    labelling's budget; `SolveBudgetError` when it is spent before a first conflict (or feasibility).
    `known`: conflicts an earlier labelling found, which lead the result at no solve (`enumerate_conflicts`).
    """
    from gtsam_fnlp.extract import enumerate_conflicts, quickxplain
    from manip_factors.expert import expert_reducer

    oracle = FeasibilityOracle(nlp, screen=True, max_solves=max_solves)
    reduce = expert_reducer(nlp, whole_first) if reducer == "expert" else quickxplain
    return enumerate_conflicts(oracle, nlp.keys, reduce, max_conflicts, known), oracle


def label_problem(
    setting: str,
    seed: int,
    max_conflicts: int,
    reducer: str = "expert",
    whole_first: bool = True,
    max_solves: int | None = None,
    config: SolverConfig | None = None,
    known: GraphRecord | None = None,
) -> GraphRecord:
    """The labelled record of NLP `seed` of `setting`; raises on a problem the generator cannot make.

    `config`: the solver of the labelling (default `manip_factors.builder.LABEL_SOLVER`), for benchmarks.
    `known`: this NLP's record from an earlier labelling, whose conflicts are kept and extended (its verdict
    "feasible" is kept as it is); its solves and seconds are added to this labelling's (`extend_meta`).
    """
    from manip_factors.builder import LABEL_SOLVER, build_nlp
    from manip_factors.features import pose7
    from manip_factors.generate import random_problem

    scene, actions = random_problem(setting, seed)
    nlp = build_nlp(scene, actions, config or LABEL_SOLVER)
    before = known_conflicts(nlp, known, seed) if known is not None else []
    start = time.perf_counter()
    found, solves = [], 0  # a record proven feasible before has nothing to extend
    if known is None or not known.feasible:
        found, oracle = label_nlp(nlp, max_conflicts, reducer, whole_first, max_solves, before)
        solves = oracle.solves
    seconds = time.perf_counter() - start
    params = {r.name: pose7(r.pose3).tolist() for r in scene.robots}
    params.update({o.name: pose7(scene.start_pose(o.name)).tolist() for o in scene.objects})
    variables = [nlp.variables[k] for k in nlp.keys]
    meta = {
        "setting": setting,
        "seed": seed,
        "scene": scene.to_dict(),
        "actions": [a.to_dict() for a in actions],
        "builder": nlp.meta["builder"],
        "steps": [int(v.meta["step"]) for v in variables],
        "entities": [str(v.meta["entity"]) for v in variables],
        "entity_params": [params[str(v.meta["entity"])] for v in variables],
        "names": [v.name for v in variables],
        "feasible": not found,
        "solves": solves,
        "seconds": seconds,
        "conflict_solves": [s.solves for _, s in found],
        "reducer": reducer,
    }
    if max_solves:  # the budget ended the search: conflicts past it may be missing from this record
        meta["budget_spent"] = solves >= max_solves
    if known is not None:
        meta = extend_meta(meta, known.meta, len(before))
    return GraphRecord.from_nlp(nlp, [c for c, _ in found], meta=meta)


def known_conflicts(nlp: FactoredNLP, known: GraphRecord, seed: int) -> list[frozenset[int]]:
    """`known`'s conflicts as keys of `nlp`, refused unless `nlp` has the very variables `known` was labelled on."""
    names = [nlp.variables[k].name for k in nlp.keys]
    if known.meta.get("seed") != seed or known.meta.get("names") != names:
        raise FnlpError(
            f"NLP {seed}: the record to extend (seed {known.meta.get('seed')}) holds other variables "
            "than the installed builder makes; label it from scratch"
        )
    return [frozenset(nlp.keys[i] for i in c) for c in known.conflicts]


def extend_meta(meta: dict[str, Any], old: Mapping[str, Any], reused: int) -> dict[str, Any]:
    """`meta` of an extended labelling: the earlier labelling's cost added, its conflicts' solves kept.

    The solves and seconds of this run alone go to "extension", so a set says what each labelling cost.
    """
    extension = {"solves": meta["solves"], "seconds": meta["seconds"], "reused_conflicts": reused}
    return {
        **meta,
        "solves": old["solves"] + meta["solves"],
        "seconds": old["seconds"] + meta["seconds"],
        "conflict_solves": [*old["conflict_solves"][:reused], *meta["conflict_solves"][reused:]],
        "extension": extension,
    }


# index, setting, seed, max_conflicts, reducer, max_solves (0: none), and with --extend the NLP's earlier
# record, or the reason the earlier labelling skipped it
Job = tuple[int, str, int, int, str, int, GraphRecord | dict[str, Any] | None]
Result = tuple[int, GraphRecord | None, dict[str, Any] | None]  # index, record or None, skip reason


def label_or_skip(
    setting: str, seed: int, max_conflicts: int, **options: Any
) -> tuple[GraphRecord | None, dict[str, Any] | None]:
    """`label_problem`, or why NLP `seed` was skipped (the error's type and message) and the seconds spent on it.

    A skip costs its time too. Manifests written before the "error" field have the type as the reason's prefix.
    """
    start = time.perf_counter()
    try:
        return label_problem(setting, seed, max_conflicts, **options), None
    except (RuntimeError, FnlpError) as err:  # generator gave up; builder refused the plan; no conflict settled; budget
        return None, {
            "seed": seed,
            "error": type(err).__name__,
            "reason": f"{type(err).__name__}: {err}",
            "seconds": round(time.perf_counter() - start, 3),
        }


def work(job: Job) -> Result:
    """One unit of work, for any backend: label NLP `index`, or say why it was skipped."""
    index, setting, seed, max_conflicts, reducer, max_solves, known = job
    if isinstance(known, dict):  # skipped by the labelling this one extends: skipped again, for the same reason
        return index, None, {**known, "index": index, "skipped_before": True}
    record, skip = label_or_skip(
        setting, seed, max_conflicts, reducer=reducer, max_solves=max_solves or None, known=known
    )
    return index, record, None if skip is None else {"index": index, **skip}


def _warm() -> None:
    """Load the robot models once per worker process."""
    from manip_factors.robot import Robot  # noqa: F401


def run_local(jobs: list[Job], workers: int) -> Iterator[Result]:
    """Results in completion order: in this process for one worker, else a spawn pool."""
    if workers <= 1:
        yield from map(work, jobs)
        return
    import multiprocessing as mp

    from manip_factors import datagen  # noqa: PLW0406 (by reference, also when this file runs as __main__)

    with mp.get_context("spawn").Pool(workers, initializer=datagen._warm) as pool:
        yield from pool.imap_unordered(datagen.work, jobs, chunksize=1)


def run_ray(jobs: list[Job], workers: int) -> Iterator[Result]:
    """Results in completion order from Ray: the cluster at $RAY_ADDRESS, else a local one of `workers` CPUs."""
    try:
        import ray
    except ImportError as err:
        raise missing_extra("--backend ray", ["ray"], err) from err
    started = not ray.is_initialized()
    if started:
        address = os.environ.get("RAY_ADDRESS")
        kwargs: dict[str, Any] = {} if address else {"num_cpus": max(workers, 1)}
        ray.init(address=address or None, include_dashboard=False, log_to_driver=False, **kwargs)
    from manip_factors import datagen  # noqa: PLW0406 (by reference, also when this file runs as __main__)

    task = ray.remote(num_cpus=1, max_retries=0)(datagen.work)
    todo, flight = list(reversed(jobs)), []
    limit = 2 * max(int(ray.cluster_resources().get("CPU", workers)), 1)
    try:
        while todo or flight:
            while todo and len(flight) < limit:
                flight.append(task.remote(todo.pop()))
            done, flight = ray.wait(flight, num_returns=1)
            yield ray.get(done[0])
    finally:
        for ref in flight:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


BACKENDS = {"local": run_local, "ray": run_ray}


def generate(
    setting: str,
    n: int,
    seed: int,
    out: str | Path,
    workers: int = 1,
    backend: str = "local",
    max_conflicts: int = 10,
    shard_size: int = 25,
    reducer: str = "expert",
    progress: bool = True,
    max_solves: int = 0,
    extend: str | Path | None = None,
) -> dict[str, Any]:
    """Generate (or finish) the dataset in `out`; returns its manifest.

    `max_solves` > 0 caps the solves of one NLP's labelling: an NLP that needs more is skipped
    (named in the manifest), which removes the long tail of plans LM cannot settle. A run with work to do
    appends its wall time, workers and the NLPs it wrote to the manifest's "runs", interrupted or not.
    `extend`: a dataset of the same NLPs labelled with fewer conflicts; each record keeps its conflicts and
    gets more, up to `max_conflicts` (the budget then caps only the new solves), so the first conflict is
    not paid for twice; its feasible records and skips are kept as they are.
    """
    from tqdm import tqdm

    from gnn.dataset import code_version

    if setting not in SETTINGS:
        raise FnlpError(f"unknown setting {setting!r}; known: {', '.join(SETTINGS)}")
    if max_conflicts < 1:
        raise FnlpError(f"--max-conflicts must be >= 1, got {max_conflicts}")
    if max_solves < 0:
        raise FnlpError(f"--max-solves must be >= 0 (0: no budget), got {max_solves}")
    params = {
        "setting": setting,
        "seed": seed,
        "max_conflicts": max_conflicts,
        "reducer": reducer,
        "generator": "manip_factors.generate.random_problem",
        "seed_rule": "NLP i uses seed + i",
    }
    if max_solves:  # only when set, so the datasets made before the option resume as they were
        params["max_solves"] = max_solves
    earlier: dict[int, GraphRecord | dict[str, Any]] = {}
    if extend is not None:
        params["extends"], earlier = extended_source(extend, params, n)
    writer = DatasetWriter(out, params, n, shard_size, SCHEMA, code_version())
    buffers = _journaled(writer)  # the NLPs an interrupted run finished are not labelled again
    jobs = [
        (i, setting, seed + i, max_conflicts, reducer, max_solves, earlier.get(seed + i))
        for k, done in buffers.items()
        for i in writer.range(k)
        if i not in done
    ]
    bar = tqdm(
        total=n,
        initial=n - len(jobs),
        unit="NLP",
        file=sys.stderr,
        disable=not progress,
        desc=f"{setting} {Path(out).name}",
        smoothing=0.05,
    )
    solves = kept = skipped = written = 0
    start, finished = time.perf_counter(), False
    results = BACKENDS[backend](jobs, workers)
    try:
        with _terminate_as_interrupt():
            for k in [k for k, done in buffers.items() if len(done) == len(writer.range(k))]:
                _flush(writer, k, buffers.pop(k))  # every NLP journaled, the shard not yet written
            for result in results:
                index, record, skip = result
                k = index // shard_size
                writer.append(k, index, record, skip)
                buffers[k][index] = result
                written += 1
                if record is None:
                    skipped += 1
                else:
                    solves, kept = solves + record.meta["solves"], kept + 1
                bar.update(1)
                bar.set_postfix(solves_per_kept=f"{solves / max(kept, 1):.1f}", skipped=skipped, refresh=False)
                if len(buffers[k]) == len(writer.range(k)):
                    _flush(writer, k, buffers.pop(k))
        finished = True
    finally:
        results.close()  # a generator: closing it ends the backend's pool, whose workers are terminated
        bar.close()
        # what this run cost in wall time, for `bench/tools/dataset_stats.py` (a run with nothing to do adds none)
        if jobs:
            writer.log_run(
                {
                    "wall_seconds": round(time.perf_counter() - start, 3),
                    "nlps": written,
                    "workers": workers,
                    "backend": backend,
                    "code_version": writer.manifest["code_version"],
                    "finished": finished,
                    "ended": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                }
            )
        writer.close()
    return writer.manifest


def extended_source(
    source: str | Path, params: Mapping[str, Any], n: int
) -> tuple[dict[str, Any], dict[int, GraphRecord | dict[str, Any]]]:
    """The parameters of the dataset `source` to extend, and its record (or skip) of each NLP by seed.

    Refused unless it labelled the same NLPs (setting, seeds, reducer) with fewer conflicts, covers the
    first `n`, and has the current schema.
    """
    from gnn.dataset import read_manifest, schema_of

    manifest = read_manifest(source)
    old = manifest["params"]
    for key in ("setting", "seed", "reducer", "generator", "seed_rule"):
        if old.get(key) != params[key]:
            raise FnlpError(f"--extend {source}: it was made with {key} {old.get(key)!r}, this run has {params[key]!r}")
    if old["max_conflicts"] >= params["max_conflicts"]:
        raise FnlpError(
            f"--extend {source}: it already holds up to {old['max_conflicts']} conflicts per NLP; "
            f"ask for more than that with --max-conflicts"
        )
    if schema_of(manifest) != SCHEMA:
        raise FnlpError(
            f"--extend {source}: its schema is not the installed builder's; refresh it (bench/tools/refresh_features.py)"
        )
    earlier: dict[int, GraphRecord | dict[str, Any]] = {}
    for entry in manifest["shards"].values():
        for skip in entry.get("skipped", ()):
            earlier[int(skip["seed"])] = {k: v for k, v in skip.items() if k != "index"}
    for record in load_dataset(source, allow_partial=True):
        earlier[int(record.meta["seed"])] = record
    missing = [params["seed"] + i for i in range(n) if params["seed"] + i not in earlier]
    if missing:
        raise FnlpError(
            f"--extend {source}: it has no record of {len(missing)} of the {n} NLPs "
            f"(seed {missing[0]} first); finish it or ask for fewer with --n"
        )
    return old, earlier


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """Within the block a SIGTERM (`kill PID`) stops the run as Ctrl-C does: the pool's workers end with it.

    Without this the worker processes of a killed run live on, labelling for nobody. Finished NLPs are
    kept either way. Only the main thread can take signals; elsewhere this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _journaled(writer: DatasetWriter) -> dict[int, dict[int, Result]]:
    """Per shard not yet written, the results its journal already holds (none for a fresh shard)."""
    return {k: {i: (i, record, skip) for i, (record, skip) in writer.journaled(k).items()} for k in writer.pending()}


def _flush(writer: DatasetWriter, k: int, results: dict[int, Result]) -> None:
    ordered = [results[i] for i in sorted(results)]
    records = [r for _, r, _ in ordered if r is not None]
    skipped = [s for _, _, s in ordered if s is not None]
    summary = {
        "feasible": sum(bool(r.feasible) for r in records),
        "conflicts": sum(len(r.conflicts) for r in records),
        "solves": sum(r.meta["solves"] for r in records),
        "seconds": round(sum(r.meta["seconds"] for r in records), 3),
        "skipped_seconds": round(sum(s.get("seconds", 0.0) for s in skipped), 3),
    }
    writer.write(k, records, skipped, summary)


def _cmd(args: argparse.Namespace) -> int:
    from gtsam_fnlp.cli import emit

    start = time.perf_counter()
    _defaults_from_extended(args)
    manifest = generate(
        args.setting,
        args.n,
        args.seed,
        args.out,
        args.workers,
        args.backend,
        args.max_conflicts,
        args.shard_size,
        args.reducer,
        progress=not args.no_progress,
        max_solves=args.max_solves,
        extend=args.extend,
    )
    wall = time.perf_counter() - start
    cost = labelling_cost(manifest)
    unsettled = int(manifest.get("unsettled", 0))
    doc = {
        "out": str(args.out),
        "records": manifest["records"],
        "skipped": manifest["skipped"],
        "feasible": cost["feasible"],
        "conflicts": cost["conflicts"],
        "solves": cost["solves"],
        "seconds": cost["kept_seconds"],  # worker seconds of the kept NLPs' labellings, all runs
        "skipped_seconds": cost["skipped_seconds"],
        # plans LM calls infeasible with no conflict that survives: neither feasible nor explained
        "unsettled": unsettled,
        "unsettled_share": round(unsettled / max(manifest["records"] + manifest["skipped"], 1), 4),
        "wall_seconds": round(wall, 3),  # this run's, resumed work not counted
        "complete": manifest["complete"],
    }
    emit(
        args,
        doc,
        f"{args.out}: {doc['records']} NLPs ({doc['feasible']} feasible, {doc['conflicts']} conflicts, "
        f"{doc['skipped']} skipped, {unsettled} of them unsettled), {doc['solves']} solves in "
        f"{doc['seconds']:.1f} worker-s of labelling "
        f"(+{doc['skipped_seconds']:.1f} on skipped NLPs); this run {doc['wall_seconds']:.1f} s",
    )
    return 0


def _defaults_from_extended(args: argparse.Namespace) -> None:
    """With --extend, the setting, n, seed, shard size and reducer not given are the extended dataset's."""
    if args.extend is None:
        if args.setting is None or args.n is None:
            raise FnlpError("--setting and --n are required (unless --extend names the dataset to extend)")
        defaults = {"seed": 0, "shard_size": 25, "reducer": "expert"}
    else:
        from gnn.dataset import read_manifest

        manifest = read_manifest(args.extend)
        params = manifest["params"]
        defaults = {
            "setting": params["setting"],
            "n": manifest["n"],
            "seed": params["seed"],
            "shard_size": manifest["shard_size"],
            "reducer": params["reducer"],
        }
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)


def add_parser(subparsers: Any) -> None:
    """The `gtsam_fnlp.cli` entry point: registers `fnlp generate`."""
    from gtsam_fnlp.cli import non_negative_int, positive_int

    p = subparsers.add_parser(
        "generate", help="generate and label a dataset of manipulation NLPs", description=__doc__.splitlines()[0]
    )
    p.add_argument(
        "--setting",
        choices=[*PAPER_SETTINGS, "tiny"],
        help="paper setting (§VI-A); 'tiny' is a small smoke-test setting",
    )
    p.add_argument("--n", type=positive_int, help="number of NLPs")
    p.add_argument("--seed", type=non_negative_int, help="NLP i uses seed + i (default 0)")
    p.add_argument("--out", required=True, help="dataset folder (created, or resumed if it exists)")
    p.add_argument("--workers", type=positive_int, default=1, help="NLPs labelled at once, each in its own process")
    p.add_argument(
        "--backend",
        choices=sorted(BACKENDS),
        default="local",
        help="local processes, or Ray (cluster at $RAY_ADDRESS, else a local one)",
    )
    p.add_argument("--max-conflicts", type=positive_int, default=10, help="minimal conflicts to label per NLP, at most")
    p.add_argument(
        "--shard-size",
        type=positive_int,
        help="NLPs per shard file (default 25); a resumed run keeps every finished NLP whatever the size",
    )
    p.add_argument(
        "--reducer",
        choices=("expert", "quickxplain"),
        help="single-conflict reducer inside the hitting-set tree (default expert)",
    )
    p.add_argument(
        "--max-solves",
        type=non_negative_int,
        default=0,
        help="skip an NLP whose labelling needs more solves than this (0: no budget)",
    )
    p.add_argument(
        "--extend",
        metavar="DIR",
        help="a dataset of these NLPs with fewer conflicts per NLP: keep its labels and add more, up to "
        "--max-conflicts (setting, n, seed, shard size and reducer default to its own)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(func=_cmd)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fnlp")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["generate", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except FnlpError as err:
        print(f"fnlp generate: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            "fnlp generate: interrupted; every finished NLP is kept, rerun the same command to continue",
            file=sys.stderr,
        )
        return 130


if __name__ == "__main__":
    sys.exit(main())
