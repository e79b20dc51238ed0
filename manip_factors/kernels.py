"""Kernels: a keyframe's terms of one kind evaluated together inside a solve's batch (`gtsam_fnlp.batch`).

Most collision hinges of a plan are inactive: their bodies are far apart. Each term alone finds
that out with a small numpy broad phase of its own; `COLLISIONS` runs one broad phase over every
pair of a keyframe at once (per robot configuration, every primitive against every other body)
and calls a term's own pure function only when one of its pairs may be within the margin. A term
it skips is one whose pure function would return all-zero rows, so the batch's rows are the terms'
own.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from weakref import WeakKeyDictionary

import coal
import gtsam
import numpy as np

from gtsam_fnlp.factors import Result, Term
from manip_factors import constraints as C
from manip_factors.geometry import box_gaps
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


def _sphere_gaps(centres: np.ndarray, radii: np.ndarray, others: np.ndarray, other_radii: np.ndarray) -> np.ndarray:
    diff = centres[:, None] - others[None]
    return np.sqrt((diff * diff).sum(-1)) - radii[:, None] - other_radii[None]


class CollisionKernel:
    """The collision hinges of a keyframe: one broad phase, exact distances only for near pairs.

    A pair's lower bound on its distance is the largest of its bounding balls' gap and, where a side
    is a box, the gap between the other side's balls and that box (`geometry.box_gaps`).
    """

    def __init__(self) -> None:
        self._pairs: WeakKeyDictionary[Term, _Pair] = WeakKeyDictionary()

    def pair(self, term: Term) -> _Pair:
        found = self._pairs.get(term)
        if found is None:
            found = self._pairs[term] = _pair(term)
        return found

    def __call__(self, terms: Sequence[Term], args: Sequence[Sequence[Any]]) -> list[Result | None]:
        pairs = [self.pair(term) for term in terms]
        near = np.zeros(len(terms), dtype=bool)
        by_config: dict[int, tuple[Robot, np.ndarray, list[int]]] = {}  # robot-side terms per configuration
        boxes: list[int] = []
        for i, pair in enumerate(pairs):
            if pair.robot is None:
                boxes.append(i)
            else:
                q = args[i][0]
                by_config.setdefault(id(q), (pair.robot, q, []))[2].append(i)
        for robot, q, members in by_config.values():
            bodies = C.robot_bodies(robot, q)
            for i in members:  # robots: every primitive pair's balls
                if pairs[i].other is not None:
                    other = C.robot_bodies(pairs[i].other, args[i][1])
                    gap = _sphere_gaps(bodies.translations, bodies.radius, other.translations, other.radius)
                    near[i] = bool((gap < pairs[i].margin + SLACK).any())
            boxed = [i for i in members if pairs[i].other is None]
            if boxed:  # boxes: each primitive's ball against the box, and against the box's ball
                frames = [_frame(pairs[i].fixed if pairs[i].fixed is not None else args[i][1]) for i in boxed]
                R = np.array([f[0] for f in frames])
                t = np.array([f[1] for f in frames])
                half = np.array([pairs[i].half_b for i in boxed])
                radii = np.sqrt((half * half).sum(-1))
                gap = np.maximum(
                    _sphere_gaps(bodies.translations, bodies.radius, t, radii),
                    box_gaps(bodies.translations, bodies.radius, R, t, half),
                )
                margin = np.array([pairs[i].margin for i in boxed])
                near[np.asarray(boxed)] = (gap < margin[None] + SLACK).any(axis=0)
        if boxes:
            frames_a = [_frame(args[i][0]) for i in boxes]
            frames_b = [_frame(pairs[i].fixed if pairs[i].fixed is not None else args[i][1]) for i in boxes]
            Ra, ta = np.array([f[0] for f in frames_a]), np.array([f[1] for f in frames_a])
            Rb, tb = np.array([f[0] for f in frames_b]), np.array([f[1] for f in frames_b])
            ha = np.array([pairs[i].half_a for i in boxes])
            hb = np.array([pairs[i].half_b for i in boxes])
            ra, rb = np.sqrt((ha * ha).sum(-1)), np.sqrt((hb * hb).sum(-1))
            offset = ta - tb
            gap = np.sqrt((offset * offset).sum(-1)) - ra - rb
            gap = np.maximum(gap, _paired_box_gaps(ta, ra, Rb, tb, hb))
            gap = np.maximum(gap, _paired_box_gaps(tb, rb, Ra, ta, ha))
            margin = np.array([pairs[i].margin for i in boxes])
            near[np.asarray(boxes)] = gap < margin + SLACK
        return [term.residual(*a) if close else None for term, a, close in zip(terms, args, near)]


def _paired_box_gaps(
    centres: np.ndarray, radii: np.ndarray, rotations: np.ndarray, translations: np.ndarray, halves: np.ndarray
) -> np.ndarray:
    """Ball k against box k, for k = 1..m: the diagonal of `box_gaps` without its off-diagonal work."""
    local = np.einsum("mi,mij->mj", centres - translations, rotations)
    excess = np.maximum(np.abs(local) - halves, 0.0)
    return np.sqrt((excess * excess).sum(-1)) - radii


COLLISIONS = CollisionKernel()
