"""Rerun recordings of a Factored-NLP: the factor graph as a graph view, conflicts highlighted.

Headless: a recording is a `rerun.RecordingStream` saving straight to an ``.rrd`` file, opened
later with ``rerun FILE.rrd``. Domains add their own entities (a scene, a trajectory) to the
same stream. What never changes over the timeline (the graph's layout, its conflict colours, a
scene's fixed parts) is logged static, so every time on the timeline shows it. `recording_entities`
reads a file back: per entity, the components logged static and the times of the others (what
tests check); `recording_summary` and `recording_texts` are views of the same read.
"""

from __future__ import annotations

import colorsys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gtsam_fnlp.conflicts import Conflict
from gtsam_fnlp.extras import missing_extra
from gtsam_fnlp.nlp import FactoredNLP

try:
    import rerun as rr
except ImportError as err:  # the core installs without Rerun; recordings need the viz extra
    raise missing_extra("Rerun recordings (gtsam_fnlp.rerun_log)", ["viz"], err) from err

GREY = (150, 150, 150, 255)
BLUE = (70, 130, 180, 255)
CONFLICT_COLORS = (  # distinct from BLUE and GREY and from each other: conflicts 0-9; `conflict_color` goes on
    (220, 50, 47, 255),
    (255, 140, 0, 255),
    (211, 54, 130, 255),
    (181, 137, 0, 255),
    (133, 60, 200, 255),
    (0, 160, 140, 255),
    (140, 86, 75, 255),
    (230, 200, 0, 255),
    (23, 190, 207, 255),
    (120, 160, 30, 255),
)
BOOKKEEPING_COLUMNS = ("rerun.controls.RowId",)  # a chunk's columns that are neither component nor time


def open_recording(
    path: str | Path, application_id: str = "gtsam-fnlp", recording_id: str | None = None, blueprint: Any = None
) -> rr.RecordingStream:
    """A recording that writes to `path` from the first log call on; `blueprint` is the viewer's default layout."""
    rec = rr.RecordingStream(application_id, recording_id=recording_id)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    rec.save(str(path), default_blueprint=blueprint)
    return rec


def conflict_color(i: int) -> tuple[int, int, int, int]:
    """Conflict i's colour (RGBA, 0-255), the same in every view and plot; beyond the palette, hues a
    golden angle apart (skipping BLUE's band), two brightnesses in turn, so neighbours never match."""
    if i < len(CONFLICT_COLORS):
        return CONFLICT_COLORS[i]
    hue = (i * 0.618033988749895) % 1.0
    if 0.5 < hue < 0.7:
        hue = (hue + 0.2) % 1.0
    r, g, b = colorsys.hsv_to_rgb(hue, 0.8, 0.95 if i % 2 else 0.7)
    return round(255 * r), round(255 * g), round(255 * b), 255


def log_z_up(rec: rr.RecordingStream, entity: str = "world") -> None:
    """Declare `entity`'s frame right-handed with z up (static), so the viewer opens level."""
    rec.log(entity, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)


def log_factor_graph(
    rec: rr.RecordingStream,
    nlp: FactoredNLP,
    conflicts: Sequence[Conflict] = (),
    entity: str = "factor_graph",
    positions: dict[int, tuple[float, float]] | None = None,
    static: bool = True,
) -> None:
    """Variables (circles) and constraints (small nodes) with their edges; conflicts in colour, enlarged.

    `positions` (variable key → 2-D point) lays variables out, e.g. by keyframe; constraints
    then sit at the mean of their variables. Without it, Rerun's force layout places them.
    With `positions` and conflicts, the labels shown are the variables' and the conflicts'
    constraints', drawn by `entity/labels` over the same nodes: the graph view draws every label
    of an entity, and a plan's hundreds of constraint names would hide the conflict.
    Static by default: the graph and its conflicts show at every time of the timeline.
    """
    var_color: dict[int, tuple[int, int, int, int]] = {}
    con_color: dict[int, tuple[int, int, int, int]] = {}
    for i, c in enumerate(conflicts):
        for k in c.variables:
            var_color.setdefault(k, conflict_color(i))
        for a in c.constraints:
            con_color.setdefault(a, conflict_color(i))
    ids = [f"v{k}" for k in nlp.keys] + [f"c{c.index}" for c in nlp.constraints]
    labels = [nlp.variables[k].name for k in nlp.keys] + [c.name for c in nlp.constraints]
    colors = [var_color.get(k, BLUE) for k in nlp.keys] + [con_color.get(c.index, GREY) for c in nlp.constraints]
    radii = [9.0 if k in var_color else 6.0 for k in nlp.keys] + [
        5.0 if c.index in con_color else 3.0 for c in nlp.constraints
    ]
    edges = [(f"c{c.index}", f"v{k}") for c in nlp.constraints for k in c.keys]
    if positions is None:  # the force layout: one entity, every node labelled
        rec.log(
            entity,
            rr.GraphNodes(ids, labels=labels, colors=colors, radii=radii),
            rr.GraphEdges(edges, graph_type="undirected"),
            static=static,
        )
        return
    points = [positions[k] for k in nlp.keys] + [_constraint_position(c, positions) for c in nlp.constraints]
    overlay = [i for i, node in enumerate(ids) if node[0] == "v" or not con_color or int(node[1:]) in con_color]
    rec.log(
        entity,
        rr.GraphNodes(
            ids, labels=labels, colors=colors, radii=radii, positions=points, show_labels=len(overlay) == len(ids)
        ),
        rr.GraphEdges(edges, graph_type="undirected"),
        static=static,
    )
    if len(overlay) < len(ids):  # the labels worth reading, drawn over the same nodes

        def pick(xs: Sequence) -> list:
            return [xs[i] for i in overlay]

        rec.log(
            f"{entity}/labels",
            rr.GraphNodes(
                pick(ids), labels=pick(labels), colors=pick(colors), radii=pick(radii), positions=pick(points)
            ),
            static=static,
        )


def _constraint_position(c, positions: dict[int, tuple[float, float]]) -> tuple[float, float]:
    """A constraint node at the mean of its variables, nudged by its index so neighbours do not coincide."""
    xs = [positions[k] for k in c.keys]
    n = len(xs)
    return sum(p[0] for p in xs) / n + 3.0 * (c.index % 3 - 1), sum(p[1] for p in xs) / n + 2.0


def log_conflict_text(
    rec: rr.RecordingStream, nlp: FactoredNLP, conflicts: Iterable[Conflict], entity: str = "log", describe=None
) -> None:
    """One text line per conflict, in the NLP's names (or `describe(conflict)`'s words)."""
    for i, c in enumerate(conflicts, 1):
        text = describe(c) if describe else c.describe(nlp)
        rec.log(entity, rr.TextLog(f"conflict {i}: {text}", level="WARN", color=conflict_color(i - 1)))


@dataclass
class EntityLog:
    """What a recording holds at one entity path: components logged static, and the times of the others."""

    static: set[str] = field(default_factory=set)
    temporal: dict[str, dict[str, set]] = field(default_factory=dict)  # component → timeline → times

    @property
    def components(self) -> set[str]:
        return self.static | set(self.temporal)

    def times(self, timeline: str, component: str | None = None) -> set:
        """The times on `timeline` at which `component` (any, if None) was logged here, static data aside."""
        comps = [component] if component else list(self.temporal)
        return set().union(*(self.temporal.get(c, {}).get(timeline, set()) for c in comps))

    def shown_at(self, timeline: str, time: int, component: str | None = None) -> bool:
        """Whether the viewer shows `component` (any, if None) here at `time`: static, or logged at or before it."""
        comps = [component] if component else list(self.components)
        return any(c in self.static or any(t <= time for t in self.times(timeline, c)) for c in comps)


def recording_entities(path: str | Path) -> dict[str, EntityLog]:
    """Entity path → its `EntityLog`, read back from an ``.rrd`` file's recording."""
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    out: dict[str, EntityLog] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entry = out.setdefault(str(chunk.entity_path), EntityLog())
        batch = chunk.to_record_batch()
        timelines = list(chunk.timeline_names)
        comps = [n for n in batch.schema.names if n not in timelines and n not in BOOKKEEPING_COLUMNS]
        if chunk.is_static:
            entry.static.update(comps)
            continue
        for name in comps:
            logged = pc.is_valid(batch.column(name))
            for timeline in timelines:
                times = pc.filter(batch.column(timeline).cast(pa.int64()), logged).to_pylist()  # ns for log_time
                entry.temporal.setdefault(name, {}).setdefault(timeline, set()).update(times)
    return out


def recording_summary(path: str | Path) -> dict[str, list[str]]:
    """Entity path → the component columns logged to it (static or not), read back from an ``.rrd`` file."""
    return {k: sorted(v.components) for k, v in recording_entities(path).items()}


def recording_rows(path: str | Path, entity: str, component: str, timeline: str) -> list[tuple[int | None, Any]]:
    """(time on `timeline`, value) of each row logging `component` at `entity`; time None for static rows.

    A value is the component's batch as Python (a colour is an int 0xRRGGBBAA, as Rerun packs it).
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: list[tuple[int | None, Any]] = []
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        if str(chunk.entity_path) != entity or component not in batch.schema.names:
            continue
        values = batch.column(component).to_pylist()
        if chunk.is_static or timeline not in batch.schema.names:
            times = [None] * len(values)
        else:
            times = batch.column(timeline).cast(pa.int64()).to_pylist()
        rows += [(t, v) for t, v in zip(times, values) if v is not None]
    return rows


def rgba32(color: Sequence[int]) -> int:
    """An RGBA colour (0-255 each) as Rerun stores it: one int, 0xRRGGBBAA."""
    r, g, b, a = (list(color) + [255])[:4]
    return (r << 24) | (g << 16) | (b << 8) | a


def recording_texts(path: str | Path, entity: str = "/log") -> list[str]:
    """The TextLog lines logged under `entity`."""
    texts: list[str] = []
    for _, row in recording_rows(path, entity, "TextLog:text", "log_time"):
        texts.extend(row if isinstance(row, list) else [row])
    return texts
