"""Recordings and plots read back: which entities exist, which are static, what every keyframe shows."""

from __future__ import annotations

import pytest
import rerun as rr

from gtsam_fnlp import find_conflicts
from gtsam_fnlp.rerun_log import (
    conflict_color,
    recording_entities,
    recording_rows,
    recording_texts,
    rgba32,
)
from manip_factors.actions import Action
from manip_factors.builder import build_nlp
from manip_factors.viz import TIMELINE, panda_visual, record
from tests.manip.test_manip_builder import two_arm_scene

UNREACHABLE = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")]  # t3 beyond r1's reach
MESH = ("Mesh3D:vertex_positions", "Mesh3D:triangle_indices", "Mesh3D:vertex_normals")


@pytest.fixture(scope="module")
def manip(tmp_path_factory):
    """A two-step infeasible plan, its expert conflict, and its recording read back."""
    scene = two_arm_scene()
    nlp = build_nlp(scene, UNREACHABLE)
    conflicts = find_conflicts(nlp, method="expert")
    path = record(
        tmp_path_factory.mktemp("rec") / "m.rrd", scene, UNREACHABLE, nlp, conflicts, values=nlp.solve().values
    )
    return scene, nlp, conflicts, path, recording_entities(path)


def test_fixed_parts_are_static_and_z_is_up(manip) -> None:
    scene, _, _, path, entities = manip
    assert entities["/world"].static == {"ViewCoordinates:xyz"}
    ((_, (xyz,)),) = recording_rows(path, "/world", "ViewCoordinates:xyz", TIMELINE)
    assert xyz == [d.value for d in rr.ViewCoordinates.RIGHT_HAND_Z_UP.coordinates]  # right, forward, up
    assert {"Boxes3D:centers", "Boxes3D:half_sizes"} <= entities["/world/tables"].static
    assert not entities["/world/tables"].temporal
    for part in ("/factor_graph", "/factor_graph/labels"):
        assert {"GraphNodes:node_ids", "GraphNodes:positions"} <= entities[part].static and not entities[part].temporal
    assert "GraphEdges:edges" in entities["/factor_graph"].static
    for r in scene.robots:
        assert "Transform3D:translation" in entities[f"/world/robots/{r.name}"].static


def test_panda_meshes_once_static_links_move_per_keyframe(manip) -> None:
    scene, _, _, path, entities = manip
    keyframes = set(range(len(UNREACHABLE) + 1))
    names = [m.name for m in panda_visual().meshes]
    assert len(names) >= 10 and {"panda_link0_0", "panda_hand_0", "panda_leftfinger_0"} <= set(names)
    for r in scene.robots:
        for name in names:
            link, mesh = (
                entities[f"/world/robots/{r.name}/links/{name}"],
                entities[f"/world/robots/{r.name}/links/{name}/mesh"],
            )
            assert set(MESH) <= mesh.static and not set(MESH) & set(mesh.temporal)  # the mesh once, never again
            assert mesh.times(TIMELINE, "Mesh3D:albedo_factor") == keyframes  # only its tint per keyframe
            assert link.times(TIMELINE, "Transform3D:translation") == keyframes and not link.static
        collision = entities[f"/world/robots/{r.name}/collision"]  # the optional layer, its own entity
        assert collision.times(TIMELINE, "Capsules3D:radii") == keyframes
    assert path.stat().st_size < 8e6  # two arms' meshes (~2.7 MB each) once, transforms per keyframe


def test_conflict_is_highlighted_at_every_keyframe(manip) -> None:
    _, nlp, conflicts, path, entities = manip
    (conflict,) = conflicts
    red = rgba32(conflict_color(0))
    highlight = [
        "/factor_graph",
        "/factor_graph/labels",
        "/world/conflicts/0/objects",
        "/world/conflicts/0/robots",
        "/world/conflicts/0/constraints",
        "/world/conflicts/0/constraints/edges",
        "/log/conflicts",
    ]
    for t in range(len(UNREACHABLE) + 1):
        for entity in highlight:
            assert entities[entity].shown_at(TIMELINE, t), (entity, t)
    ((_, colors),) = recording_rows(path, "/factor_graph", "GraphNodes:colors", TIMELINE)
    ids = [f"v{k}" for k in nlp.keys] + [f"c{c.index}" for c in nlp.constraints]
    in_conflict = {f"v{k}" for k in conflict.variables} | {f"c{i}" for i in conflict.constraints}
    assert {i for i, c in zip(ids, colors) if c == red} == in_conflict
    ((_, labels),) = recording_rows(path, "/world/conflicts/0/constraints", "Points3D:labels", TIMELINE)
    assert sorted(labels) == sorted(nlp.constraints[i].name for i in conflict.constraints)
    (text,) = recording_texts(path, "/log/conflicts")
    assert "place b1 on t3 with r1" in text


def test_robot_in_conflict_is_tinted_at_its_steps_only(manip) -> None:
    _, nlp, conflicts, path, _ = manip
    steps = {nlp.variables[k].meta["step"] for k in conflicts[0].variables if nlp.variables[k].meta["entity"] == "r1"}
    assert steps  # the unreachable place names r1's configuration
    tint = dict(recording_rows(path, "/world/robots/r1/links/panda_link3_0/mesh", "Mesh3D:albedo_factor", TIMELINE))
    red = rgba32(conflict_color(0))
    assert {t for t, (c,) in tint.items() if c == red} == steps


def test_palette_gives_every_conflict_its_own_colour() -> None:
    colors = [conflict_color(i) for i in range(40)]
    assert len(set(colors)) == 40 and all(len(c) == 4 and all(0 <= v <= 255 for v in c) for c in colors)


def test_training_curve_shows_every_shipped_member(tmp_path) -> None:
    import torch

    from gnn.cli import DEFAULT_MODEL
    from gnn.train import plot_checkpoint

    doc = torch.load(DEFAULT_MODEL, map_location="cpu", weights_only=True)
    members = doc["members"] if doc["arch"] == "ensemble" else [doc]
    png = tmp_path / "curve.png"
    labels = plot_checkpoint(DEFAULT_MODEL, png)
    for m in members:
        metrics = m["metrics"]
        kept = f"seed {metrics['seed']}: epoch {metrics['best_epoch']} of {metrics['history'][-1]['epoch']} kept"
        assert any(kept in label for label in labels), (kept, labels)
    assert "selected epoch (the weights kept)" in labels
    assert png.stat().st_size > 20_000
