"""Copy a labelled dataset, keeping only the records whose every conflict survives verification.

With `--drop-conflicts` a record keeps the conflicts that survive and loses only the refuted ones
(it is skipped when none survives): for a set labelled with several conflicts per NLP, where the
later and larger conflicts are the ones verification refutes. Verification is the current labeller's
(`SolverConfig.verify.restarts`, and `verify.restarts_large` for a conflict over `large_conflict`
variables), so it can also clean a set labelled before a stronger verification. `--partial` reads
the finished shards of a set still being labelled (DST is then partial too).

`fnlp generate` now verifies each conflict before it keeps it (`SolverConfig.verify.restarts`:
global restarts on top of the confirmation). A set labelled before that may hold conflicts that
verification proves feasible; this writes DST with those records moved to the manifest's
`skipped` list (reason given), shard by shard, so DST has SRC's ranges and loads like any dataset.
A kept record is the one a rerun would label (the same path, verified); a rerun would relabel
a skipped one, which this does not do.

    python bench/tools/verify_labels.py DATA_DIR/train_test VERIFIED_DIR/train_test --workers 2

`--relabel` labels a record with a refuted conflict again instead of skipping it: the current labeller, along
SRC's own path (its `max_conflicts`, `reducer` and `max_solves`, after the labelling SRC extends, if any), so the
record is the one a rerun of SRC's commands would write; a record it cannot label is skipped with the reason.
A record whose every conflict survives is kept as it is: a rerun would take the same path to the same labels.
`--refresh` also gives each kept record the current builder's features, from the NLP verification builds anyway
(`bench/tools/refresh_features.py` in the same pass). Without it a relabelled record has the current features and the others
SRC's: pass it when z⁰ changed since SRC was written.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

from refresh_features import refreshable, refreshed

from gnn.dataset import DatasetWriter, code_version, read_manifest, read_shard, schema_of
from gtsam_fnlp import FeasibilityOracle
from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.records import GraphRecord


def label_along(params: dict[str, Any], setting: str, seed: int) -> tuple[GraphRecord | None, dict[str, Any] | None]:
    """NLP `seed` labelled as a set made with `params` labels it (an extended set: its source's labelling first)."""
    from manip_factors.datagen import label_or_skip

    known = None
    if "extends" in params:
        known, skip = label_along(params["extends"], setting, seed)
        if known is None:
            return None, skip
    return label_or_skip(
        setting,
        seed,
        params["max_conflicts"],
        reducer=params.get("reducer", "expert"),
        max_solves=params.get("max_solves") or None,
        known=known,
    )


def check_record(
    record: GraphRecord, drop_conflicts: bool = False, relabel: dict[str, Any] | None = None, refresh: bool = False
) -> tuple[GraphRecord | None, dict[str, Any] | None]:
    """The record as verification leaves it, or None and why it is skipped.

    By default any refuted conflict skips the record (verification stops at the first); with
    `drop_conflicts` only the refuted conflicts go (their positions in meta["refuted_conflicts"]) and
    the record is skipped when none survives; with `relabel` (SRC's params) it is labelled again
    (`label_along`), its refuted conflicts' positions in meta["relabelled"]. With `refresh` a kept record has
    the current builder's features (`refresh_features.refreshed`).
    """
    from gtsam_fnlp.io import rebuild_record as rebuild

    if not record.conflicts and not refresh:
        return record, None
    nlp = rebuild(record)
    if refresh:
        record = refreshed(record, nlp)
    oracle = FeasibilityOracle(nlp, screen=True)
    wrong = []
    for j, conflict in enumerate(record.conflicts):
        if not oracle.verify(nlp.keys[i] for i in conflict):
            wrong.append(j)
            if not (drop_conflicts or relabel):
                break
    if not wrong:
        return record, None
    if relabel is not None:
        fresh, skip = label_along(relabel, record.meta["setting"], record.meta["seed"])
        if fresh is None:
            return None, {**skip, "relabelled": wrong}
        return dataclasses.replace(fresh, meta={**fresh.meta, "relabelled": wrong}), None
    kept = [c for j, c in enumerate(record.conflicts) if j not in wrong] if drop_conflicts else []
    if not kept:
        n = len(record.conflicts[wrong[0]])
        return None, {
            "seed": record.meta.get("seed"),
            "error": "RefutedLabel",
            "reason": f"RefutedLabel: conflict {wrong[0]} ({n} variables) solved feasible by verification restarts",
        }
    return dataclasses.replace(record, conflicts=kept, meta={**record.meta, "refuted_conflicts": wrong}), None


def verify_dataset(
    src: str | Path,
    dst: str | Path,
    workers: int = 1,
    drop_conflicts: bool = False,
    partial: bool = False,
    relabel: bool = False,
    refresh: bool = False,
) -> dict[str, Any]:
    """Write DST from SRC (resumable: finished shards of DST are kept); returns DST's manifest."""
    from tqdm import tqdm

    src, manifest = Path(src), read_manifest(src)
    if not manifest.get("complete") and not partial:
        raise FileFormatError(f"{src}: incomplete dataset; finish it first (or pass --partial)")
    schema = schema_of(manifest)
    if drop_conflicts and relabel:
        raise ValueError("--drop-conflicts and --relabel are two answers to one refuted conflict: choose one")
    if relabel and "max_conflicts" not in manifest["params"]:
        raise FileFormatError(
            f"{src}: its manifest does not say how it was labelled (no max_conflicts): cannot relabel"
        )
    options = {"drop_conflicts": True} if drop_conflicts else {"relabel": True} if relabel else {}
    params = {**manifest["params"], "verified_from": str(src), **options, **({"refresh": True} if refresh else {})}
    written = refreshable(src, schema) if refresh else schema
    writer = DatasetWriter(dst, params, manifest["n"], manifest["shard_size"], written, code_version())
    check = functools.partial(
        check_record, drop_conflicts=drop_conflicts, relabel=manifest["params"] if relabel else None, refresh=refresh
    )
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    bar = tqdm(total=manifest["n"], unit="NLP", file=sys.stderr, desc=f"verify {src.name}")
    try:
        for k in writer.pending():
            entry = manifest["shards"].get(str(k))
            if entry is None:  # not labelled yet in a partial SRC
                continue
            records = read_shard(src / entry["file"], schema, entry["first"], entry["count"])
            results = list(pool.imap(check, records)) if pool else [check(r) for r in records]
            kept = [r for r, _ in results if r is not None]
            skipped = list(entry.get("skipped", [])) + [why for _, why in results if why is not None]
            summary = {key: entry[key] for key in ("solves", "seconds", "skipped_seconds") if key in entry}
            summary.update(feasible=sum(bool(r.feasible) for r in kept), conflicts=sum(len(r.conflicts) for r in kept))
            writer.write(k, kept, skipped, summary)
            bar.update(len(records) + len(entry.get("skipped", [])))
    finally:
        bar.close()
        if pool:
            pool.close()
    return writer.manifest


def refuted(dst: str | Path) -> dict[str, int]:
    """How many records of DST had a conflict refuted, and how many such conflicts (a skip by the default mode
    counts its first refuted conflict only)."""
    from gnn.dataset import load_dataset

    marks = [r.meta.get("relabelled", r.meta.get("refuted_conflicts")) for r in load_dataset(dst)]
    marks = [m for m in marks if m]
    skips = [
        s
        for e in read_manifest(dst)["shards"].values()
        for s in e.get("skipped", [])
        if "relabelled" in s or s.get("error") == "RefutedLabel"
    ]
    return {
        "refuted_records": len(marks) + len(skips),
        "refuted_conflicts": sum(map(len, marks)) + sum(len(s.get("relabelled", [0])) for s in skips),
        "refuted_and_skipped": len(skips),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument(
        "--drop-conflicts", action="store_true", help="keep a record's surviving conflicts, drop the refuted ones"
    )
    p.add_argument("--partial", action="store_true", help="the finished shards of a set still being labelled")
    p.add_argument("--relabel", action="store_true", help="label a record with a refuted conflict again, as SRC was")
    p.add_argument("--refresh", action="store_true", help="give each kept record the current builder's features")
    args = p.parse_args(argv)
    if args.drop_conflicts and args.relabel:
        p.error("--drop-conflicts and --relabel are two answers to one refuted conflict: choose one")
    m = verify_dataset(args.src, args.dst, args.workers, args.drop_conflicts, args.partial, args.relabel, args.refresh)
    print(json.dumps({"dst": args.dst, "records": m["records"], "skipped": m["skipped"], **refuted(args.dst)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
