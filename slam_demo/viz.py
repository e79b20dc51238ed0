"""Pictures of a detection: a Rerun recording with a before/after timeline, and a matplotlib PNG of both.

"Before" is the graph with every loop closure, optimised as given (the wrong closures bend it);
"after" is the graph without the flagged closures, optimised again. The recording's `stage`
timeline holds the two as steps 0 and 1; conflict n has `conflict_color(n)` in the recording and
the plot alike. Entities (per stage unless static):

- `world`: z up (3-D graphs, static); `world/trajectory` (the odometry chain), `world/poses`;
- `world/loop_closures/kept` (grey), `world/loop_closures/rejected` (each in the colour of the first
  conflict that holds it);
- `world/conflicts/<n>`: conflict n's poses, and `world/conflicts/<n>/closures` its loop closures;
- `log/stage`: what the step shows; `log`: one line per rejected closure (at "before").
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_fnlp.extras import require
from slam_demo.io import PoseGraph
from slam_demo.outliers import optimised
from slam_demo.pipeline import Run

GREY, BLUE = (150, 150, 150), (40, 90, 200)
TIMELINE = "stage"
LEGEND_CONFLICTS = 8  # conflicts named one by one in the PNG's legend; the rest share one entry


def positions(graph: PoseGraph, values: gtsam.Values) -> dict[int, np.ndarray]:
    """Position of every pose (2D or 3D) in `values`."""
    if graph.is3d:
        return {k: np.asarray(values.atPose3(k).translation()) for k in graph.keys}
    return {k: np.array([values.atPose2(k).x(), values.atPose2(k).y()]) for k in graph.keys}


def _segments(graph: PoseGraph, pos: dict[int, np.ndarray], edges: list[int]) -> list[np.ndarray]:
    return [np.stack([pos[graph.edges[n].i], pos[graph.edges[n].j]]) for n in edges]


@dataclass(frozen=True)
class Stage:
    """One step of the before/after timeline: its name, what it shows, and the poses there."""

    name: str
    caption: str
    pos: dict[int, np.ndarray]


def stages(result: Run) -> list[Stage]:
    """Before (every closure, optimised as given) and after (flagged closures removed, optimised again)."""
    g, n = result.graph, len(result.detection.flagged)
    return [
        Stage(
            "before",
            f"before: all {len(g.loop_closures)} loop closures, optimised as given",
            positions(g, optimised(g)),
        ),
        Stage(
            "after",
            f"after: {n} flagged loop closure{'s' * (n != 1)} removed, optimised again",
            positions(g, result.estimate),
        ),
    ]


def closure_conflicts(result: Run) -> dict[int, list[int]]:
    """Each conflict's loop closures (edge indices), by conflict number."""
    closures = set(result.graph.loop_closures)
    return {i: sorted(closures & set(c.constraints)) for i, c in enumerate(result.detection.conflicts)}


def first_conflict(result: Run) -> dict[int, int]:
    """Flagged closure → the number of the first conflict that holds it (its colour)."""
    owner: dict[int, int] = {}
    for i, closures in closure_conflicts(result).items():
        for n in closures:
            owner.setdefault(n, i)
    return {n: owner.get(n, 0) for n in result.detection.flagged}


def blueprint(graph: PoseGraph):
    """The default layout: the trajectory view beside the log, the panels folded."""
    import rerun.blueprint as rrb

    view = rrb.Spatial3DView if graph.is3d else rrb.Spatial2DView
    return rrb.Blueprint(
        rrb.Horizontal(
            view(name=graph.name, origin="world"), rrb.TextLogView(name="log", origin="log"), column_shares=[3, 2]
        ),
        collapse_panels=True,
    )


def require_recording(what: str = "a SLAM recording (slam_demo.viz.save_rrd)") -> None:
    """`MissingExtraError` naming the viz extra for `what` unless Rerun is installed."""
    require(what, ["viz"], "rerun")


def require_plot(what: str = "a SLAM plot (slam_demo.viz.save_png)") -> None:
    """`MissingExtraError` naming the viz extra for `what` unless matplotlib is installed."""
    require(what, ["viz"], "matplotlib")


def save_rrd(result: Run, path: str, app: str = "fnlp_slam") -> None:
    """Write a Rerun recording of `result` to `path` (headless): the before/after timeline of the module docstring."""
    require_recording()
    import rerun as rr

    from gtsam_fnlp.rerun_log import conflict_color, log_z_up, open_recording

    g = result.graph
    rec = open_recording(path, app, blueprint=blueprint(g))
    if g.is3d:
        log_z_up(rec)
    strips = rr.LineStrips3D if g.is3d else rr.LineStrips2D
    points = rr.Points3D if g.is3d else rr.Points2D
    owner = first_conflict(result)
    flagged = sorted(owner)
    kept = [n for n in g.loop_closures if n not in owner]
    per_conflict = closure_conflicts(result)
    for step, stage in enumerate(stages(result)):
        pos = stage.pos
        rec.set_time(TIMELINE, sequence=step)
        rec.log("log/stage", rr.TextLog(stage.caption))
        rec.log("world/trajectory", strips([np.stack([pos[k] for k in g.keys])], colors=[BLUE]))
        rec.log("world/poses", points(np.stack([pos[k] for k in g.keys]), radii=0.05, colors=[BLUE]))
        rec.log("world/loop_closures/kept", strips(_segments(g, pos, kept), colors=[GREY]))
        rec.log(
            "world/loop_closures/rejected",
            strips(_segments(g, pos, flagged), colors=[conflict_color(owner[n]) for n in flagged], radii=0.06),
        )
        for i, conflict in enumerate(result.detection.conflicts):
            keys = sorted(k for k in conflict.variables if k in pos)  # poses; closure variables have no place
            color = conflict_color(i)
            rec.log(f"world/conflicts/{i}", points(np.stack([pos[k] for k in keys]), radii=0.12, colors=[color]))
            rec.log(
                f"world/conflicts/{i}/closures", strips(_segments(g, pos, per_conflict[i]), colors=[color], radii=0.03)
            )
        if step == 0:
            for n in flagged:
                e = g.edges[n]
                rec.log(
                    "log",
                    rr.TextLog(
                        f"rejected loop closure {e.i}-{e.j} (edge {n}, conflict {owner[n] + 1})",
                        level="WARN",
                        color=conflict_color(owner[n]),
                    ),
                )
    rec.flush()
    rec.disconnect()  # writes the file's footer, so readers need not scan it whole


def _plot_stage(ax, result: Run, stage: Stage, owner: dict[int, int]) -> None:
    """One panel: the trajectory at `stage`, kept closures grey, flagged ones in their conflict's colour."""
    from gtsam_fnlp.rerun_log import conflict_color

    g, pos = result.graph, stage.pos
    if len(g.loop_closures) < 5000:
        for n in g.loop_closures:
            if n not in owner:
                seg = np.stack([pos[g.edges[n].i], pos[g.edges[n].j]])
                ax.plot(seg[:, 0], seg[:, 1], color="0.8", lw=0.4, zorder=1)
    xy = np.stack([pos[k] for k in g.keys])
    ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.8, zorder=2)
    for n, i in owner.items():
        seg = np.stack([pos[g.edges[n].i], pos[g.edges[n].j]])
        ls = "-" if stage.name == "before" else ":"  # after: removed from the graph, drawn at the new poses
        ax.plot(seg[:, 0], seg[:, 1], color=np.array(conflict_color(i)) / 255, lw=1.4, ls=ls, zorder=3)
    ax.set_aspect("equal")
    ax.set(title=stage.caption, xlabel="x [m]", ylabel="y [m]")
    ax.grid(alpha=0.3)


def _legend_handles(result: Run, owner: dict[int, int]) -> list:
    """Trajectory, kept closures, and the flagged closures of each conflict (the first LEGEND_CONFLICTS by name)."""
    from matplotlib.lines import Line2D

    from gtsam_fnlp.rerun_log import conflict_color

    handles = [
        Line2D([], [], color="tab:blue", lw=0.8, label="trajectory (odometry chain)"),
        Line2D([], [], color="0.8", lw=0.8, label="kept loop closures"),
    ]
    shown = sorted(set(owner.values()))
    for i in shown[:LEGEND_CONFLICTS]:
        count = sum(1 for j in owner.values() if j == i)
        handles.append(
            Line2D(
                [],
                [],
                color=np.array(conflict_color(i)) / 255,
                lw=1.4,
                label=f"conflict {i + 1}: {count} rejected closure{'s' * (count != 1)}",
            )
        )
    if len(shown) > LEGEND_CONFLICTS:
        more = len(shown) - LEGEND_CONFLICTS
        handles.append(Line2D([], [], color="0.4", lw=1.4, label=f"the closures of {more} more conflicts"))
    return handles


def save_png(result: Run, path: str) -> None:
    """Plot before (every closure) and after (flagged ones removed, dotted) side by side (x-y), with a legend."""
    require_plot()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    owner = first_conflict(result)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6), sharex=True, sharey=True)
    for ax, stage in zip(axes, stages(result)):
        _plot_stage(ax, result, stage, owner)
    g = result.graph
    fig.suptitle(
        f"{g.name}: {len(owner)} of {len(g.loop_closures)} loop closures rejected, "
        f"{len(result.detection.conflicts)} minimal conflicts"
    )
    fig.tight_layout()
    fig.legend(
        handles=_legend_handles(result, owner), loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=4, frameon=False
    )
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
