"""Rerun recordings of a Factored-NLP: the factor graph as a graph view, conflicts highlighted.

Headless: a recording is a `rerun.RecordingStream` saving straight to an ``.rrd`` file, opened
later with ``rerun FILE.rrd``. Domains add their own entities (a scene, a trajectory) to the
same stream; `recording_summary` reads a file back (what tests check).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from gtsam_fnlp.conflicts import Conflict
from gtsam_fnlp.extras import missing_extra
from gtsam_fnlp.nlp import FactoredNLP

try:
    import rerun as rr
except ImportError as err:  # the core installs without Rerun; recordings need the viz extra
    raise missing_extra("Rerun recordings (gtsam_fnlp.rerun_log)", ["viz"], err) from err

GREY = (150, 150, 150, 255)
BLUE = (70, 130, 180, 255)
CONFLICT_COLORS = ((220, 50, 47, 255), (255, 140, 0, 255), (211, 54, 130, 255), (181, 137, 0, 255))


def open_recording(path: str | Path, application_id: str = "gtsam-fnlp", recording_id: str | None = None) -> rr.RecordingStream:
    """A recording that writes to `path` from the first log call on."""
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(path))
    return rec


def conflict_color(i: int) -> tuple[int, int, int, int]:
    return CONFLICT_COLORS[i % len(CONFLICT_COLORS)]


def log_factor_graph(
    rec: rr.RecordingStream,
    nlp: FactoredNLP,
    conflicts: Sequence[Conflict] = (),
    entity: str = "factor_graph",
    positions: dict[int, tuple[float, float]] | None = None,
) -> None:
    """Variables (circles) and constraints (small nodes) with their edges; conflicts in colour.

    `positions` (variable key → 2-D point) lays variables out, e.g. by keyframe; constraints
    then sit at the mean of their variables. Without it, Rerun's force layout places them.
    """
    var_color = {}
    con_color = {}
    for i, c in enumerate(conflicts):
        for k in c.variables:
            var_color.setdefault(k, conflict_color(i))
        for a in c.constraints:
            con_color.setdefault(a, conflict_color(i))
    var_ids = [f"v{k}" for k in nlp.keys]
    con_ids = [f"c{c.index}" for c in nlp.constraints]
    ids = var_ids + con_ids
    labels = [nlp.variables[k].name for k in nlp.keys] + [c.name for c in nlp.constraints]
    colors = [var_color.get(k, BLUE) for k in nlp.keys] + [con_color.get(c.index, GREY) for c in nlp.constraints]
    radii = [6.0] * len(var_ids) + [3.0] * len(con_ids)
    kwargs = {}
    if positions is not None:
        pts = [positions[k] for k in nlp.keys]
        for c in nlp.constraints:
            xs = [positions[k] for k in c.keys]
            n = len(xs)
            pts.append((sum(p[0] for p in xs) / n + 3.0 * (c.index % 3 - 1), sum(p[1] for p in xs) / n + 2.0))
        kwargs["positions"] = pts
    edges = [(f"c{c.index}", f"v{k}") for c in nlp.constraints for k in c.keys]
    rec.log(
        entity,
        rr.GraphNodes(ids, labels=labels, colors=colors, radii=radii, **kwargs),
        rr.GraphEdges(edges, graph_type="undirected"),
    )


def log_conflict_text(
    rec: rr.RecordingStream, nlp: FactoredNLP, conflicts: Iterable[Conflict], entity: str = "log", describe=None
) -> None:
    """One text line per conflict, in the NLP's names (or `describe(conflict)`'s words)."""
    for i, c in enumerate(conflicts, 1):
        text = describe(c) if describe else c.describe(nlp)
        rec.log(entity, rr.TextLog(f"conflict {i}: {text}", level="WARN", color=conflict_color(i - 1)))


def recording_summary(path: str | Path) -> dict[str, list[str]]:
    """Entity path → the component columns logged to it, read back from an ``.rrd`` file."""
    from rerun.chunk import RrdReader

    out: dict[str, set[str]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        cols = out.setdefault(str(chunk.entity_path), set())
        cols.update(f.name for f in chunk.to_record_batch().schema)
    return {k: sorted(v) for k, v in out.items()}


def recording_texts(path: str | Path, entity: str = "/log") -> list[str]:
    """The TextLog lines logged under `entity`."""
    from rerun.chunk import RrdReader

    texts: list[str] = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if str(chunk.entity_path) != entity:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("TextLog:text"):
                for row in batch.column(name).to_pylist():
                    texts.extend(row if isinstance(row, list) else [row])
    return texts
