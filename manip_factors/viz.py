"""Rerun recording of a manipulation NLP: boxes and robot links per keyframe, graph, conflicts."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import gtsam
import numpy as np
import rerun as rr

from gtsam_fnlp import Conflict, FactoredNLP
from gtsam_fnlp.rerun_log import conflict_color, log_conflict_text, log_factor_graph, open_recording
from manip_factors.actions import Action
from manip_factors.builder import Keys
from manip_factors.describe import describe_conflict
from manip_factors.robot import Robot
from manip_factors.scene import Scene

TABLE_COLOR = (230, 230, 230, 255)
BLOCK_COLOR = (66, 133, 244, 255)
OBSTACLE_COLOR = (139, 90, 43, 255)
ROBOT_COLOR = (200, 200, 210, 255)


def _quat_xyzw(R: np.ndarray) -> list[float]:
    q = gtsam.Rot3(R).toQuaternion()
    return [q.x(), q.y(), q.z(), q.w()]


def _log_robot(rec: rr.RecordingStream, entity: str, robot: Robot, q: np.ndarray, color) -> None:
    """The arm's collision capsules at q, in the world (rerun capsules start at their translation)."""
    state = robot.arm.collision_state(q)
    base_R, base_t = robot.base.rotation().matrix(), robot.base.translation()
    lengths, radii, starts, quats = [], [], [], []
    for p, R, t in zip(robot.arm.primitives, state.rotations, state.translations):
        Rw, tw = base_R @ R, base_R @ t + base_t
        half = float(getattr(p.shape, "halfLength", 0.0))
        lengths.append(2 * half)
        radii.append(float(p.shape.radius))
        starts.append(tw - half * Rw[:, 2])
        quats.append(_quat_xyzw(Rw))
    rec.log(entity, rr.Capsules3D(lengths=lengths, radii=radii, translations=starts, quaternions=quats, colors=[color]))


def record(
    path: str | Path,
    scene: Scene,
    actions: Sequence[Action],
    nlp: FactoredNLP,
    conflicts: Sequence[Conflict] = (),
    values: gtsam.Values | None = None,
) -> Path:
    """Write the recording: scene per keyframe at `values` (e.g. a solve's), graph, conflicts."""
    values = values or nlp.values
    keys = Keys(tuple(r.name for r in scene.robots), tuple(o.name for o in scene.objects))
    rec = open_recording(path, "gtsam-fnlp-manipulation")
    in_conflict: dict[tuple[str, int], int] = {}
    for i, c in enumerate(conflicts):
        for k in c.variables:
            meta = nlp.variables[k].meta
            in_conflict.setdefault((meta["entity"], meta["step"]), i)
    rec.log(
        "world/tables",
        rr.Boxes3D(
            centers=[t.pose3.translation() for t in scene.tables],
            sizes=[t.size for t in scene.tables],
            quaternions=[_quat_xyzw(t.pose3.rotation().matrix()) for t in scene.tables],
            labels=[t.name for t in scene.tables],
            colors=[TABLE_COLOR],
            fill_mode="solid",
        ),
        static=True,
    )
    for t in range(len(actions) + 1):
        rec.set_time("keyframe", sequence=t)
        rec.log("log/action", rr.TextLog(f"step {t}: {actions[t - 1]}" if t else "step 0: start"))
        for o in scene.objects:
            X = values.atPose3(keys.X(o.name, t))
            hit = in_conflict.get((o.name, t))
            base = BLOCK_COLOR if o.cls == "block" else OBSTACLE_COLOR
            rec.log(
                f"world/objects/{o.name}",
                rr.Boxes3D(
                    centers=[X.translation()], sizes=[o.size], quaternions=[_quat_xyzw(X.rotation().matrix())],
                    labels=[o.name], colors=[conflict_color(hit) if hit is not None else base], fill_mode="solid",
                ),
            )
        for r in scene.robots:
            hit = in_conflict.get((r.name, t))
            color = conflict_color(hit) if hit is not None else ROBOT_COLOR
            _log_robot(rec, f"world/robots/{r.name}", Robot(r.pose3), values.atVector(keys.q(r.name, t)), color)
    rows = {name: i for i, name in enumerate(keys.robots + keys.objects)}
    positions = {}
    for k, v in nlp.variables.items():
        sub = {"robot_q": 0.0, "object_abs": 0.0, "object_rel": 18.0}[v.kind]
        positions[k] = (120.0 * v.meta["step"], 40.0 * rows[v.meta["entity"]] + sub)
    log_factor_graph(rec, nlp, conflicts, entity="factor_graph", positions=positions)
    log_conflict_text(rec, nlp, conflicts, entity="log/conflicts", describe=lambda c: describe_conflict(nlp, c))
    rec.flush()
    return Path(path)
