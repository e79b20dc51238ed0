"""Pictures of a detection: a Rerun recording and a matplotlib PNG of the cleaned trajectory.

Entities: `world/trajectory` (odometry polyline), `world/poses`, `world/loop_closures/kept`,
`world/loop_closures/rejected` (red), `world/conflicts/<n>` (the poses of each conflict),
`log` (one text line per rejected closure).
"""

from __future__ import annotations

import gtsam
import numpy as np

from slam_demo.io import PoseGraph
from slam_demo.pipeline import Run

RED, GREY, BLUE, ORANGE = (220, 40, 40), (150, 150, 150), (40, 90, 200), (240, 150, 20)


def positions(graph: PoseGraph, values: gtsam.Values) -> dict[int, np.ndarray]:
    """Position of every pose (2D or 3D) in `values`."""
    if graph.is3d:
        return {k: np.asarray(values.atPose3(k).translation()) for k in graph.keys}
    return {k: np.array([values.atPose2(k).x(), values.atPose2(k).y()]) for k in graph.keys}


def _segments(graph: PoseGraph, pos: dict[int, np.ndarray], edges: list[int]) -> list[np.ndarray]:
    return [np.stack([pos[graph.edges[n].i], pos[graph.edges[n].j]]) for n in edges]


def save_rrd(result: Run, path: str, app: str = "fnlp_slam") -> None:
    """Write a Rerun recording of `result` to `path` (headless)."""
    import rerun as rr

    rr.init(app, spawn=False)
    rr.save(path)
    g = result.graph
    pos = positions(g, result.estimate)
    strips = rr.LineStrips3D if g.is3d else rr.LineStrips2D
    points = rr.Points3D if g.is3d else rr.Points2D
    flagged = set(result.detection.flagged)
    kept = [n for n in g.loop_closures if n not in flagged]
    rr.log("world/trajectory", strips([np.stack([pos[k] for k in g.keys])], colors=[BLUE]))
    rr.log("world/poses", points(np.stack([pos[k] for k in g.keys]), radii=0.05, colors=[BLUE]))
    rr.log("world/loop_closures/kept", strips(_segments(g, pos, kept), colors=[GREY]))
    rr.log("world/loop_closures/rejected", strips(_segments(g, pos, sorted(flagged)), colors=[RED], radii=0.06))
    for n, conflict in enumerate(result.detection.conflicts):
        keys = sorted(k for k in conflict.variables if k in pos)  # poses; closure variables have no place
        rr.log(f"world/conflicts/{n}", points(np.stack([pos[k] for k in keys]), radii=0.12, colors=[ORANGE]))
    for n in sorted(flagged):
        e = g.edges[n]
        rr.log("log", rr.TextLog(f"rejected loop closure {e.i}-{e.j} (edge {n})", level="WARN"))
    rr.disconnect()  # flushes and writes the file's footer, so readers need not scan it whole


def save_png(result: Run, path: str) -> None:
    """Plot the cleaned trajectory (x-y), kept closures grey, rejected ones red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    g = result.graph
    pos = positions(g, result.estimate)
    flagged = set(result.detection.flagged)
    fig, ax = plt.subplots(figsize=(7, 7))
    for n in g.loop_closures:
        seg = np.stack([pos[g.edges[n].i], pos[g.edges[n].j]])
        if n in flagged:
            ax.plot(seg[:, 0], seg[:, 1], color="red", lw=1.2, zorder=3)
        elif len(g.loop_closures) < 5000:
            ax.plot(seg[:, 0], seg[:, 1], color="0.8", lw=0.4, zorder=1)
    xy = np.stack([pos[k] for k in g.keys])
    ax.plot(xy[:, 0], xy[:, 1], color="tab:blue", lw=0.8, zorder=2)
    ax.set_aspect("equal")
    ax.set_title(f"{g.name}: {len(flagged)} loop closures rejected")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


