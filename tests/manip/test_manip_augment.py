"""The planar augmentation is what moving the whole scene does to z⁰, and that motion keeps feasibility."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gnn.errors import ModelMismatchError
from gnn.train import augmenter, train
from gtsam_fnlp.records import GraphRecord
from manip_factors.actions import Action
from manip_factors.augment import augment_record, planar_motion
from manip_factors.builder import build_nlp
from manip_factors.features import DATA_DIM
from manip_factors.scene import Scene
from tests.manip.test_manip_builder import two_arm_scene

YAW, SHIFT = 0.7, np.array([0.4, -0.3])
PLAN = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t2")]


def moved(scene: Scene, yaw: float, shift: np.ndarray) -> Scene:
    """Every table and robot base turned by `yaw` about z, then shifted; objects start where they were on their tables."""

    def move(pose: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        x, y, z, a = pose
        c, s = math.cos(yaw), math.sin(yaw)
        return (c * x - s * y + shift[0], s * x + c * y + shift[1], z, a + yaw)

    return dataclasses.replace(
        scene,
        tables=tuple(dataclasses.replace(t, pose=move(t.pose)) for t in scene.tables),
        robots=tuple(dataclasses.replace(r, base=move(r.base)) for r in scene.robots),
    )


def test_planar_motion_keeps_distances_and_leaves_empty_slots_empty() -> None:
    rng = np.random.default_rng(3)
    poses = np.concatenate([rng.normal(size=(5, 3)), rng.normal(size=(5, 4))], axis=1)
    poses[:, 3:] /= np.linalg.norm(poses[:, 3:], axis=1, keepdims=True)
    poses[2] = 0.0  # an empty slot (a rel_place whose support is a block)
    out = planar_motion(poses, YAW, SHIFT)
    assert np.all(out[2] == 0.0)
    real = [0, 1, 3, 4]
    d = lambda p: np.linalg.norm(p[real, None, :3] - p[None, real, :3], axis=2)  # noqa: E731
    np.testing.assert_allclose(d(out), d(poses), atol=1e-12)
    np.testing.assert_allclose(out[real, 2], poses[real, 2])  # heights stay
    np.testing.assert_allclose(np.linalg.norm(out[real, 3:], axis=1), 1.0)


def test_the_augmentation_is_the_features_of_the_moved_scene_and_keeps_feasibility() -> None:
    scene = two_arm_scene()
    nlp, there = build_nlp(scene, PLAN), build_nlp(moved(scene, YAW, SHIFT), PLAN)
    record, expected = GraphRecord.from_nlp(nlp), GraphRecord.from_nlp(there)

    class Fixed:  # an rng that draws this test's motion
        def uniform(self, *_: float) -> float:
            return YAW

        def normal(self, *_: float, size: int) -> np.ndarray:
            return SHIFT

    got = augment_record(record, Fixed())  # type: ignore[arg-type]
    data = slice(0, 6 + DATA_DIM)  # class data: exact up to float32; x⁰ of robots comes from IK, so a looser match
    np.testing.assert_allclose(got.features[:, data], expected.features[:, data], atol=1e-5)
    np.testing.assert_allclose(got.features, expected.features, atol=1e-3)
    assert got.conflicts == record.conflicts and got.constraint_vars == record.constraint_vars
    assert nlp.is_feasible() and there.is_feasible()  # a real solve in each placement
    far = [Action("pick", "r1", "b1"), Action("place", "r1", "b1", support="t3")]  # t3 is out of reach
    assert not build_nlp(scene, far).is_feasible() and not build_nlp(moved(scene, YAW, SHIFT), far).is_feasible()


def test_augmenter_is_found_by_builder_and_refused_for_an_unknown_one() -> None:
    nlp = build_nlp(two_arm_scene(), PLAN)
    record = GraphRecord.from_nlp(nlp, meta={"builder": nlp.meta["builder"]})  # as fnlp generate writes it
    assert augmenter([record]) is augment_record
    foreign = dataclasses.replace(record, meta={"builder": {"name": "no-such-builder"}})
    with pytest.raises(
        ModelMismatchError, match="no training augmentation is registered for builder 'no-such-builder'"
    ):
        augmenter([foreign])


def test_training_with_augmentation_runs_and_records_it() -> None:
    scene = two_arm_scene()
    records = [GraphRecord.from_nlp(build_nlp(scene, PLAN), conflicts=[])] * 4
    seen: list[GraphRecord] = []

    def augment_record_counted(record: GraphRecord, rng: np.random.Generator) -> GraphRecord:
        seen.append(record)
        return augment_record(record, rng)

    result = train(records, "gnn", epochs=2, seed=0, batch_size=2, augment=augment_record_counted)
    assert result.metrics["augment"].endswith("augment_record_counted") and len(result.history) == 2
    assert len(seen) == 2 * result.metrics["train_records"]  # every training record, every epoch; validation never
