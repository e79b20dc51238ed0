"""Rerun recording of a manipulation NLP: the Panda's meshes and the boxes per keyframe, graph, conflicts.

Entity tree (z up; "static" shows at every keyframe):

- `world`: the up-axis (static); `world/tables`: the tables (static).
- `world/objects/<o>`: each block and obstacle per keyframe, solid in its conflict's colour at a step in a conflict.
- `world/robots/<r>`: the base pose (static); `world/robots/<r>/links/<geometry>`: each visual geometry's pose
  in the base frame per keyframe, its mesh (`.../mesh`) static, tinted per keyframe in the conflict's colour
  at a step in a conflict; `world/robots/<r>/collision`: the collision capsules per keyframe, a layer the
  default layout hides (the eye icon in the viewer's blueprint panel shows it).
- `world/conflicts/<i>/objects` (the conflict's objects at their steps, wireframe), `.../robots` (the arm's
  joint chain at each step of the conflict), `.../constraints` (a labelled node per constraint, joined to the
  entities it names by `.../constraints/edges`): all static, in the conflict's colour.
- `factor_graph`: variables and constraints, the conflict's enlarged in its colour (static).
- `log/conflicts` (one line per conflict, at keyframe 0), `log/action` (the plan's step per keyframe).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb

from gtsam_fnlp import Conflict, FactoredNLP
from gtsam_fnlp.rerun_log import (
    conflict_color,
    log_conflict_text,
    log_factor_graph,
    log_z_up,
    open_recording,
)
from manip_factors.actions import Action
from manip_factors.builder import Keys
from manip_factors.describe import describe_conflict
from manip_factors.robot import PandaArm, find_panda_urdf, panda_arm
from manip_factors.scene import Scene

TABLE_COLOR = (230, 230, 230, 255)
BLOCK_COLOR = (66, 133, 244, 255)
OBSTACLE_COLOR = (139, 90, 43, 255)
ROBOT_COLOR = (225, 225, 230, 255)
COLLISION_COLOR = (255, 200, 60, 255)
TIMELINE = "keyframe"
LABEL_GAP = 0.04  # metres between two constraint nodes of a conflict in the scene, so their labels stay apart


@dataclass(frozen=True)
class VisualMesh:
    """One visual geometry of the Panda: its mesh in its own frame (float32 vertices and normals, triangles)."""

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray


def _vertex_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals, so the viewer shades the mesh smoothly."""
    v = vertices.astype(np.float64)
    face = np.cross(v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]])
    normals = np.zeros_like(v)
    for corner in range(3):
        np.add.at(normals, triangles[:, corner], face)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return (normals / np.where(length > 0, length, 1.0)).astype(np.float32)


def _mesh(geometry: pin.GeometryObject) -> VisualMesh:
    """A pinocchio visual geometry (a mesh coal loaded through assimp) as arrays, scaled as the URDF says."""
    bvh = geometry.geometry
    vertices = (np.asarray(bvh.vertices()) * np.asarray(geometry.meshScale)).astype(np.float32)
    triangles = np.array([[bvh.tri_indices(i)[j] for j in range(3)] for i in range(bvh.num_tris)], dtype=np.uint32)
    return VisualMesh(geometry.name, vertices, triangles, _vertex_normals(vertices, triangles))


class PandaVisual:
    """The Panda's visual model (example-robot-data's meshes) on the arm's kinematics: poses per q."""

    def __init__(self, arm: PandaArm) -> None:
        urdf, share = find_panda_urdf()
        self.model = arm.model
        self.data = arm.model.createData()  # its own Data: the arm's serves the constraints
        self.geometry = pin.buildGeomFromUrdf(arm.model, str(urdf), pin.GeometryType.VISUAL, package_dirs=[str(share)])
        self.geometry_data = pin.GeometryData(self.geometry)
        self.meshes = tuple(_mesh(g) for g in self.geometry.geometryObjects)
        self.tcp_frame = arm.tcp_frame

    def placements(self, q: np.ndarray) -> list[pin.SE3]:
        """Each visual geometry's pose in the base frame at q."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(self.model, self.data, self.geometry, self.geometry_data)
        return [pin.SE3(M) for M in self.geometry_data.oMg]

    def chain(self, q: np.ndarray) -> np.ndarray:
        """The joint origins from the base to the TCP at q, in the base frame (n, 3): the arm as a polyline."""
        pin.forwardKinematics(self.model, self.data, q)
        tcp = pin.updateFramePlacement(self.model, self.data, self.tcp_frame).translation
        return np.vstack([[M.translation for M in self.data.oMi], tcp])


@functools.cache
def panda_visual() -> PandaVisual:
    """The one shared visual model, loaded on first use (about half a second: assimp reads the .dae files)."""
    return PandaVisual(panda_arm())


def _quat_xyzw(R: np.ndarray) -> list[float]:
    q = gtsam.Rot3(R).toQuaternion()
    return [q.x(), q.y(), q.z(), q.w()]


def _transform(R: np.ndarray, t: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=t, quaternion=rr.Quaternion(xyzw=_quat_xyzw(R)))


def _world(base: gtsam.Pose3, points: np.ndarray) -> np.ndarray:
    """Base-frame points (n, 3) in the world."""
    return points @ base.rotation().matrix().T + base.translation()


def _eye(scene: Scene) -> rrb.EyeControls3D:
    """A camera above the workspace, looking down at its middle from its +x, -y side."""
    points = np.array([t.pose3.translation() for t in scene.tables] + [r.pose3.translation() for r in scene.robots])
    middle = points.mean(axis=0) + np.array([0.0, 0.0, 0.2])
    reach = np.linalg.norm(points - middle, axis=1).max() + 0.6
    return rrb.EyeControls3D(
        position=middle + reach * np.array([0.75, -0.55, 1.1]), look_target=middle, eye_up=[0, 0, 1]
    )


def blueprint(scene: Scene) -> rrb.Blueprint:
    """The default layout: the 3D scene (collision capsules hidden) beside the factor graph and the log."""
    hidden = {f"/world/robots/{r.name}/collision": rrb.EntityBehavior(visible=False) for r in scene.robots}
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="scene", origin="world", overrides=hidden, eye_controls=_eye(scene)),
            rrb.Vertical(
                rrb.GraphView(name="factor graph", origin="factor_graph"), rrb.TextLogView(name="log", origin="log")
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _log_static_scene(rec: rr.RecordingStream, scene: Scene, visual: PandaVisual) -> None:
    """The tables, each robot's base pose and the Panda's meshes, once and static."""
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
    for r in scene.robots:
        rec.log(f"world/robots/{r.name}", _transform(r.pose3.rotation().matrix(), r.pose3.translation()), static=True)
        for mesh in visual.meshes:
            rec.log(
                f"world/robots/{r.name}/links/{mesh.name}/mesh",
                rr.Mesh3D(vertex_positions=mesh.vertices, triangle_indices=mesh.triangles, vertex_normals=mesh.normals),
                static=True,
            )


def _log_collision(rec: rr.RecordingStream, entity: str, arm: PandaArm, q: np.ndarray) -> None:
    """The arm's collision capsules and spheres at q, in the base frame (rerun capsules start at their translation)."""
    state = arm.collision_state(q)
    lengths, radii, starts, quats = [], [], [], []
    for p, R, t in zip(arm.primitives, state.rotations, state.translations):
        half = float(getattr(p.shape, "halfLength", 0.0))
        lengths.append(2 * half)
        radii.append(float(p.shape.radius))
        starts.append(t - half * R[:, 2])
        quats.append(_quat_xyzw(R))
    rec.log(
        entity,
        rr.Capsules3D(lengths=lengths, radii=radii, translations=starts, quaternions=quats, colors=[COLLISION_COLOR]),
    )


def _log_robot(rec: rr.RecordingStream, entity: str, visual: PandaVisual, q: np.ndarray, color) -> None:
    """One keyframe of a robot: each visual geometry's pose and tint, and the collision layer."""
    for mesh, M in zip(visual.meshes, visual.placements(q)):
        rec.log(f"{entity}/links/{mesh.name}", _transform(M.rotation, M.translation))
        rec.log(f"{entity}/links/{mesh.name}/mesh", rr.Mesh3D.from_fields(albedo_factor=color))
    _log_collision(rec, f"{entity}/collision", panda_arm(), q)


class _Places:
    """Where the scene's entities are at a step: objects at `values`, robots at their TCP, tables fixed."""

    def __init__(self, scene: Scene, keys: Keys, values: gtsam.Values, visual: PandaVisual) -> None:
        self.scene, self.keys, self.values, self.visual = scene, keys, values, visual
        self.robots = {r.name: r.pose3 for r in scene.robots}
        self.tables = {t.name: np.asarray(t.pose3.translation()) for t in scene.tables}

    def chain(self, robot: str, step: int) -> np.ndarray:
        """The robot's joint chain at `step`, in the world."""
        return _world(self.robots[robot], self.visual.chain(self.values.atVector(self.keys.q(robot, step))))

    def point(self, entity: str, step: int) -> np.ndarray:
        if entity in self.robots:
            return self.chain(entity, step)[-1]
        if entity in self.tables:
            return self.tables[entity]
        return np.asarray(self.values.atPose3(self.keys.X(entity, step)).translation())


def _log_conflict_scene(rec: rr.RecordingStream, i: int, conflict: Conflict, nlp: FactoredNLP, places: _Places) -> None:
    """Conflict i in the 3D scene, static: its objects and arms at their steps, its constraints joined to them."""
    color, root = conflict_color(i), f"world/conflicts/{i}"
    steps = sorted({(nlp.variables[k].meta["entity"], nlp.variables[k].meta["step"]) for k in conflict.variables})
    objects = {o.name: o for o in places.scene.objects}
    boxes = [(objects[e], s) for e, s in steps if e in objects]
    if boxes:
        poses = [places.values.atPose3(places.keys.X(o.name, s)) for o, s in boxes]
        rec.log(
            f"{root}/objects",
            rr.Boxes3D(
                centers=[X.translation() for X in poses],
                sizes=[np.asarray(o.size) * 1.1 for o, _ in boxes],
                quaternions=[_quat_xyzw(X.rotation().matrix()) for X in poses],
                labels=[f"{o.name}@{s}" for o, s in boxes],
                colors=[color],
                fill_mode="MajorWireframe",
                radii=0.003,
            ),
            static=True,
        )
    arms = [(e, s) for e, s in steps if e in places.robots]
    if arms:
        rec.log(
            f"{root}/robots",
            rr.LineStrips3D(
                [places.chain(e, s) for e, s in arms], colors=[color], radii=0.01, labels=[f"{e}@{s}" for e, s in arms]
            ),
            static=True,
        )
    nodes, names, edges = [], [], []
    for a in sorted(conflict.constraints):
        c = nlp.constraints[a]
        ends = [places.point(e, c.meta["step"]) for e in c.meta["entities"]]
        node = np.mean(ends, axis=0) + np.array([0.0, 0.0, 0.05])
        while any(np.linalg.norm(node - other) < LABEL_GAP for other in nodes):  # stack labels that would overlap
            node = node + np.array([0.0, 0.0, LABEL_GAP])
        nodes.append(node)
        names.append(c.name)
        edges += [np.stack([node, end]) for end in ends]
    if nodes:
        rec.log(f"{root}/constraints", rr.Points3D(nodes, labels=names, colors=[color], radii=0.012), static=True)
        rec.log(f"{root}/constraints/edges", rr.LineStrips3D(edges, colors=[color], radii=0.002), static=True)


def _graph_layout(nlp: FactoredNLP, keys: Keys) -> dict[int, tuple[float, float]]:
    """Variables by step (x) and entity (y), absolute and relative object poses on two rows."""
    rows = {name: i for i, name in enumerate(keys.robots + keys.objects)}
    positions = {}
    for k, v in nlp.variables.items():
        sub = {"robot_q": 0.0, "object_abs": 0.0, "object_rel": 25.0}[v.kind]
        positions[k] = (160.0 * v.meta["step"], 60.0 * rows[v.meta["entity"]] + sub)
    return positions


def record(
    path: str | Path,
    scene: Scene,
    actions: Sequence[Action],
    nlp: FactoredNLP,
    conflicts: Sequence[Conflict] = (),
    values: gtsam.Values | None = None,
) -> Path:
    """Write the recording (module docstring): the scene per keyframe at `values` (e.g. a solve's), graph, conflicts."""
    values = values or nlp.values
    keys = Keys(tuple(r.name for r in scene.robots), tuple(o.name for o in scene.objects))
    visual = panda_visual()
    rec = open_recording(path, "gtsam-fnlp-manipulation", blueprint=blueprint(scene))
    log_z_up(rec)
    _log_static_scene(rec, scene, visual)
    places = _Places(scene, keys, values, visual)
    in_conflict: dict[tuple[str, int], int] = {}
    for i, c in enumerate(conflicts):
        _log_conflict_scene(rec, i, c, nlp, places)
        for k in c.variables:
            meta = nlp.variables[k].meta
            in_conflict.setdefault((meta["entity"], meta["step"]), i)
    log_factor_graph(rec, nlp, conflicts, entity="factor_graph", positions=_graph_layout(nlp, keys))
    for t in range(len(actions) + 1):
        rec.set_time(TIMELINE, sequence=t)
        if t == 0:  # the text view lists every line from here on: the conflicts head it
            log_conflict_text(rec, nlp, conflicts, entity="log/conflicts", describe=lambda c: describe_conflict(nlp, c))
        rec.log("log/action", rr.TextLog(f"step {t}: {actions[t - 1]}" if t else "step 0: start"))
        for o in scene.objects:
            X = values.atPose3(keys.X(o.name, t))
            hit = in_conflict.get((o.name, t))
            base = BLOCK_COLOR if o.cls == "block" else OBSTACLE_COLOR
            rec.log(
                f"world/objects/{o.name}",
                rr.Boxes3D(
                    centers=[X.translation()],
                    sizes=[o.size],
                    quaternions=[_quat_xyzw(X.rotation().matrix())],
                    labels=[o.name],
                    colors=[conflict_color(hit) if hit is not None else base],
                    fill_mode="solid",
                ),
            )
        for r in scene.robots:
            hit = in_conflict.get((r.name, t))
            color = conflict_color(hit) if hit is not None else ROBOT_COLOR
            _log_robot(rec, f"world/robots/{r.name}", visual, values.atVector(keys.q(r.name, t)), color)
    rec.flush()
    rec.disconnect()  # writes the file's footer, so readers need not scan it whole
    return Path(path)
