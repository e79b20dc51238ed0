"""Datasets: `fnlp generate` resumes after a kill, ignores the worker count and backend, refuses
corrupt shards, and labels each NLP with conflicts that fresh solves confirm minimal."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gnn.dataset import (
    MANIFEST,
    Schema,
    encode_shard,
    journal_entry,
    journal_name,
    load_dataset,
    read_journal,
    read_manifest,
    read_shard,
    sha256,
)
from gtsam_fnlp import verify_conflict
from gtsam_fnlp.errors import FileFormatError
from gtsam_fnlp.io import FORMAT, from_document
from gtsam_fnlp.records import GraphRecord
from manip_factors.datagen import SCHEMA, generate, label_nlp

# Tiny-setting NLPs 22..25: three infeasible (one conflict each), one feasible; ~5 s to label.
ARGS = {"setting": "tiny", "n": 4, "seed": 22, "max_conflicts": 2, "shard_size": 1}
CLI = ["--setting", "tiny", "--n", "4", "--seed", "22", "--max-conflicts", "2", "--shard-size", "1", "--no-progress"]
ROOT = Path(__file__).resolve().parents[2]


def comparable(rec: GraphRecord) -> tuple:
    """Everything a record holds except the labelling's wall time."""
    meta = {k: v for k, v in rec.meta.items() if k != "seconds"}
    return (
        rec.variable_kinds,
        rec.features.tobytes(),
        rec.constraint_kinds,
        rec.constraint_vars,
        rec.conflicts,
        rec.feasible,
        json.dumps(meta, sort_keys=True),
    )


def same(a: Path, b: Path) -> None:
    ra, rb = load_dataset(a), load_dataset(b)
    assert [comparable(r) for r in ra] == [comparable(r) for r in rb]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref")
    generate(out=out, workers=1, progress=False, **ARGS)
    return out


def run_cli(out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "manip_factors.datagen", *CLI, "--out", str(out), *extra],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def test_reference_set(reference: Path) -> None:
    recs = load_dataset(reference)
    assert [r.meta["seed"] for r in recs] == [22, 23, 24, 25]
    assert [r.feasible for r in recs] == [False, False, True, False]
    assert [len(r.conflicts) for r in recs] == [1, 1, 0, 1]
    for r in recs:
        assert len(r.meta["steps"]) == len(r.meta["entities"]) == len(r.meta["entity_params"]) == r.num_variables
        assert all(len(p) == 7 for p in r.meta["entity_params"])
        assert r.meta["solves"] >= 1 and r.meta["scene"]["robots"] and r.meta["actions"]


def test_resume_after_kill_loses_nothing(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    proc = run_cli(out)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        manifest = out / MANIFEST
        if manifest.exists() and json.loads(manifest.read_text())["shards"]:
            break
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = json.loads((out / MANIFEST).read_text())
    assert 1 <= len(first["shards"]) < 4, "the kill should land after the first shard and before the last"
    kept = {k: s["sha256"] for k, s in first["shards"].items()}
    proc = run_cli(out)
    assert proc.wait(timeout=120) == 0, proc.stderr.read().decode()
    final = json.loads((out / MANIFEST).read_text())
    assert final["complete"] and final["records"] == 4
    assert all(final["shards"][k]["sha256"] == h for k, h in kept.items()), "a finished shard was rewritten"
    assert not list(out.glob(".*.tmp-*"))
    same(reference, out)


def _journaled_after_kill(out: Path, at_least: int) -> dict[int, GraphRecord | None]:
    """Run the CLI as one 4-NLP shard, SIGKILL it once its journal holds `at_least` NLPs; those NLPs."""
    proc = run_cli(out, "--shard-size", "4")
    journal, deadline, done = out / journal_name(0), time.monotonic() + 60, {}
    while time.monotonic() < deadline and proc.poll() is None and len(done) < at_least:
        done = read_journal(journal, SCHEMA)[0]
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = read_journal(journal, SCHEMA)[0]
    assert at_least <= len(done) < 4 and not read_manifest(out)["shards"], "the kill should land inside the shard"
    return {i: record for i, (record, _) in done.items()}


def test_a_kill_inside_a_shard_loses_only_the_nlp_in_progress(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "killed"
    done = _journaled_after_kill(out, 2)
    proc = run_cli(out, "--shard-size", "4")
    assert proc.wait(timeout=120) == 0, proc.stderr.read().decode()
    same(reference, out)  # nothing lost, nothing twice
    final = load_dataset(out)
    for i, record in done.items():  # the journaled NLPs are kept as they were, not labelled again
        assert final[i].meta["seconds"] == record.meta["seconds"]
    runs = json.loads((out / MANIFEST).read_text())["runs"]
    assert [r["nlps"] for r in runs] == [4 - len(done)]  # the resume labelled only the rest (a SIGKILL logs no run)
    assert not (out / journal_name(0)).exists()


def test_a_damaged_last_journal_entry_is_dropped_with_a_warning(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "torn"
    done = _journaled_after_kill(out, 1)
    missing = min(set(range(4)) - set(done))
    entry = journal_entry(missing, load_dataset(reference)[missing], None, SCHEMA)
    with open(out / journal_name(0), "ab") as f:  # a kill in the middle of appending the next NLP
        f.write(entry[: len(entry) // 2])
    proc = run_cli(out, "--shard-size", "4")
    assert proc.wait(timeout=120) == 0
    err = proc.stderr.read().decode()
    assert f"{journal_name(0)}: entry at byte" in err and f"dropped its last {len(entry) // 2} bytes" in err, err
    same(reference, out)


def test_the_journal_reads_back_what_was_appended_and_stops_at_damage(reference: Path, tmp_path: Path) -> None:
    records = load_dataset(reference)
    skip = {"index": 1, "seed": 23, "error": "SolveBudgetError", "reason": "SolveBudgetError: spent", "seconds": 1.0}
    path = tmp_path / journal_name(0)
    entries = [
        journal_entry(0, records[0], None, SCHEMA),
        journal_entry(1, None, skip, SCHEMA),
        journal_entry(2, records[2], None, SCHEMA),
    ]
    path.write_bytes(b"".join(entries))
    items, intact, problem = read_journal(path, SCHEMA)
    assert problem is None and intact == path.stat().st_size and sorted(items) == [0, 1, 2]
    assert comparable(items[0][0]) == comparable(records[0]) and items[1] == (None, skip)
    start = len(entries[0]) + len(entries[1])
    for damage in (
        lambda b: b[:-1],
        lambda b: b[:start] + b"{garbage" + b[start + 8 :],
        lambda b: b[:-40] + bytes(x ^ 0xFF for x in b[-40:]),
    ):
        path.write_bytes(damage(b"".join(entries)))
        items, intact, problem = read_journal(path, SCHEMA)
        assert sorted(items) == [0, 1] and intact == start and f"entry at byte {start}" in problem
    with pytest.raises(ValueError, match="not both"):
        journal_entry(0, records[0], skip, SCHEMA)


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is `pid`, from /proc."""
    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_a_terminated_run_ends_its_workers_and_resumes(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "terminated"
    proc = run_cli(out, "--workers", "2")
    deadline, workers = time.monotonic() + 60, []
    while time.monotonic() < deadline and proc.poll() is None:
        workers = workers or [k for k in _children(proc.pid) if k]
        manifest = out / MANIFEST
        if manifest.exists() and json.loads(manifest.read_text())["shards"]:
            break
        time.sleep(0.02)
    workers = _children(proc.pid) or workers
    assert len(workers) >= 2, "the run should have its pool of workers by now"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 130
    assert "interrupted" in proc.stderr.read().decode()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker of the terminated run is still labelling"
    proc = run_cli(out)
    assert proc.wait(timeout=120) == 0, proc.stderr.read().decode()
    same(reference, out)
    # each run logged its wall time: the interrupted one the shards it wrote, the resume the rest
    runs = json.loads((out / MANIFEST).read_text())["runs"]
    assert [(r["workers"], r["finished"]) for r in runs] == [(2, False), (1, True)]
    assert runs[0]["nlps"] >= 1 and sum(r["nlps"] for r in runs) == 4 and all(r["wall_seconds"] > 0 for r in runs)


def test_the_manifest_prices_a_set_in_wall_seconds_per_nlp(reference: Path, tmp_path: Path) -> None:
    shutil.copytree(reference, tmp_path / "d")
    generate(out=tmp_path / "d", workers=1, progress=False, **ARGS)  # nothing left to label: no run is logged
    (run,) = json.loads((tmp_path / "d" / MANIFEST).read_text())["runs"]
    assert run["nlps"] == 4 and run["finished"] and run["workers"] == 1
    stats = [sys.executable, str(ROOT / "bench" / "tools" / "dataset_stats.py"), str(tmp_path / "d"), "--json"]
    on_one = json.loads(subprocess.run([*stats, "--workers", "1"], cwd=ROOT, capture_output=True, check=True).stdout)
    assert on_one["wall_s_per_nlp_tried"] == {"tiny": pytest.approx(run["wall_seconds"] / 4)}
    assert on_one["paper_commands_wall_hours"] is None  # "tiny" is none of the paper's settings
    on_two = json.loads(subprocess.run([*stats, "--workers", "2"], cwd=ROOT, capture_output=True, check=True).stdout)
    assert on_two["wall_s_per_nlp_tried"] == {}  # a one-worker rate does not price a two-worker run


def test_worker_count_does_not_change_the_result(reference: Path, tmp_path: Path) -> None:
    generate(out=tmp_path, workers=2, progress=False, **ARGS)
    same(reference, tmp_path)


def test_rerun_with_other_parameters_is_refused(reference: Path, tmp_path: Path) -> None:
    shutil.copytree(reference, tmp_path / "d")
    with pytest.raises(FileFormatError, match="other params"):
        generate(out=tmp_path / "d", workers=1, progress=False, **{**ARGS, "seed": 0})


def test_rerun_with_other_n_keeps_every_shard_it_can(reference: Path, tmp_path: Path) -> None:
    d = tmp_path / "d"
    shutil.copytree(reference, d)
    hashes = {k: s["sha256"] for k, s in read_manifest(d)["shards"].items()}
    shrunk = generate(out=d, workers=1, progress=False, **{**ARGS, "n": 2})  # no solve: shards 0-1 are done
    assert shrunk["complete"] and shrunk["records"] == 2 and sorted(shrunk["set_aside"]) == ["2", "3"]
    assert [r.meta["seed"] for r in load_dataset(d)] == [22, 23]
    grown = generate(out=d, workers=1, progress=False, **{**ARGS, "n": 5})  # labels only item 4
    assert {k: s["sha256"] for k, s in grown["shards"].items() if k != "4"} == hashes
    assert not grown["set_aside"] and grown["records"] == 5
    assert [comparable(r) for r in load_dataset(d)[:4]] == [comparable(r) for r in load_dataset(reference)]


def test_corrupt_or_foreign_shard_is_refused(reference: Path, tmp_path: Path) -> None:
    d = tmp_path / "d"
    shutil.copytree(reference, d)
    shard = d / "shard-00002.npz"
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(FileFormatError, match=r"shard-00002\.npz: checksum"):
        load_dataset(d)
    shard.write_bytes(bytes(data[: len(data) // 3]))  # truncated, read past the checksum
    with pytest.raises(FileFormatError, match=r"shard-00002\.npz: unreadable"):
        read_shard(shard, SCHEMA)
    # A well-formed shard of another schema, with a matching checksum, is still refused.
    rec = load_dataset(reference)[2]
    other = Schema(("robot_q", "object_abs", "object_rel"), (*SCHEMA.constraint_kinds, "Extra"), SCHEMA.feature_dim)
    shard.write_bytes(encode_shard([rec], other, 2))
    manifest = json.loads((d / MANIFEST).read_text())
    manifest["shards"]["2"]["sha256"] = sha256(shard)
    (d / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(FileFormatError, match=r"shard-00002\.npz: written for another schema"):
        load_dataset(d)
    (d / MANIFEST).write_text("{not json")
    with pytest.raises(FileFormatError, match=r"manifest\.json: not valid JSON"):
        load_dataset(d)


def feasible_by_witness(nlp, variables: frozenset, oracle) -> bool:
    """G[S] is feasible by a fresh solve, or because a fresh solve finds a superset the labelling saw feasible.

    LM is incomplete: it can miss a solution of G[S] that it finds for a larger G[S'] (whose
    restriction solves G[S]); the labelling's oracle infers exactly that, soundly.
    """
    return nlp.is_feasible(variables) or any(nlp.is_feasible(s) for s in oracle.feasible_supersets(variables))


def test_labels_agree_with_fresh_deletion_checks(reference: Path) -> None:
    for rec in load_dataset(reference):
        nlp = from_document({"format": FORMAT, "graph": None, "builder": rec.meta["builder"]})
        keys = nlp.keys
        assert rec.num_variables == len(keys) and rec.constraint_kinds == [c.kind for c in nlp.constraints]
        if rec.feasible:
            assert nlp.is_feasible() and rec.labels.min() == 1.0
            continue
        found, oracle = label_nlp(nlp, ARGS["max_conflicts"])
        assert [sorted(keys.index(k) for k in c) for c, _ in found] == rec.conflicts
        for conflict in rec.conflicts:
            chosen = frozenset(keys[i] for i in conflict)
            check = verify_conflict(nlp, chosen)  # the deletion filter's question for each variable, fresh
            assert check.infeasible, f"seed {rec.meta['seed']}: labelled conflict is feasible"
            for k in check.needless:
                assert feasible_by_witness(nlp, chosen - {k}, oracle), f"seed {rec.meta['seed']}: not minimal at {k}"
        in_some = set().union(*map(set, rec.conflicts))
        np.testing.assert_array_equal(rec.labels, [0.0 if i in in_some else 1.0 for i in range(len(keys))])


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed (pip install ray==2.60.0)")
def test_local_ray_matches_local(reference: Path, tmp_path: Path) -> None:
    env = {**os.environ, "RAY_ADDRESS": "", "RAY_AUTH_MODE": "disabled"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "manip_factors.datagen",
            *CLI,
            "--out",
            str(tmp_path),
            "--backend",
            "ray",
            "--workers",
            "2",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        timeout=180,
    )
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    same(reference, tmp_path)


def test_the_summary_tells_this_runs_wall_time_from_the_sets_labelling_seconds(reference: Path, tmp_path: Path) -> None:
    shutil.copytree(reference, tmp_path / "d")
    proc = subprocess.run(
        [sys.executable, "-m", "manip_factors.datagen", *CLI, "--out", str(tmp_path / "d"), "--json"],
        cwd=ROOT,
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr.decode()[-2000:]
    doc = json.loads(proc.stdout)
    # a resume of a finished set labels nothing: its wall time is not the set's labelling seconds
    assert doc["complete"] and doc["seconds"] > 0 and doc["skipped_seconds"] >= 0
    assert 0 <= doc["wall_seconds"] < doc["seconds"]


def test_a_second_writer_of_a_folder_is_refused_while_the_first_lives(reference: Path, tmp_path: Path) -> None:
    from gnn.dataset import DatasetWriter

    record = load_dataset(reference)[0]
    first = DatasetWriter(tmp_path / "d", {"setting": "tiny"}, 2, 1, SCHEMA)
    first.write(0, [record])
    with pytest.raises(FileFormatError, match=rf"another writer \(pid {os.getpid()}\) is generating"):
        DatasetWriter(tmp_path / "d", {"setting": "tiny"}, 2, 1, SCHEMA)
    # another process, the CLI's message
    busy = subprocess.run(
        [sys.executable, "-m", "manip_factors.datagen", *CLI, "--out", str(tmp_path / "d")],
        cwd=ROOT,
        capture_output=True,
        timeout=120,
    )
    assert busy.returncode != 0 and b"another writer" in busy.stderr
    assert read_manifest(tmp_path / "d")["shards"]["0"]["count"] == 1  # the live writer's work is untouched
    first.close()
    second = DatasetWriter(tmp_path / "d", {"setting": "tiny"}, 2, 1, SCHEMA)  # resumes once the first is gone
    assert second.pending() == [1]
    second.close()


def test_skipped_nlps_are_listed_and_their_time_is_counted(reference: Path, tmp_path: Path) -> None:
    from gnn.dataset import DatasetWriter, labelling_cost
    from manip_factors.datagen import _flush

    record = load_dataset(reference)[0]
    writer = DatasetWriter(tmp_path / "d", {"setting": "tiny"}, 2, 2, SCHEMA)
    skip = {"index": 1, "seed": 23, "reason": "UnsettledConflictError: no conflict survived", "seconds": 5.0}
    _flush(writer, 0, {0: (0, record, None), 1: (1, None, skip)})
    manifest = read_manifest(tmp_path / "d")
    assert manifest["records"] == 1 and manifest["skipped"] == 1 and manifest["shards"]["0"]["skipped"] == [skip]
    cost = labelling_cost(manifest)
    assert cost["skipped"] == 1 and cost["label_s_per_nlp"] == pytest.approx(record.meta["seconds"] + 5.0, abs=1e-3)
    # an older skip (no "error" field) is grouped by its reason's prefix, a new one by its field
    assert cost["skipped_by_error"] == {"UnsettledConflictError": {"nlps": 1, "seconds": 5.0}}
    manifest["shards"]["0"]["skipped"].append({**skip, "error": "SolveBudgetError", "seconds": 2.0})
    assert labelling_cost(manifest)["skipped_by_error"]["SolveBudgetError"] == {"nlps": 1, "seconds": 2.0}
    assert [r.meta["seed"] for r in load_dataset(tmp_path / "d")] == [record.meta["seed"]]


def test_a_solve_budget_skips_exactly_the_nlps_that_need_more(reference: Path, tmp_path: Path) -> None:
    """Within the budget a record is as without it; past it, the conflicts found before it are kept,
    and an NLP is skipped only when the budget ends before its first conflict (or its feasibility).

    Two budgets: the fewest solves any infeasible NLP needs to its first conflict (so one is kept with its
    budget spent after that conflict), and one less (so it is skipped)."""
    full = load_dataset(reference)

    def to_settle(r: GraphRecord) -> int:  # solves to its first conflict, or to its feasible answer
        return r.meta["conflict_solves"][0] if r.conflicts else r.meta["solves"]

    def run(budget: int, out: Path) -> list[dict]:
        manifest = generate(out=out, workers=1, progress=False, max_solves=budget, **ARGS)
        kept = {r.meta["seed"]: r for r in load_dataset(out)}
        assert sorted(kept) == [r.meta["seed"] for r in full if to_settle(r) <= budget]
        for r in full:
            if r.meta["seed"] in kept:  # the record says whether the budget ended its search
                spent = kept[r.meta["seed"]].meta.pop("budget_spent")
                assert spent == (r.meta["solves"] > budget) or r.meta["solves"] == budget
            if r.meta["solves"] <= budget:
                assert comparable(kept[r.meta["seed"]]) == comparable(r)
            # out of solves after its first conflict: a prefix of its conflicts (maybe all)
            elif r.meta["seed"] in kept:
                part = kept[r.meta["seed"]].conflicts
                assert 1 <= len(part) <= len(r.conflicts) and part == r.conflicts[: len(part)]
        skips = [s for e in manifest["shards"].values() for s in e["skipped"]]
        assert len(skips) == sum(to_settle(r) > budget for r in full)
        assert all(
            s["error"] == "SolveBudgetError" and s["reason"].startswith("SolveBudgetError") and s["seconds"] > 0
            for s in skips
        )
        assert manifest["params"]["max_solves"] == budget
        return skips

    infeasible = [r for r in full if r.conflicts]
    budget = min(to_settle(r) for r in infeasible)
    assert any(r.meta["solves"] > budget for r in infeasible if to_settle(r) == budget)  # spent after a conflict
    run(budget, tmp_path / "b")
    assert len(run(budget - 1, tmp_path / "c")) > 0
    assert "max_solves" not in read_manifest(reference)["params"]  # unset, the parameters are as before


def test_verify_labels_drops_a_refuted_conflict_or_the_whole_record(reference: Path, tmp_path: Path) -> None:
    """A planted wrong label (a one-variable 'conflict' that is feasible) is refuted by verification:
    --drop-conflicts keeps the record with its real conflict; the default skips the record."""
    import dataclasses

    from gnn.dataset import DatasetWriter

    records = load_dataset(reference)
    first = records[0]
    free = next(i for i in range(first.num_variables) if all(i not in c for c in first.conflicts))
    planted = dataclasses.replace(first, conflicts=[*first.conflicts, [free]])
    src = tmp_path / "src"
    writer = DatasetWriter(src, {"test": "verify_labels"}, len(records), len(records), SCHEMA)
    writer.write(0, [planted, *records[1:]])
    writer.close()
    script = ROOT / "bench" / "tools" / "verify_labels.py"
    for flag, dst in ((["--drop-conflicts"], tmp_path / "dropped"), ([], tmp_path / "whole")):
        done = subprocess.run(
            [sys.executable, str(script), str(src), str(dst), *flag],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert done.returncode == 0, done.stderr
    dropped = load_dataset(tmp_path / "dropped")
    assert [r.conflicts for r in dropped] == [r.conflicts for r in records]  # the real conflicts all survive
    assert dropped[0].meta["refuted_conflicts"] == [len(first.conflicts)]
    whole = read_manifest(tmp_path / "whole")
    assert whole["records"] == len(records) - 1
    assert [s["error"] for s in whole["shards"]["0"]["skipped"]] == ["RefutedLabel"]


def test_verify_labels_relabels_a_record_with_a_refuted_conflict_as_its_set_was_labelled(
    reference: Path, tmp_path: Path
) -> None:
    """--relabel: the record with a planted wrong conflict is labelled again with the set's own parameters, which
    gives back its real labels and says which conflict was refuted; the other records are kept as they were."""
    import dataclasses

    from gnn.dataset import DatasetWriter

    records = load_dataset(reference)
    first = records[0]
    free = next(i for i in range(first.num_variables) if all(i not in c for c in first.conflicts))
    planted = dataclasses.replace(first, conflicts=[[free], *first.conflicts])
    stale = [dataclasses.replace(r, features=np.zeros_like(r.features)) for r in records[1:]]  # for --refresh
    src, dst = tmp_path / "src", tmp_path / "dst"
    writer = DatasetWriter(src, read_manifest(reference)["params"], len(records), len(records), SCHEMA)
    writer.write(0, [planted, *stale])
    writer.close()
    done = subprocess.run(
        [
            sys.executable,
            str(ROOT / "bench" / "tools" / "verify_labels.py"),
            str(src),
            str(dst),
            "--relabel",
            "--refresh",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert (summary["refuted_records"], summary["refuted_conflicts"], summary["refuted_and_skipped"]) == (1, 1, 0)
    out = load_dataset(dst)
    assert [r.conflicts for r in out] == [r.conflicts for r in records]
    assert out[0].meta["relabelled"] == [0] and all("relabelled" not in r.meta for r in out[1:])
    assert all(np.array_equal(a.features, b.features) for a, b in zip(out, records))  # refreshed by today's builder
    assert read_manifest(dst)["params"]["relabel"] is True and read_manifest(dst)["params"]["refresh"] is True


def test_a_set_resumed_by_other_code_names_every_writers_code_and_each_shards(reference: Path, tmp_path: Path) -> None:
    from gnn.dataset import DatasetWriter

    records = load_dataset(reference)
    first = DatasetWriter(tmp_path / "d", {"test": "versions"}, 2, 1, SCHEMA, "0.1.0+gaaaaaaa")
    first.write(0, records[:1])
    first.close()
    second = DatasetWriter(tmp_path / "d", {"test": "versions"}, 2, 1, SCHEMA, "0.1.0+gbbbbbbb")
    second.write(1, records[1:2])
    second.close()
    manifest = read_manifest(tmp_path / "d")
    assert (
        manifest["code_versions"] == ["0.1.0+gaaaaaaa", "0.1.0+gbbbbbbb"]
        and manifest["code_version"] == "0.1.0+gbbbbbbb"
    )
    assert [manifest["shards"][k]["code_version"] for k in ("0", "1")] == ["0.1.0+gaaaaaaa", "0.1.0+gbbbbbbb"]


def test_refresh_features_re_encodes_z0_and_keeps_every_label(reference: Path, tmp_path: Path) -> None:
    """A set whose features are stale (here: zeroed) comes back with today's builder's, all else unchanged."""
    import dataclasses

    from gnn.dataset import DatasetWriter, schema_of

    manifest = read_manifest(reference)
    stale = tmp_path / "stale"
    writer = DatasetWriter(stale, manifest["params"], manifest["n"], manifest["shard_size"], schema_of(manifest), "old")
    for k, entry in manifest["shards"].items():
        records = [
            dataclasses.replace(r, features=np.zeros_like(r.features))
            for r in read_shard(reference / entry["file"], SCHEMA)
        ]
        writer.write(int(k), records, entry["skipped"])
    writer.close()
    script = ROOT / "bench" / "tools" / "refresh_features.py"
    out = subprocess.run(
        [sys.executable, str(script), str(stale), str(tmp_path / "fresh")], cwd=ROOT, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    same(reference, tmp_path / "fresh")
    assert read_manifest(tmp_path / "fresh")["complete"]


def test_extending_a_one_conflict_set_labels_as_from_scratch_without_redoing_its_first_conflicts(
    reference: Path, tmp_path: Path
) -> None:
    """`fnlp generate --extend` keeps each record's conflict and searches on for more: the set it writes
    has the labels of a from-scratch run with the larger --max-conflicts, for fewer new solves."""
    from gtsam_fnlp.errors import FnlpError

    one = tmp_path / "one"
    generate(out=one, workers=1, progress=False, **{**ARGS, "max_conflicts": 1})
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "manip_factors.datagen",
            "--extend",
            str(one),
            "--max-conflicts",
            "2",
            "--out",
            str(tmp_path / "two"),
            "--no-progress",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    manifest = read_manifest(tmp_path / "two")
    assert manifest["params"]["extends"] == read_manifest(one)["params"] and manifest["shard_size"] == 1
    scratch = load_dataset(reference)
    extended = load_dataset(tmp_path / "two")
    assert [(r.conflicts, r.feasible, r.features.tobytes()) for r in extended] == [
        (r.conflicts, r.feasible, r.features.tobytes()) for r in scratch
    ]
    for old, new, ref in zip(load_dataset(one), extended, scratch):
        assert new.meta["conflict_solves"] == ref.meta["conflict_solves"]
        assert new.meta["solves"] == old.meta["solves"] + new.meta["extension"]["solves"]
        assert new.meta["extension"]["solves"] < ref.meta["solves"] or new.feasible
        assert new.meta["extension"]["reused_conflicts"] == len(old.conflicts)
    with pytest.raises(FnlpError, match="already holds up to 1"):
        generate(out=tmp_path / "same", workers=1, progress=False, extend=one, **{**ARGS, "max_conflicts": 1})
    with pytest.raises(FnlpError, match="made with seed 22, this run has 23"):
        generate(out=tmp_path / "other", workers=1, progress=False, extend=one, **{**ARGS, "seed": 23})
    with pytest.raises(FnlpError, match="no record of 1 of the 5"):
        generate(out=tmp_path / "more", workers=1, progress=False, extend=one, **{**ARGS, "n": 5})
