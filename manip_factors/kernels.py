"""Kernels: a keyframe's terms of one kind evaluated together inside a solve's batch (`gtsam_fnlp.batch`).

Most collision hinges of a plan are inactive: their bodies are far apart. Each term alone finds
that out with a small numpy broad phase of its own; `COLLISIONS` runs one broad phase over all the
collision terms of a keyframe (per robot configuration, each primitive's bounding ball against every
box and against the other robots' balls; for two boxes, each one's ball against the other box) and
calls a term's own pure function only where a lower bound on a pair's distance is within the margin.
A term it skips is one whose pure function would return all-zero rows, so the batch's rows are the
terms' own. How it reads a batch's list of terms is worked out once per list (`_Layout`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from weakref import WeakKeyDictionary

import coal
import gtsam
import numpy as np

from gtsam_fnlp.factors import Result, Term
from manip_factors import constraints as C
from manip_factors.geometry import ball_gaps, box_gaps, paired_box_gaps
from manip_factors.robot import Robot

# A pair the broad phase finds within margin + SLACK is left to the term's exact function: the slack
# covers coal's own tolerance, so a term the kernel skips has no active hinge.
SLACK = C.BROAD_PHASE_SLACK


@dataclass(frozen=True)
class _Pair:
    """What the broad phase needs of one collision term, fixed when the term is made.

    Side a is a robot or a box, side b a box (fixed or movable) or a robot; a fixed box's pose is known.
    """

    robot: Robot | None  # side a's robot (None: side a is a box)
    other: Robot | None  # side b's robot (robot-robot terms)
    half_a: np.ndarray | None  # side a's half extents when it is a box
    half_b: np.ndarray | None  # side b's half extents when it is a box
    fixed: gtsam.Pose3 | None  # side b's pose when it is fixed
    margin: float


def _half(shape: coal.Box) -> np.ndarray:
    return np.asarray(shape.halfSide, dtype=np.float64)


def _pair(term: Term) -> _Pair:
    f, kw = term.residual.func, term.residual.keywords
    margin = float(kw.get("margin", C.COLLISION_MARGIN))
    if f is C.robot_fixed_collision:
        return _Pair(kw["robot"], None, None, _half(kw["fixed"]), kw["fixed_pose"], margin)
    if f is C.robot_box_collision:
        return _Pair(kw["robot"], None, None, _half(kw["box"]), None, margin)
    if f is C.robot_robot_collision:
        return _Pair(kw["robot1"], kw["robot2"], None, None, None, margin)
    if f is C.box_box_collision:
        return _Pair(None, None, _half(kw["box1"]), _half(kw["box2"]), None, margin)
    if f is C.box_fixed_collision:
        return _Pair(None, None, _half(kw["box"]), _half(kw["fixed"]), kw["fixed_pose"], margin)
    raise TypeError(f"{term.name}: not a collision term")


def _frame(pose: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    return pose.rotation().matrix(), pose.translation()


class _Boxes:
    """Side-b boxes of a group of terms: their half extents, radii and margins, and the fixed ones' frames."""

    def __init__(self, pairs: Sequence[_Pair]) -> None:
        self.half = np.array([p.half_b for p in pairs])
        self.radius = np.sqrt((self.half * self.half).sum(-1))
        self.margin = np.array([p.margin for p in pairs])
        self.rotations = np.zeros((len(pairs), 3, 3))
        self.translations = np.zeros((len(pairs), 3))
        self.moving = [k for k, p in enumerate(pairs) if p.fixed is None]  # read from the term's second variable
        for k, p in enumerate(pairs):
            if p.fixed is not None:
                self.rotations[k], self.translations[k] = _frame(p.fixed)

    def frames(self, poses: Sequence[gtsam.Pose3]) -> tuple[np.ndarray, np.ndarray]:
        """All boxes' rotations and centres, the moving ones at `poses` (in `moving` order)."""
        R, t = self.rotations.copy(), self.translations.copy()
        for k, pose in zip(self.moving, poses):
            R[k], t[k] = _frame(pose)
        return R, t


class _RobotGroup:
    """The terms of one robot configuration: robot-robot terms pair by pair, robot-box terms in one pass."""

    def __init__(self, robot: Robot, members: list[int], pairs: Sequence[_Pair]) -> None:
        self.robot, self.first = robot, members[0]
        self.robots = [i for i in members if pairs[i].other is not None]
        self.boxed = np.array([i for i in members if pairs[i].other is None], dtype=int)
        self.boxes = _Boxes([pairs[i] for i in self.boxed]) if len(self.boxed) else None


class _Layout:
    """How the kernel reads one batch's list of collision terms, fixed once per list."""

    def __init__(self, terms: Sequence[Term], pairs: Sequence[_Pair]) -> None:
        self.terms = tuple(terms)  # kept alive: the layout is found by their ids
        self.pairs = tuple(pairs)
        groups: dict[int, list[int]] = {}
        for i, (term, pair) in enumerate(zip(terms, pairs)):
            if pair.robot is not None:
                groups.setdefault(term.keys[0], []).append(i)  # one configuration: one group
        self.groups = [_RobotGroup(pairs[m[0]].robot, m, pairs) for m in groups.values()]
        self.box_side = np.array([i for i, p in enumerate(pairs) if p.robot is None], dtype=int)
        if len(self.box_side):
            own = [pairs[i] for i in self.box_side]
            self.half_a = np.array([p.half_a for p in own])
            self.radius_a = np.sqrt((self.half_a * self.half_a).sum(-1))
            self.others = _Boxes(own)


class CollisionKernel:
    """The collision hinges of a keyframe: one broad phase, exact distances only for near pairs.

    A pair's lower bound on its distance is the largest of its bounding balls' gap and, where a side
    is a box, the gap between the other side's balls and that box (`geometry.box_gaps`).
    """

    def __init__(self, layouts: int = 4096) -> None:
        self._pairs: WeakKeyDictionary[Term, _Pair] = WeakKeyDictionary()
        self._layouts: OrderedDict[tuple[int, ...], _Layout] = OrderedDict()
        self._size = layouts

    def pair(self, term: Term) -> _Pair:
        found = self._pairs.get(term)
        if found is None:
            found = self._pairs[term] = _pair(term)
        return found

    def layout(self, terms: Sequence[Term]) -> _Layout:
        key = tuple(map(id, terms))
        found = self._layouts.get(key)
        if found is None:
            found = self._layouts[key] = _Layout(terms, [self.pair(t) for t in terms])
            if len(self._layouts) > self._size:
                self._layouts.popitem(last=False)
        else:
            self._layouts.move_to_end(key)
        return found

    def __call__(self, terms: Sequence[Term], args: Sequence[Sequence[Any]]) -> list[Result | None]:
        layout = self.layout(terms)
        near = np.zeros(len(terms), dtype=bool)
        for group in layout.groups:
            bodies = C.robot_bodies(group.robot, args[group.first][0])
            for i in group.robots:  # every primitive pair's balls
                other = C.robot_bodies(layout.pairs[i].other, args[i][1])
                gap = ball_gaps(bodies.translations, bodies.radius, other.translations, other.radius)
                near[i] = bool((gap < layout.pairs[i].margin + SLACK).any())
            boxes = group.boxes
            if boxes is not None:  # each primitive's ball against each box, and against the box's ball
                R, t = boxes.frames([args[group.boxed[k]][1] for k in boxes.moving])
                gap = np.maximum(
                    ball_gaps(bodies.translations, bodies.radius, t, boxes.radius),
                    box_gaps(bodies.translations, bodies.radius, R, t, boxes.half),
                )
                near[group.boxed] = (gap < boxes.margin[None] + SLACK).any(axis=0)
        if len(layout.box_side):
            frames = [_frame(args[i][0]) for i in layout.box_side]
            Ra, ta = np.array([f[0] for f in frames]), np.array([f[1] for f in frames])
            others = layout.others
            Rb, tb = others.frames([args[layout.box_side[k]][1] for k in others.moving])
            offset = ta - tb  # ball k against ball k
            gap = np.sqrt((offset * offset).sum(-1)) - layout.radius_a - others.radius
            gap = np.maximum(gap, paired_box_gaps(ta, layout.radius_a, Rb, tb, others.half))
            gap = np.maximum(gap, paired_box_gaps(tb, others.radius, Ra, ta, layout.half_a))
            near[layout.box_side] = gap < others.margin + SLACK
        return [term.residual(*a) if close else None for term, a, close in zip(terms, args, near)]


COLLISIONS = CollisionKernel()
