"""Random scenes and action sequences for the paper's four settings (§VI-A), from a seed.

Nothing is planted: robots, tables and objects are placed at random, sequences are random
walks over the symbolic state, and whether a plan is feasible is left to the geometry —
targets out of reach, obstacles beside blocks that leave no room for the fingers, handovers
between robots whose workspaces barely meet, towers that collide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from manip_factors.actions import Action, Parent, simulate
from manip_factors.scene import MovableObject, RobotPlacement, Scene, Table

TABLE_HEIGHT = 0.05  # tables are slabs whose top face is at z = 0, the robots' base height


@dataclass(frozen=True)
class Setting:
    """How many of each, and how long the sequences are."""

    name: str
    blocks: int = 3
    obstacles: int = 2
    robots: int = 2
    tables: int = 3
    min_length: int = 4
    max_length: int = 7


SETTINGS: dict[str, Setting] = {
    "train": Setting("train"),
    "blocks": Setting("blocks", blocks=5),
    "robots": Setting("robots", robots=3),
    "actions": Setting("actions", min_length=8, max_length=10),
    # not a paper setting: a small one for smoke tests and benchmarks of the pipeline itself
    "tiny": Setting("tiny", blocks=2, obstacles=1, robots=1, tables=2, min_length=2, max_length=3),
}


def setting(name: str) -> Setting:
    if name not in SETTINGS:
        raise KeyError(f"unknown setting {name!r}; known: {', '.join(SETTINGS)}")
    return SETTINGS[name]


ATTEMPTS = 200  # rejection-sampling tries per table or object before the layout is drawn anew


def random_scene(s: Setting, rng: np.random.Generator, seed: int | None = None) -> Scene:
    """Robots on a ring facing the centre, small tables in front of them, boxes on the tables.

    Rejection sampling keeps bodies apart; a layout with no room left is drawn anew from the
    same random stream, so a seed always gives one scene.
    """
    for _ in range(100):
        scene = _try_scene(s, rng, seed)
        if scene is not None:
            return scene
    raise RuntimeError(f"no valid {s.name} scene in 100 layouts (seed {seed})")


def _try_scene(s: Setting, rng: np.random.Generator, seed: int | None) -> Scene | None:
    """One layout attempt; None when a table or an object finds no free spot."""
    robots = []
    offset = rng.uniform(0, 2 * math.pi)
    for i in range(s.robots):
        angle = offset + 2 * math.pi * i / s.robots + rng.uniform(-0.3, 0.3)
        radius = rng.uniform(0.45, 0.7)
        x, y = radius * math.cos(angle), radius * math.sin(angle)
        yaw = angle + math.pi + rng.uniform(-0.4, 0.4)
        robots.append(RobotPlacement(f"r{i + 1}", (x, y, 0.0, yaw)))

    tables: list[Table] = []
    for _ in range(ATTEMPTS * s.tables):
        if len(tables) == s.tables:
            break
        size = (rng.uniform(0.3, 0.5), rng.uniform(0.3, 0.5), TABLE_HEIGHT)
        near = robots[len(tables) % len(robots)]  # each table in front of some robot, at a random reach
        r, a = rng.uniform(0.35, 0.85), near.base[3] + rng.uniform(-1.2, 1.2)
        centre = np.array([near.base[0] + r * math.cos(a), near.base[1] + r * math.sin(a)])
        half = 0.5 * math.hypot(size[0], size[1])
        if any(np.hypot(*(centre - rb.base[:2])) < half + 0.15 for rb in robots):
            continue
        if any(np.hypot(*(centre - t.pose[:2])) < half + 0.5 * math.hypot(*t.size[:2]) + 0.05 for t in tables):
            continue
        tables.append(
            Table(f"t{len(tables) + 1}", (centre[0], centre[1], -TABLE_HEIGHT / 2, rng.uniform(-0.5, 0.5)), size)
        )
    if len(tables) < s.tables:
        return None

    objects: list[MovableObject] = []
    footprints: dict[str, list[tuple[np.ndarray, float]]] = {t.name: [] for t in tables}
    specs = [("block", f"b{i + 1}") for i in range(s.blocks)] + [("obstacle", f"o{i + 1}") for i in range(s.obstacles)]
    for cls, name in specs:
        if cls == "block":
            size = (rng.uniform(0.04, 0.06), rng.uniform(0.04, 0.06), rng.uniform(0.04, 0.07))
        else:
            size = (rng.uniform(0.10, 0.14), rng.uniform(0.10, 0.14), rng.uniform(0.15, 0.25))
        radius = 0.5 * math.hypot(size[0], size[1])
        for _ in range(ATTEMPTS):
            table = tables[rng.integers(len(tables))]
            lim = 0.5 * np.array(table.size[:2]) - radius
            if np.any(lim <= 0):
                continue
            xy = rng.uniform(-lim, lim)
            if all(np.hypot(*(xy - c)) > radius + rc + 0.02 for c, rc in footprints[table.name]):
                break
        else:
            return None
        footprints[table.name].append((xy, radius))
        objects.append(MovableObject(name, cls, size, table.name, (xy[0], xy[1], rng.uniform(-math.pi, math.pi))))
    return Scene(tuple(tables), tuple(objects), tuple(robots), seed=seed)


REACH_HINT = 0.75  # a rough reach, only used to prefer robots near the action (a planner's heuristic)


def _where(scene: Scene, name: str, parents: dict[str, Parent]) -> np.ndarray:
    """Rough xy of a table, or of an object through its support chain (held objects: the robot base)."""
    if name in {t.name for t in scene.tables}:
        return np.array(scene.table(name).pose[:2])
    p = parents[name]
    if p.kind == "gripper":
        return np.array(scene.robot(p.name).base[:2])
    return _where(scene, p.name, parents)


def _near(scene: Scene, robot: str, xy: np.ndarray) -> float:
    """Preference weight: 1 for a robot within the rough reach of xy, small beyond it."""
    d = float(np.hypot(*(np.array(scene.robot(robot).base[:2]) - xy)))
    return 1.0 if d < REACH_HINT else 0.15


def random_sequence(scene: Scene, length: int, rng: np.random.Generator) -> list[Action]:
    """A random walk of `length` symbolically valid actions: picks, places (on tables or blocks), handovers.

    Like a task planner with a rough geometric heuristic, it prefers robots near where they act;
    whether the plan is feasible is still decided by the geometry alone.
    """
    actions: list[Action] = []
    tables = [t.name for t in scene.tables]
    blocks = [b.name for b in scene.blocks]
    robots = [r.name for r in scene.robots]
    while len(actions) < length:
        parents = simulate(scene, actions)[-1]
        held = {p.name: o for o, p in parents.items() if p.kind == "gripper"}
        clear = [
            b
            for b in blocks
            if parents[b].kind != "gripper" and all(p != Parent("object", b) for p in parents.values())
        ]
        options: list[tuple[float, Action]] = []
        for r in robots:
            if r in held:
                obj = held[r]
                for t in tables:
                    w = _near(scene, r, _where(scene, t, parents))
                    options.append((w / len(tables), Action("place", r, obj, support=t)))
                towers = [b for b in clear if b != obj]
                for b in towers:
                    w = _near(scene, r, _where(scene, b, parents))
                    options.append((0.8 * w / len(towers), Action("place", r, obj, support=b)))
                takers = [o for o in robots if o not in held and o != r]
                for o in takers:
                    w = _near(
                        scene, o, np.array(scene.robot(r).base[:2]) * 0.5 + np.array(scene.robot(o).base[:2]) * 0.5
                    )
                    options.append((0.4 * w / len(takers), Action("handover", o, obj, giver=r)))
            else:
                for b in clear:
                    w = _near(scene, r, _where(scene, b, parents))
                    options.append((w / len(clear), Action("pick", r, b)))
        if not options:
            break
        weights = np.array([w for w, _ in options])
        actions.append(options[rng.choice(len(options), p=weights / weights.sum())][1])
    return actions


def random_problem(setting_name: str, seed: int) -> tuple[Scene, list[Action]]:
    """Scene and action sequence number `seed` of a setting: the same seed, the same problem."""
    s = setting(setting_name)
    rng = np.random.default_rng([seed, sum(map(ord, s.name))])
    scene = random_scene(s, rng, seed=seed)
    length = int(rng.integers(s.min_length, s.max_length + 1))
    return scene, random_sequence(scene, length, rng)
