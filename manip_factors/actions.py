"""High-level actions and their symbolic effect: who holds or supports each object, step by step."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from gtsam_fnlp.errors import FnlpError
from manip_factors.scene import Scene

Verb = Literal["pick", "place", "handover"]
ParentKind = Literal["table", "gripper", "object"]


class InvalidSequenceError(FnlpError):
    """An action's symbolic precondition does not hold (e.g. picking with a full gripper)."""


@dataclass(frozen=True)
class Action:
    """pick(robot, obj) · place(robot, obj, support) · handover(giver → robot, obj)."""

    verb: Verb
    robot: str
    obj: str
    support: str | None = None  # place: a table or another object
    giver: str | None = None  # handover: the robot that holds the object before

    def __str__(self) -> str:
        if self.verb == "pick":
            return f"pick {self.obj} with {self.robot}"
        if self.verb == "place":
            return f"place {self.obj} on {self.support} with {self.robot}"
        return f"hand {self.obj} from {self.giver} to {self.robot}"

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if v is not None}

    @classmethod
    def from_dict(cls, doc: dict) -> Action:
        return cls(**doc)


@dataclass(frozen=True)
class Parent:
    """What an object's relative pose is relative to."""

    kind: ParentKind
    name: str


def simulate(scene: Scene, actions: list[Action]) -> list[dict[str, Parent]]:
    """Each object's parent at every keyframe t = 0..T; raises if a precondition fails."""
    tables = {t.name for t in scene.tables}
    robots = {r.name for r in scene.robots}
    graspable = {o.name for o in scene.blocks}
    parents = {o.name: Parent("table", o.table) for o in scene.objects}
    frames = [dict(parents)]

    def holding(robot: str) -> str | None:
        return next((o for o, p in parents.items() if p == Parent("gripper", robot)), None)

    def clear(obj: str) -> bool:
        return all(p != Parent("object", obj) for p in parents.values())

    for t, a in enumerate(actions, 1):
        where = f"step {t} ({a})"
        if a.robot not in robots:
            raise InvalidSequenceError(f"{where}: no robot named {a.robot!r}")
        if a.obj not in parents:
            raise InvalidSequenceError(f"{where}: no object named {a.obj!r}")
        if a.verb == "pick":
            if a.obj not in graspable:
                raise InvalidSequenceError(f"{where}: {a.obj} is not a graspable block")
            if holding(a.robot) is not None:
                raise InvalidSequenceError(f"{where}: {a.robot} already holds {holding(a.robot)}")
            if parents[a.obj].kind == "gripper" or not clear(a.obj):
                raise InvalidSequenceError(f"{where}: {a.obj} is held or has something on top")
            parents[a.obj] = Parent("gripper", a.robot)
        elif a.verb == "place":
            if holding(a.robot) != a.obj:
                raise InvalidSequenceError(f"{where}: {a.robot} does not hold {a.obj}")
            if a.support in tables:
                parents[a.obj] = Parent("table", a.support)
            elif a.support in graspable and a.support != a.obj:
                if parents[a.support].kind == "gripper" or not clear(a.support):
                    raise InvalidSequenceError(f"{where}: {a.support} is held or has something on top")
                parents[a.obj] = Parent("object", a.support)
            else:
                raise InvalidSequenceError(f"{where}: {a.support!r} is neither a table nor another block")
        elif a.verb == "handover":
            if a.giver not in robots or a.giver == a.robot:
                raise InvalidSequenceError(f"{where}: bad giver {a.giver!r}")
            if holding(a.giver) != a.obj:
                raise InvalidSequenceError(f"{where}: {a.giver} does not hold {a.obj}")
            if holding(a.robot) is not None:
                raise InvalidSequenceError(f"{where}: {a.robot} already holds {holding(a.robot)}")
            parents[a.obj] = Parent("gripper", a.robot)
        else:
            raise InvalidSequenceError(f"{where}: unknown verb {a.verb!r}")
        frames.append(dict(parents))
    return frames
