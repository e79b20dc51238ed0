"""Copy a labelled dataset, keeping only the records whose every conflict survives verification.

With `--drop-conflicts` a record keeps the conflicts that survive and loses only the refuted ones
(it is skipped when none survives): for a set labelled with several conflicts per NLP, where the
later and larger conflicts are the ones verification refutes. Verification is today's
(`SolverConfig.verify_restarts`, and `verify_restarts_large` for a conflict over `large_conflict`
variables), so it can also clean a set labelled before a stronger verification. `--partial` reads
the finished shards of a set still being labelled (DST is then partial too).

`fnlp generate` now verifies each conflict before it keeps it (`SolverConfig.verify_restarts`:
global restarts on top of the confirmation). A set labelled before that may hold conflicts that
verification proves feasible; this writes DST with those records moved to the manifest's
`skipped` list (reason given), shard by shard, so DST has SRC's ranges and loads like any dataset.
A kept record is the one a rerun would label (the same path, verified); a rerun would relabel
a skipped one, which this does not do.

    python bench/verify_labels.py data/r5/train_test data/r5v/train_test --workers 2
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

from gtsam_fnlp import FeasibilityOracle
from gtsam_fnlp.dataset import DatasetWriter, code_version, read_manifest, read_shard, schema_of
from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.records import GraphRecord


def check_record(record: GraphRecord, drop_conflicts: bool = False) -> tuple[GraphRecord | None, dict[str, Any] | None]:
    """The record as verification leaves it, or None and why it is skipped.

    By default any refuted conflict skips the record (verification stops at the first); with
    `drop_conflicts` only the refuted conflicts go (their positions in meta["refuted_conflicts"]) and
    the record is skipped when none survives.
    """
    from gtsam_fnlp.io import rebuild_record as rebuild

    if not record.conflicts:
        return record, None
    nlp = rebuild(record)
    oracle = FeasibilityOracle(nlp, screen=True)
    wrong = []
    for j, conflict in enumerate(record.conflicts):
        if not oracle.verify(nlp.keys[i] for i in conflict):
            wrong.append(j)
            if not drop_conflicts:
                break
    if not wrong:
        return record, None
    kept = [c for j, c in enumerate(record.conflicts) if j not in wrong] if drop_conflicts else []
    if not kept:
        n = len(record.conflicts[wrong[0]])
        return None, {"seed": record.meta.get("seed"), "error": "RefutedLabel",
                      "reason": f"RefutedLabel: conflict {wrong[0]} ({n} variables) solved feasible by verification restarts"}
    return dataclasses.replace(record, conflicts=kept, meta={**record.meta, "refuted_conflicts": wrong}), None


def verify_dataset(src: str | Path, dst: str | Path, workers: int = 1, drop_conflicts: bool = False,
                   partial: bool = False) -> dict[str, Any]:
    """Write DST from SRC (resumable: finished shards of DST are kept); returns DST's manifest."""
    from tqdm import tqdm

    src, manifest = Path(src), read_manifest(src)
    if not manifest.get("complete") and not partial:
        raise FileFormatError(f"{src}: incomplete dataset; finish it first (or pass --partial)")
    schema = schema_of(manifest)
    params = {**manifest["params"], "verified_from": str(src), **({"drop_conflicts": True} if drop_conflicts else {})}
    writer = DatasetWriter(dst, params, manifest["n"], manifest["shard_size"], schema, code_version())
    check = functools.partial(check_record, drop_conflicts=drop_conflicts)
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


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--drop-conflicts", action="store_true", help="keep a record's surviving conflicts, drop the refuted ones")
    p.add_argument("--partial", action="store_true", help="the finished shards of a set still being labelled")
    args = p.parse_args(argv)
    m = verify_dataset(args.src, args.dst, args.workers, args.drop_conflicts, args.partial)
    print(json.dumps({"dst": args.dst, "records": m["records"], "skipped": m["skipped"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
