"""Copy a labelled dataset with each record's z⁰ made again by the current builder; labels and costs unchanged.

Labelling is hours of solves; features are milliseconds. When only the feature encoding changes
(`manip_factors.features`), this rebuilds every record's NLP from its builder spec, takes the new
features, and writes a new dataset folder with the old conflicts, meta, skips and shard summaries,
under the current schema. It refuses a record whose rebuilt NLP has other variables or constraints
(the builder changed more than features: relabel instead). Resumable: finished shards are kept.

    python bench/tools/refresh_features.py DATA_DIR/train NEW_DIR/train
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from gnn.dataset import DatasetWriter, Schema, code_version, read_manifest, read_shard, schema_of, shard_summary
from gtsam_fnlp import FactoredNLP
from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.io import rebuild_record
from gtsam_fnlp.records import GraphRecord
from manip_factors.datagen import SCHEMA


def refreshed(record: GraphRecord, nlp: FactoredNLP | None = None) -> GraphRecord:
    """`record` with the features of its NLP rebuilt by the current builder (`nlp`, where the caller has built it)."""
    fresh = GraphRecord.from_nlp(nlp if nlp is not None else rebuild_record(record))
    if (fresh.variable_kinds, fresh.constraint_kinds, fresh.constraint_vars) != (
        record.variable_kinds,
        record.constraint_kinds,
        record.constraint_vars,
    ):
        raise FileFormatError(f"NLP {record.meta.get('seed')}: the builder now makes another graph; relabel it")
    return dataclasses.replace(record, features=fresh.features)


def refreshable(src: str | Path, old: Schema) -> Schema:
    """The current schema, which a set of schema `old` is refreshed to; refused unless its kind vocabularies match."""
    if (old.variable_kinds, old.constraint_kinds) != (SCHEMA.variable_kinds, SCHEMA.constraint_kinds):
        raise FileFormatError(f"{src}: its kind vocabularies are not the installed builder's; relabel it")
    return SCHEMA


def refresh(src: str | Path, dst: str | Path) -> dict:
    """Write `dst` from `src` with refreshed features; the new manifest."""
    manifest = read_manifest(src)
    old = schema_of(manifest)
    refreshable(src, old)
    writer = DatasetWriter(
        dst,
        manifest["params"],
        manifest["n"],
        manifest["shard_size"],
        SCHEMA,
        f"{code_version()} (features refreshed from {manifest.get('code_version', '?')})",
    )
    pending = set(writer.pending())
    for k, entry in sorted(manifest["shards"].items(), key=lambda kv: int(kv[0])):
        if int(k) not in pending:
            continue
        records = [refreshed(r) for r in read_shard(Path(src) / entry["file"], old)]
        writer.write(int(k), records, entry["skipped"], shard_summary(entry))
        print(f"{dst}: shard {k} ({len(records)} records)", file=sys.stderr)
    writer.close()
    return writer.manifest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("dst", type=Path)
    args = ap.parse_args()
    m = refresh(args.src, args.dst)
    print(f"{args.dst}: {m['records']} records, {m['skipped']} skipped, complete: {m['complete']}")


if __name__ == "__main__":
    main()
