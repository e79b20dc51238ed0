"""Kernels: a keyframe's terms of one kind evaluated together inside a solve's batch (`gtsam_fnlp.batch`).

Most collision hinges of a plan are inactive: their bodies are far apart. Each term alone finds
that out with a small numpy broad phase of its own; `COLLISIONS` runs one broad phase over all the
collision terms of a keyframe (per robot configuration, each primitive's bounding ball against every
box and against the other robots' balls; for two boxes, each one's ball against the other box).
A robot's near term gets its rows from that broad phase's gaps, through the code its own function
runs after its broad phase (`constraints.near_pairs`, `constraints.collision_rows`): the gaps are
the ones it computes (same radii, frames and elementwise arithmetic), so the candidate pairs and the
rows are its own. A near box-box term is left to its own function. A term it skips is one whose pure
function would return all-zero rows, so the batch's rows are the terms' own. How it reads a batch's
list of terms is worked out once per list (`_Layout`).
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
from manip_factors.geometry import ball_gaps, bounding_radius, box_gaps, paired_box_gaps
from manip_factors.robot import Robot

# A pair the broad phase finds within margin + SLACK gets its exact distance: the slack covers coal's own
# tolerance, so a term the kernel skips has no active hinge.
SLACK = C.BROAD_PHASE_SLACK


@dataclass(frozen=True)
class _Pair:
    """What the broad phase needs of one collision term, fixed when the term is made.

    Side a is a robot or a box, side b a box (fixed or movable) or a robot; a fixed box's pose is known.
    """

    robot: Robot | None  # side a's robot (None: side a is a box)
    other: Robot | None  # side b's robot (robot-robot terms)
    box_a: coal.Box | None  # side a's box
    box_b: coal.Box | None  # side b's box
    fixed: gtsam.Pose3 | None  # side b's pose when it is fixed
    margin: float
    apart: bool = False  # the term's own reach test says every row is zero, whatever its variables


def _half(shape: coal.Box) -> np.ndarray:
    return np.asarray(shape.halfSide, dtype=np.float64)


def _pair(term: Term) -> _Pair:
    f, kw = term.residual.func, term.residual.keywords
    margin = float(kw.get("margin", C.COLLISION_MARGIN))
    if f is C.robot_fixed_collision:
        apart = C.reach_apart(kw["robot"], kw["fixed_pose"].translation(), kw["fixed"], margin)
        return _Pair(kw["robot"], None, None, kw["fixed"], kw["fixed_pose"], margin, apart)
    if f is C.robot_box_collision:
        return _Pair(kw["robot"], None, None, kw["box"], None, margin)
    if f is C.robot_robot_collision:
        apart = C.robots_apart(kw["robot1"], kw["robot2"], margin)
        return _Pair(kw["robot1"], kw["robot2"], None, None, None, margin, apart)
    if f is C.box_box_collision:
        return _Pair(None, None, kw["box1"], kw["box2"], None, margin)
    if f is C.box_fixed_collision:
        return _Pair(None, None, kw["box"], kw["fixed"], kw["fixed_pose"], margin)
    raise TypeError(f"{term.name}: not a collision term")


def _frames(poses: Sequence[gtsam.Pose3]) -> tuple[np.ndarray, np.ndarray]:
    """Rotations (k, 3, 3) and translations (k, 3) of `poses`, the same numbers as `rotation()`, `translation()`,
    read from one `matrix()` each (one call per pose instead of three)."""
    homogeneous = np.array([pose.matrix() for pose in poses]).reshape(-1, 4, 4)
    return homogeneous[:, :3, :3], homogeneous[:, :3, 3]


class _Boxes:
    """Side-b boxes of a group of terms: their half extents, radii and margins, and the fixed ones' frames.

    Radii, half extents and frames are those `constraints.box_bodies` gives the terms' own functions.
    """

    def __init__(self, pairs: Sequence[_Pair]) -> None:
        self.shapes = [p.box_b for p in pairs]
        self.half = np.array([_half(shape) for shape in self.shapes])
        self.radius = np.array([bounding_radius(shape) for shape in self.shapes])
        self.margin = np.array([p.margin for p in pairs])
        self.rotations = np.zeros((len(pairs), 3, 3))
        self.translations = np.zeros((len(pairs), 3))
        self.moving = [k for k, p in enumerate(pairs) if p.fixed is None]  # read from the term's second variable
        fixed = [k for k, p in enumerate(pairs) if p.fixed is not None]
        self.rotations[fixed], self.translations[fixed] = _frames([pairs[k].fixed for k in fixed])

    def frames(self, poses: Sequence[gtsam.Pose3]) -> tuple[np.ndarray, np.ndarray]:
        """All boxes' rotations and centres, the moving ones at `poses` (in `moving` order)."""
        R, t = self.rotations.copy(), self.translations.copy()
        if self.moving:
            R[self.moving], t[self.moving] = _frames(poses)
        return R, t


class _RobotGroup:
    """The terms of one robot configuration: robot-robot terms pair by pair, robot-box terms in one pass.

    Terms whose reach test is constant and says apart are left out: their rows are always zero.
    """

    def __init__(self, robot: Robot, members: list[int], pairs: Sequence[_Pair]) -> None:
        self.robot, self.first = robot, members[0]
        live = [i for i in members if not pairs[i].apart]
        self.robots = [i for i in live if pairs[i].other is not None]
        self.boxed = [i for i in live if pairs[i].other is None]
        self.boxes = _Boxes([pairs[i] for i in self.boxed]) if self.boxed else None
        self.fixed_sides = [  # the fixed boxes' side b, posed once
            None if pairs[i].fixed is None else C.box_bodies(pairs[i].box_b, pairs[i].fixed, variable=False)
            for i in self.boxed
        ]

    def evaluate(self, pairs: Sequence[_Pair], args: Sequence[Sequence[Any]], out: list[Result | None]) -> None:
        """Each near term's rows into `out`, from this group's one broad phase (the rest stay None)."""
        if not (self.robots or self.boxed):
            return
        bodies = C.robot_bodies(self.robot, args[self.first][0])
        for i in self.robots:  # every primitive pair's balls, as the term's own function finds them
            other = C.robot_bodies(pairs[i].other, args[i][1])
            out[i] = _rows(bodies, other, C.broad_phase_gaps(bodies, other), pairs[i].margin)
        if self.boxes is not None:
            self._boxed(self.boxes, bodies, pairs, args, out)

    def _boxed(
        self,
        boxes: _Boxes,
        bodies: C.Bodies,
        pairs: Sequence[_Pair],
        args: Sequence[Sequence[Any]],
        out: list[Result | None],
    ) -> None:
        """Each primitive's ball against each box and against the box's ball; exact rows for the near terms."""
        R, t = boxes.frames([args[self.boxed[k]][1] for k in boxes.moving])
        gap = np.maximum(
            ball_gaps(bodies.translations, bodies.radius, t, boxes.radius),
            box_gaps(bodies.translations, bodies.radius, R, t, boxes.half),
        )  # column k: `constraints.broad_phase_gaps` of term k's own sides
        for k in np.flatnonzero((gap < boxes.margin[None] + SLACK).any(axis=0)).tolist():
            i, side = self.boxed[k], self.fixed_sides[k]
            if side is None:  # a movable box: its term's own reach test first
                X = args[i][1]
                if C.reach_apart(self.robot, X.translation(), boxes.shapes[k], pairs[i].margin):
                    continue
                side = C.box_bodies(boxes.shapes[k], X)
            out[i] = _rows(bodies, side, gap[:, k : k + 1], pairs[i].margin)


def _rows(a: C.Bodies, b: C.Bodies, gap: np.ndarray, margin: float) -> Result | None:
    """`constraints.collision`'s rows of sides a and b from their pairs' lower bounds; None when no pair is near."""
    candidates = C.near_pairs(gap, margin)
    return C.collision_rows(a, b, candidates, margin) if candidates else None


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
            self.half_a = np.array([_half(p.box_a) for p in own])
            self.radius_a = np.sqrt((self.half_a * self.half_a).sum(-1))
            self.others = _Boxes(own)

    def near_boxes(self, args: Sequence[Sequence[Any]]) -> np.ndarray:
        """The box-side terms (indices) some lower bound puts within margin of their other box."""
        Ra, ta = _frames([args[i][0] for i in self.box_side])
        others = self.others
        Rb, tb = others.frames([args[self.box_side[k]][1] for k in others.moving])
        offset = ta - tb  # ball k against ball k
        gap = np.sqrt((offset * offset).sum(-1)) - self.radius_a - others.radius
        gap = np.maximum(gap, paired_box_gaps(ta, self.radius_a, Rb, tb, others.half))
        gap = np.maximum(gap, paired_box_gaps(tb, others.radius, Ra, ta, self.half_a))
        return self.box_side[gap < others.margin + SLACK]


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
        out: list[Result | None] = [None] * len(terms)
        for group in layout.groups:
            group.evaluate(layout.pairs, args, out)
        if len(layout.box_side):
            for i in layout.near_boxes(args).tolist():
                out[i] = terms[i].residual(*args[i])
        return out


COLLISIONS = CollisionKernel()
