"""A manipulation scene as plain data: fixed tables, movable boxes, Panda arms at base poses.

Every pose in a scene is planar-yawed, ``(x, y, z, yaw)``: tables, boxes resting on them and
robot bases are upright. Scenes save and load as JSON and are randomised from a seed
(`manip_factors.generate`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import gtsam
import numpy as np

from gtsam_fnlp.errors import FileFormatError

ObjectClass = Literal["block", "obstacle"]
SCENE_FORMAT = "gtsam-fnlp-scene/1"


def yaw_pose(x: float, y: float, z: float, yaw: float) -> gtsam.Pose3:
    """An upright pose: translation (x, y, z) and a rotation about world z."""
    return gtsam.Pose3(gtsam.Rot3.Yaw(yaw), np.array([x, y, z], dtype=np.float64))


@dataclass(frozen=True)
class Table:
    """A fixed box; its top face is the support surface, its centre frame the parent of what rests on it."""

    name: str
    pose: tuple[float, float, float, float]  # centre (x, y, z) and yaw
    size: tuple[float, float, float]

    @property
    def pose3(self) -> gtsam.Pose3:
        return yaw_pose(*self.pose)


@dataclass(frozen=True)
class MovableObject:
    """A box that can move: a graspable block, or a bigger obstacle (too wide for the gripper)."""

    name: str
    cls: ObjectClass
    size: tuple[float, float, float]
    table: str  # the table it starts on
    start: tuple[float, float, float]  # (x, y, yaw) on that table, in the table's frame


@dataclass(frozen=True)
class RobotPlacement:
    """A Panda arm's name and base pose."""

    name: str
    base: tuple[float, float, float, float]

    @property
    def pose3(self) -> gtsam.Pose3:
        return yaw_pose(*self.base)


@dataclass(frozen=True)
class Scene:
    """Tables, movable objects and robots; pure data."""

    tables: tuple[Table, ...]
    objects: tuple[MovableObject, ...]
    robots: tuple[RobotPlacement, ...]
    seed: int | None = None
    meta: dict = field(default_factory=dict, compare=False)

    def table(self, name: str) -> Table:
        return _by_name(self.tables, name, "table")

    def object(self, name: str) -> MovableObject:
        return _by_name(self.objects, name, "object")

    def robot(self, name: str) -> RobotPlacement:
        return _by_name(self.robots, name, "robot")

    def start_relative(self, name: str) -> gtsam.Pose3:
        """Start pose of an object relative to its table's centre frame, resting on the top face."""
        obj = self.object(name)
        x, y, yaw = obj.start
        return yaw_pose(x, y, 0.5 * (self.table(obj.table).size[2] + obj.size[2]), yaw)

    def start_pose(self, name: str) -> gtsam.Pose3:
        """World pose of a movable object at the start."""
        return self.table(self.object(name).table).pose3.compose(self.start_relative(name))

    @property
    def blocks(self) -> tuple[MovableObject, ...]:
        return tuple(o for o in self.objects if o.cls == "block")

    def to_dict(self) -> dict:
        return {"format": SCENE_FORMAT, **asdict(self)}

    @classmethod
    def from_dict(cls, doc: dict) -> Scene:
        if not isinstance(doc, dict) or doc.get("format") != SCENE_FORMAT:
            raise FileFormatError(f"not a {SCENE_FORMAT} document")
        try:
            return cls(
                tables=tuple(Table(t["name"], tuple(t["pose"]), tuple(t["size"])) for t in doc["tables"]),
                objects=tuple(
                    MovableObject(o["name"], o["cls"], tuple(o["size"]), o["table"], tuple(o["start"]))
                    for o in doc["objects"]
                ),
                robots=tuple(RobotPlacement(r["name"], tuple(r["base"])) for r in doc["robots"]),
                seed=doc.get("seed"),
                meta=doc.get("meta", {}),
            )
        except (KeyError, TypeError) as err:
            raise FileFormatError(f"malformed scene: missing or bad field {err}") from err

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1))

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        return cls.from_dict(json.loads(Path(path).read_text()))


def _by_name(items: tuple, name: str, what: str):
    for item in items:
        if item.name == name:
            return item
    raise KeyError(f"no {what} named {name!r}; have: {', '.join(i.name for i in items)}")
