"""Copy a labelled dataset, keeping only the records whose every conflict survives verification.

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
import json
import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

from gtsam_fnlp import FeasibilityOracle
from gtsam_fnlp.dataset import DatasetWriter, code_version, read_manifest, read_shard, schema_of
from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.records import GraphRecord


def refuted(record: GraphRecord) -> dict[str, Any] | None:
    """Why the record's label is wrong (a conflict solved feasible by verification), or None."""
    from gnn.bench import rebuild

    if not record.conflicts:
        return None
    nlp = rebuild(record)
    oracle = FeasibilityOracle(nlp, screen=True)
    for j, conflict in enumerate(record.conflicts):
        if not oracle.verify(nlp.keys[i] for i in conflict):
            return {"seed": record.meta.get("seed"), "reason": f"conflict {j} ({len(conflict)} variables) solved "
                    f"feasible by {nlp.config.verify_restarts} verification restarts"}
    return None


def verify_dataset(src: str | Path, dst: str | Path, workers: int = 1) -> dict[str, Any]:
    """Write DST from SRC (resumable: finished shards of DST are kept); returns DST's manifest."""
    from tqdm import tqdm

    src, manifest = Path(src), read_manifest(src)
    if not manifest.get("complete"):
        raise FileFormatError(f"{src}: incomplete dataset; finish it first")
    schema = schema_of(manifest)
    params = {**manifest["params"], "verified_from": str(src)}
    writer = DatasetWriter(dst, params, manifest["n"], manifest["shard_size"], schema, code_version())
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    bar = tqdm(total=manifest["n"], unit="NLP", file=sys.stderr, desc=f"verify {src.name}")
    try:
        for k in writer.pending():
            entry = manifest["shards"][str(k)]
            records = read_shard(src / entry["file"], schema, entry["first"], entry["count"])
            reasons = list(pool.imap(refuted, records)) if pool else [refuted(r) for r in records]
            kept = [r for r, why in zip(records, reasons) if why is None]
            skipped = list(entry.get("skipped", [])) + [why for why in reasons if why is not None]
            writer.write(k, kept, skipped)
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
    args = p.parse_args(argv)
    m = verify_dataset(args.src, args.dst, args.workers)
    print(json.dumps({"dst": args.dst, "records": m["records"], "skipped": m["skipped"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
