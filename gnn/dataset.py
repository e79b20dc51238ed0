"""Labelled datasets on disk: shards of GraphRecords (npz) and a manifest (JSON), resumable.

A dataset folder holds ``manifest.json`` and ``shard-KKKKK.npz``. Shard k holds records
[k·M, min((k+1)·M, n)) of the dataset, as concatenated arrays plus per-record counts (the
offsets are their cumulative sums); kinds are indices into the manifest's vocabularies; each
record's ``meta`` is one JSON document. Every file is written to a temporary name and moved
into place (``os.replace``), so a crash never leaves a half-written file under a real name.
An item of a shard's range that could not be generated is listed in the manifest as skipped,
with its reason. The manifest lists each finished shard with its SHA-256; the loader checks every shard
against it and refuses a corrupt or foreign-schema file with a `FileFormatError` naming it.

While shard k is in progress, each finished item is appended to ``shard-KKKKK.journal`` and synced
to disk before the next one starts, so an interrupted writer loses at most the items it was working
on. An entry is a JSON header line (the item's index, its skip reason or the SHA-256 and length of
its record) followed by the record as a one-record shard; a damaged last entry (a kill mid-append)
is detected, dropped with a warning and labelled again. The journal goes once its shard is written;
readers never look at it.
"""

from __future__ import annotations

import fcntl
import hashlib
import io
import json
import logging
import os
import zipfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from gtsam_fnlp.errors import FileFormatError, UnsettledConflictError
from gtsam_fnlp.files import atomic_write
from gtsam_fnlp.records import GraphRecord

FORMAT = "gtsam-fnlp-dataset/1"
MANIFEST = "manifest.json"
UNSETTLED = UnsettledConflictError.__name__  # the error a skip names when its NLP was left undecided
LOCK = ".writer.lock"  # flock'ed by the one live writer of a folder; the kernel drops it when that process dies
LOG = logging.getLogger(__name__)
ARRAYS = {  # name -> (dtype kind, ndim)
    "num_variables": ("i", 1),
    "num_constraints": ("i", 1),
    "num_conflicts": ("i", 1),
    "feasible": ("i", 1),
    "variable_kind": ("i", 1),
    "features": ("f", 2),
    "constraint_kind": ("i", 1),
    "constraint_arity": ("i", 1),
    "constraint_vars": ("i", 1),
    "conflict_size": ("i", 1),
    "conflict_vars": ("i", 1),
    "header": ("u", 1),
    "meta": ("u", 1),
}


@dataclass(frozen=True)
class Schema:
    """What every record of a dataset must fit: the kind vocabularies and the feature width."""

    variable_kinds: tuple[str, ...]
    constraint_kinds: tuple[str, ...]
    feature_dim: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "variable_kinds": list(self.variable_kinds),
            "constraint_kinds": list(self.constraint_kinds),
            "feature_dim": self.feature_dim,
        }


def code_version() -> str:
    """The package version and, in a git checkout, its commit (``+dirty`` with uncommitted changes)."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("gtsam-fnlp")
    except PackageNotFoundError:
        v = "unknown"
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return v
    return f"{v}+g{sha}{'.dirty' if dirty else ''}" if sha else v


def shard_name(k: int) -> str:
    return f"shard-{k:05d}.npz"


def journal_name(k: int) -> str:
    return f"shard-{k:05d}.journal"


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _json_bytes(doc: Any) -> np.ndarray:
    return np.frombuffer(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode(), dtype=np.uint8)


# ---------------------------------------------------------------------------------- shards
def encode_shard(records: Sequence[GraphRecord], schema: Schema, first: int) -> bytes:
    """The npz bytes of one shard (records numbered from `first` in the dataset)."""
    vk = {k: i for i, k in enumerate(schema.variable_kinds)}
    ck = {k: i for i, k in enumerate(schema.constraint_kinds)}
    for j, r in enumerate(records):
        unknown = sorted(set(r.variable_kinds) - vk.keys()) + sorted(set(r.constraint_kinds) - ck.keys())
        if unknown:
            raise ValueError(f"record {first + j} has kinds outside the dataset's vocabulary: {unknown}")
        if r.features.shape[1] != schema.feature_dim:
            raise ValueError(f"record {first + j} has feature width {r.features.shape[1]}, not {schema.feature_dim}")
    cvars = [v for r in records for vs in r.constraint_vars for v in vs]
    arrays: dict[str, np.ndarray] = {
        "num_variables": np.array([r.num_variables for r in records], dtype=np.int64),
        "num_constraints": np.array([len(r.constraint_kinds) for r in records], dtype=np.int64),
        "num_conflicts": np.array([len(r.conflicts) for r in records], dtype=np.int64),
        "feasible": np.array([-1 if r.feasible is None else int(r.feasible) for r in records], dtype=np.int8),
        "variable_kind": np.array([vk[k] for r in records for k in r.variable_kinds], dtype=np.int16),
        "features": np.concatenate([r.features.astype(np.float32) for r in records])
        if records
        else np.zeros((0, schema.feature_dim), dtype=np.float32),
        "constraint_kind": np.array([ck[k] for r in records for k in r.constraint_kinds], dtype=np.int16),
        "constraint_arity": np.array([len(vs) for r in records for vs in r.constraint_vars], dtype=np.int16),
        "constraint_vars": np.array(cvars, dtype=np.int32),
        "conflict_size": np.array([len(c) for r in records for c in r.conflicts], dtype=np.int32),
        "conflict_vars": np.array([v for r in records for c in r.conflicts for v in c], dtype=np.int32),
        "header": _json_bytes({"format": FORMAT, "first": first, "count": len(records), **schema.to_dict()}),
        "meta": _json_bytes([r.meta for r in records]),
    }
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # (its keys are array names; the stubs fear allow_pickle)
    return buf.getvalue()


def _split(flat: np.ndarray, counts: np.ndarray, what: str, where: str) -> list[np.ndarray]:
    if (counts.size and counts.min() < 0) or int(counts.sum()) != len(flat):
        raise FileFormatError(f"{where}: {what} holds {len(flat)} entries, its counts sum to {int(counts.sum())}")
    return np.split(flat, np.cumsum(counts)[:-1]) if counts.size else []


def read_shard(
    path: Path | IO[bytes], schema: Schema, first: int | None = None, count: int | None = None, where: str | None = None
) -> list[GraphRecord]:
    """The records of one shard (a file, or its bytes with `where` naming them), checked against `schema`
    (and the range the manifest expects)."""
    where = where or str(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            missing = sorted(set(ARRAYS) - set(z.files))
            if missing:
                raise FileFormatError(f"{where}: not a {FORMAT} shard (missing arrays {missing})")
            a = {name: z[name] for name in ARRAYS}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, KeyError) as err:
        if isinstance(err, FileFormatError):
            raise
        raise FileFormatError(f"{where}: unreadable shard ({type(err).__name__}: {err})") from err
    for name, (kind, ndim) in ARRAYS.items():
        if a[name].dtype.kind != kind or a[name].ndim != ndim:
            raise FileFormatError(
                f"{where}: array {name!r} is {a[name].dtype}[{a[name].ndim}-d], expected kind {kind!r}, {ndim}-d"
            )
    try:
        header = json.loads(a["header"].tobytes())
        metas = json.loads(a["meta"].tobytes())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FileFormatError(f"{where}: header or meta is not valid JSON ({err})") from err
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise FileFormatError(
            f"{where}: format {header.get('format') if isinstance(header, dict) else None!r}, expected {FORMAT!r}"
        )
    theirs = Schema(
        tuple(header.get("variable_kinds", ())),
        tuple(header.get("constraint_kinds", ())),
        int(header.get("feature_dim", -1)),
    )
    if theirs != schema:
        raise FileFormatError(
            f"{where}: written for another schema (kinds or feature width differ from the manifest's)"
        )
    if (first is not None and header.get("first") != first) or (count is not None and header.get("count") != count):
        raise FileFormatError(
            f"{where}: holds records from {header.get('first')} ({header.get('count')}), "
            f"the manifest expects {first} ({count})"
        )
    n = len(a["num_variables"])
    if (
        not all(len(a[k]) == n for k in ("num_constraints", "num_conflicts", "feasible"))
        or len(metas) != n
        or header.get("count") != n
    ):
        raise FileFormatError(f"{where}: per-record arrays disagree on the number of records")
    if a["features"].shape[1] != schema.feature_dim:
        raise FileFormatError(
            f"{where}: features are {a['features'].shape[1]} wide, the schema says {schema.feature_dim}"
        )
    for name, vocab in (("variable_kind", schema.variable_kinds), ("constraint_kind", schema.constraint_kinds)):
        if a[name].size and (a[name].min() < 0 or a[name].max() >= len(vocab)):
            raise FileFormatError(f"{where}: {name} indices outside the vocabulary of {len(vocab)} kinds")
    vkinds = _split(a["variable_kind"], a["num_variables"], "variable_kind", where)
    feats = _split(a["features"], a["num_variables"], "features", where)
    ckinds = _split(a["constraint_kind"], a["num_constraints"], "constraint_kind", where)
    arity = _split(a["constraint_arity"], a["num_constraints"], "constraint_arity", where)
    cvars = _split(a["constraint_vars"], a["constraint_arity"].astype(np.int64), "constraint_vars", where)
    csize = _split(a["conflict_size"], a["num_conflicts"], "conflict_size", where)
    confl = _split(a["conflict_vars"], a["conflict_size"].astype(np.int64), "conflict_vars", where)
    records, ci, ki = [], 0, 0
    for j in range(n):
        nv = int(a["num_variables"][j])
        cons = [tuple(int(v) for v in vs) for vs in cvars[ci : ci + len(arity[j])]]
        conf = [sorted(int(v) for v in c) for c in confl[ki : ki + len(csize[j])]]
        ci, ki = ci + len(arity[j]), ki + len(csize[j])
        if any(v < 0 or v >= nv for vs in cons + conf for v in vs):
            raise FileFormatError(f"{where}: record {j} names a variable index outside 0..{nv - 1}")
        flag = int(a["feasible"][j])
        records.append(
            GraphRecord(
                variable_kinds=[schema.variable_kinds[i] for i in vkinds[j]],
                features=feats[j],
                constraint_kinds=[schema.constraint_kinds[i] for i in ckinds[j]],
                constraint_vars=cons,
                conflicts=conf,
                feasible=None if flag < 0 else bool(flag),
                meta=metas[j],
            )
        )
    return records


# ---------------------------------------------------------------------------------- journal
Item = tuple[GraphRecord | None, dict[str, Any] | None]  # a finished item: its record, or why it was skipped


def journal_entry(index: int, record: GraphRecord | None, skip: dict[str, Any] | None, schema: Schema) -> bytes:
    """The bytes appended to a journal for finished item `index`: a header line, then its record as a shard."""
    if (record is None) == (skip is None):
        raise ValueError(f"item {index}: give its record or its skip reason, not {'both' if record else 'neither'}")
    payload = encode_shard([record], schema, index) if record is not None else b""
    header = {"index": index, "skip": skip, "bytes": len(payload), "sha256": hashlib.sha256(payload).hexdigest()}
    return json.dumps(header, sort_keys=True, separators=(",", ":")).encode() + b"\n" + payload


def _journal_item(data: bytes, pos: int, schema: Schema, where: str) -> tuple[int, Item, int]:
    """The entry of a journal at byte `pos`: its index, its item and where the next one starts."""
    end = data.find(b"\n", pos)
    if end < 0:
        raise FileFormatError(f"{where}: entry at byte {pos} ends inside its header")
    try:
        header = json.loads(data[pos:end])
        index, skip, size, digest = int(header["index"]), header["skip"], int(header["bytes"]), header["sha256"]
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise FileFormatError(f"{where}: entry at byte {pos} has no readable header ({err})") from err
    payload = data[end + 1 : end + 1 + size]
    if len(payload) < size:
        raise FileFormatError(f"{where}: entry at byte {pos} ends after {len(payload)} of its {size} bytes")
    if hashlib.sha256(payload).hexdigest() != digest:
        raise FileFormatError(f"{where}: entry at byte {pos} does not match its checksum")
    if skip is not None:
        if size or not isinstance(skip, dict):
            raise FileFormatError(f"{where}: entry at byte {pos} is a skip with a record or a reason that is no object")
        return index, (None, skip), end + 1 + size
    [record] = read_shard(io.BytesIO(payload), schema, index, 1, where=f"{where} (entry at byte {pos})")
    return index, (record, None), end + 1 + size


def read_journal(path: Path, schema: Schema) -> tuple[dict[int, Item], int, str | None]:
    """The items of a journal by index, the length of its intact part, and what is wrong past that (None: nothing).

    Entries are read in order up to the first damaged one; it and all after it are left out.
    """
    data = path.read_bytes() if path.is_file() else b""
    items: dict[int, Item] = {}
    pos = 0
    while pos < len(data):
        try:
            index, item, after = _journal_item(data, pos, schema, str(path))
        except FileFormatError as err:
            return items, pos, str(err)
        items.setdefault(index, item)
        pos = after
    return items, pos, None


# ---------------------------------------------------------------------------------- manifest
def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The manifest of a dataset folder, checked for format and fields."""
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise FileFormatError(f"{path}: no dataset manifest here")
    try:
        doc = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FileFormatError(f"{path}: not valid JSON ({err})") from err
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise FileFormatError(
            f"{path}: format {doc.get('format') if isinstance(doc, dict) else None!r}, expected {FORMAT!r}"
        )
    missing = [k for k in ("params", "n", "shard_size", "schema", "shards") if k not in doc]
    if missing:
        raise FileFormatError(f"{path}: missing fields {missing}")
    return doc


def labelling_cost(manifest: dict[str, Any]) -> dict[str, Any]:
    """What labelling the finished shards cost, from a manifest: NLPs, feasible, conflicts, solves and seconds per NLP.

    Seconds per NLP are worker seconds per *labelled* NLP, the time spent on skipped NLPs included
    (where the manifest has it), so they price a dataset of a given size; solves are the records' own.
    `wall_seconds`, `timed_nlps` and `workers` sum the runs that logged their wall time (`DatasetWriter.log_run`).
    """
    shards = list(manifest["shards"].values())
    records = manifest.get("records", sum(s["count"] - len(s["skipped"]) for s in shards))
    per = max(records, 1)
    by_error: dict[str, dict[str, float]] = {}  # why NLPs were skipped: how many, and the seconds they took
    for skip in (k for s in shards for k in s.get("skipped", ())):
        # older skips: the reason's prefix
        error = skip.get("error") or str(skip.get("reason", "")).split(":")[0] or "unknown"
        row = by_error.setdefault(error, {"nlps": 0, "seconds": 0.0})
        row["nlps"] += 1
        row["seconds"] += float(skip.get("seconds", 0.0))
    solves = sum(s["solves"] for s in shards)
    kept_seconds = sum(s["seconds"] for s in shards)
    skipped_seconds = sum(s.get("skipped_seconds", 0.0) for s in shards)
    runs = manifest.get("runs", [])  # a manifest without a run log has none
    return {
        "nlps": records,
        "skipped": sum(len(s.get("skipped", ())) for s in shards),
        "feasible": sum(s["feasible"] for s in shards),
        "conflicts": sum(s["conflicts"] for s in shards),
        "solves": solves,
        "solves_per_nlp": solves / per,
        "label_s_per_nlp": (kept_seconds + skipped_seconds) / per,
        "kept_seconds": kept_seconds,
        "skipped_seconds": skipped_seconds,
        "skipped_by_error": by_error,
        "wall_seconds": sum(r["wall_seconds"] for r in runs),
        "timed_nlps": sum(r["nlps"] for r in runs),  # NLPs tried (kept or skipped) that those runs wrote
        "workers": sorted({r["workers"] for r in runs}),
    }


# what `DatasetWriter.write` lists itself
WRITER_FIELDS = ("file", "first", "count", "skipped", "sha256", "code_version")


def shard_summary(entry: dict[str, Any]) -> dict[str, Any]:
    """The summary a shard's generator handed `DatasetWriter.write` (its costs), from the shard's manifest entry."""
    return {k: v for k, v in entry.items() if k not in WRITER_FIELDS}


def schema_of(manifest: dict[str, Any]) -> Schema:
    s = manifest["schema"]
    return Schema(tuple(s["variable_kinds"]), tuple(s["constraint_kinds"]), int(s["feature_dim"]))


def shard_range(k: int, n: int, shard_size: int) -> range:
    return range(k * shard_size, min((k + 1) * shard_size, n))


def _lock_folder(folder: Path) -> IO[str]:
    """An exclusive lock on `folder` for this writer: two writers would clear each other's temporary
    files and overwrite each other's manifest, so a second one is refused while the first lives."""
    handle = open(folder / LOCK, "a+")  # noqa: SIM115 (held open by the caller for the lock's life)
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "another process"
        handle.close()
        raise FileFormatError(
            f"{folder}: another writer ({holder}) is generating this dataset; "
            "stop it or wait for it, then rerun to resume"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()}")
    handle.flush()
    return handle


class DatasetWriter:
    """Creates or resumes a dataset folder; shards are written whole, the manifest after each, and the
    items of a shard in progress are journaled one by one (`append`, `journaled`).

    `params` identify the dataset (what generated it); resuming with other params, shard size
    or schema is refused. Another `n` resizes it: item i does not depend on n, so every finished
    shard whose range is the same under the new n is kept (growing a set labels only the new
    items). A shard is done when the manifest lists it and its checksum matches.
    """

    def __init__(
        self,
        folder: str | Path,
        params: dict[str, Any],
        n: int,
        shard_size: int,
        schema: Schema,
        code_version: str = "",
    ) -> None:
        if n < 0 or shard_size < 1:
            raise ValueError(f"need n >= 0 and shard_size >= 1, got {n}, {shard_size}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._lock = _lock_folder(self.folder)
        for stale in self.folder.glob(".*.tmp-*"):
            stale.unlink()  # left by a killed writer; never a finished file
        fresh = {"format": FORMAT, "params": params, "n": n, "shard_size": shard_size, "schema": schema.to_dict()}
        if (self.folder / MANIFEST).exists():
            old = read_manifest(self.folder)
            for key, value in fresh.items():
                if key != "n" and json.loads(json.dumps(old[key])) != json.loads(json.dumps(value)):
                    raise FileFormatError(
                        f"{self.folder}: holds a dataset with other {key} ({old[key]!r}, "
                        f"this run: {value!r}); use another --out or the same command"
                    )
            self.manifest = {**old, "n": n}
            # a shrink sets the shards past the new n aside, listed and untouched, so a later grow re-adopts them
            listed = {**old.get("set_aside", {}), **old["shards"]}
            intact = {k: s for k, s in listed.items() if self._intact(int(k), s)}
            self.manifest["shards"] = {k: s for k, s in intact.items() if self._same_range(int(k), s)}
            self.manifest["set_aside"] = {k: s for k, s in intact.items() if k not in self.manifest["shards"]}
        else:
            self.manifest = {**fresh, "code_version": code_version, "shards": {}, "set_aside": {}}
        # every writer's code in order, as a resumed set may mix them (each shard names its own); then the latest's
        history = self.manifest.setdefault("code_versions", [self.manifest.get("code_version", code_version)])
        if history[-1] != code_version:
            history.append(code_version)
        self.manifest["code_version"] = code_version
        self.schema = schema
        self._save()
        for k in map(int, self.manifest["shards"]):
            (self.folder / journal_name(k)).unlink(missing_ok=True)  # its shard was written, then the writer died

    def close(self) -> None:
        """Let another writer open the folder (also done when this process ends, however it ends)."""
        if not self._lock.closed:
            self._lock.close()

    @property
    def num_shards(self) -> int:
        return -(-self.manifest["n"] // self.manifest["shard_size"])

    def range(self, k: int) -> range:
        return shard_range(k, self.manifest["n"], self.manifest["shard_size"])

    def _same_range(self, k: int, entry: dict[str, Any]) -> bool:
        """Shard k, as written, covers exactly its range under the current n."""
        r = self.range(k)
        return k < self.num_shards and entry["first"] == r.start and entry["count"] + len(entry["skipped"]) == len(r)

    def _intact(self, k: int, entry: dict[str, Any]) -> bool:
        path = self.folder / entry["file"]
        return path.is_file() and sha256(path) == entry["sha256"]

    def pending(self) -> list[int]:
        """Shards not yet written, in order."""
        return [k for k in range(self.num_shards) if str(k) not in self.manifest["shards"]]

    def journaled(self, k: int) -> dict[int, Item]:
        """The finished items of unwritten shard k that its journal holds, by index (those in its range).

        A damaged last entry, left by a kill in the middle of `append`, is cut off with a warning: its item
        is not finished, and the next `append` follows the intact entries.
        """
        path = self.folder / journal_name(k)
        items, intact, problem = read_journal(path, self.schema)
        if problem is not None:
            size = path.stat().st_size
            LOG.warning(
                "%s; dropped its last %d bytes (the item in progress when the writer stopped), "
                "the %d entries before are kept",
                problem,
                size - intact,
                len(items),
            )
            with open(path, "r+b") as f:
                f.truncate(intact)
                os.fsync(f.fileno())
        return {i: item for i, item in items.items() if i in self.range(k)}

    def append(self, k: int, index: int, record: GraphRecord | None = None, skip: dict[str, Any] | None = None) -> None:
        """Journal finished item `index` of shard k (its record, or why it was skipped), synced to disk."""
        if index not in self.range(k):
            raise ValueError(f"item {index} is not in shard {k} ({self.range(k)})")
        with open(self.folder / journal_name(k), "ab") as f:
            f.write(journal_entry(index, record, skip, self.schema))
            f.flush()
            os.fsync(f.fileno())

    def write(
        self,
        k: int,
        records: Sequence[GraphRecord],
        skipped: Sequence[dict[str, Any]] = (),
        summary: dict[str, Any] | None = None,
    ) -> None:
        """Write shard k, then list it in the manifest, then drop its journal; every item of its range is a
        record or `skipped`."""
        r = self.range(k)
        if len(records) + len(skipped) != len(r):
            raise ValueError(f"shard {k} covers {len(r)} items, got {len(records)} records + {len(skipped)} skipped")
        path = self.folder / shard_name(k)
        self.manifest.get("set_aside", {}).pop(str(k), None)  # its file is about to be replaced
        atomic_write(path, encode_shard(records, self.schema, r.start))
        self.manifest["shards"][str(k)] = {
            "file": path.name,
            "first": r.start,
            "count": len(records),
            "skipped": list(skipped),
            "sha256": sha256(path),
            "code_version": self.manifest["code_version"],
            **(summary or {}),
        }
        self._save()
        (self.folder / journal_name(k)).unlink(missing_ok=True)

    def log_run(self, entry: dict[str, Any]) -> None:
        """Append one run's record (its wall time, workers, the items it wrote) to the manifest's "runs".

        The manifest then says what the dataset cost in wall time, over every run that resumed it.
        """
        self.manifest.setdefault("runs", []).append(entry)
        self._save()

    def _save(self) -> None:
        shards = self.manifest["shards"]
        self.manifest["shards"] = dict(sorted(shards.items(), key=lambda kv: int(kv[0])))
        self.manifest["complete"] = len(shards) == self.num_shards
        self.manifest["records"] = sum(s["count"] for s in shards.values())
        self.manifest["skipped"] = sum(len(s.get("skipped", ())) for s in shards.values())
        # skipped as undecided: LM finds the set infeasible, yet no conflict inside it survives its checks
        self.manifest["unsettled"] = sum(
            skip.get("error") == UNSETTLED for s in shards.values() for skip in s.get("skipped", ())
        )
        atomic_write(self.folder / MANIFEST, json.dumps(self.manifest, indent=1).encode())


def iter_dataset(folder: str | Path, allow_partial: bool = False) -> Iterator[GraphRecord]:
    """Every record of a dataset, in order, each shard verified (checksum, schema, shapes, kinds)."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    schema = schema_of(manifest)
    n, size = int(manifest["n"]), int(manifest["shard_size"])
    total = -(-n // size)
    if not manifest.get("complete") and not allow_partial:
        raise FileFormatError(
            f"{folder}: incomplete dataset ({len(manifest['shards'])} of {total} shards); "
            "rerun the command that generated it to finish"
        )
    for key, entry in sorted(manifest["shards"].items(), key=lambda kv: int(kv[0])):
        k = int(key)
        path = folder / entry.get("file", shard_name(k))
        if not path.is_file():
            raise FileFormatError(f"{path}: listed in the manifest but missing")
        if sha256(path) != entry.get("sha256"):
            raise FileFormatError(f"{path}: checksum does not match the manifest's (corrupt or modified)")
        yield from read_shard(path, schema, shard_range(k, n, size).start, entry.get("count"))


def load_dataset(folder: str | Path, allow_partial: bool = False) -> list[GraphRecord]:
    """All records of a dataset folder written by `DatasetWriter` (e.g. by `fnlp generate`)."""
    return list(iter_dataset(folder, allow_partial))
