"""Matching every object of a frame; bad input reported per object; grasp transfer."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.transfer import transfer_grasps
from beltgrasp.matching.matcher import MatchConfig, MatchResult, fallback_rank, match_objects, with_reference
from beltgrasp.matching.prescreen_interface import NoPreScreener
from beltgrasp.matching.registration_types import Registration
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.segmentation import Detection


@pytest.fixture(scope="module")
def db():  # type: ignore[no-untyped-def]
    return open_database("builtin")


class _Fixed:
    def __init__(self, ids: list[str]) -> None:
        self.ids = ids

    def candidates(self, category, k, cloud=None):  # type: ignore[no-untyped-def]
        return self.ids[:k]


def test_bad_objects_reported_others_matched(db, render_frame) -> None:  # type: ignore[no-untyped-def]
    box = db.get("004_sugar_box")
    T_box = make_transform(rot_z(0.4), [-1.2, 0.5, 0.0])
    frame = render_frame([(box.mesh, T_box)], np.random.default_rng(0))
    good = Detection.from_mask(frame.instance_ids == 0, "box", 0.9, 0)
    tiny_mask = np.zeros_like(good.mask)
    tiny_mask[10:13, 10:13] = True
    tiny = Detection.from_mask(tiny_mask, "can", 0.5)
    results = match_objects(
        frame,
        [tiny, good],
        db,
        _Fixed(["004_sugar_box", "003_cracker_box", "009_gelatin_box"]),
        MatchConfig(k=3),
        belt_z_m=0.0,
    )
    assert len(results) == 2
    assert results[0].reference is None and "points" in (results[0].error or "")
    r = results[1]
    assert r.ok and r.error is None
    assert r.reference == "004_sugar_box"
    assert r.candidates == ("004_sugar_box", "003_cracker_box", "009_gelatin_box")
    assert r.T_world_model is not None
    assert np.linalg.norm(r.T_world_model[:3, 3] - T_box[:3, 3]) < 0.01
    assert r.score > r.registrations[1].score
    assert {"cloud", "features", "prescreen", "registration", "ransac", "icp", "score", "total"} <= set(
        r.seconds
    )
    rec = r.to_json()
    assert {"category", "S_c", "candidates", "reference", "S_f", "score", "seconds"} <= set(rec)


def test_failed_registration_reported(db, render_frame) -> None:  # type: ignore[no-untyped-def]
    box = db.get("004_sugar_box")
    frame = render_frame([(box.mesh, make_transform(translation=[-1.2, 0.5, 0.0]))], np.random.default_rng(0))
    det = Detection.from_mask(frame.instance_ids == 0, "box", 0.9, 0)
    results = match_objects(
        frame, [det], db, _Fixed(["062_dice"]), MatchConfig(k=1, min_score=0.95), belt_z_m=0.0
    )
    assert results[0].reference is None
    assert "registration failed" in (results[0].error or "")
    none = match_objects(frame, [det], db, _Fixed([]), MatchConfig(k=1), belt_z_m=0.0)
    assert "proposed no model" in (none[0].error or "")


def test_empty_frame(db, render_frame) -> None:  # type: ignore[no-untyped-def]
    frame = render_frame([])
    assert match_objects(frame, [], db, NoPreScreener(db), belt_z_m=0.0) == []
    # A detection over pure depth holes is reported, not raised.
    blank = Detection.from_mask(np.ones(frame.depth_m.shape, dtype=bool), "box", 0.9)
    holes = type(frame)(frame.rgb, np.zeros_like(frame.depth_m), frame.T_world_camera, frame.intrinsics, 0.0)
    (r,) = match_objects(holes, [blank], db, NoPreScreener(db), belt_z_m=0.0)
    assert r.reference is None and r.error


def test_transfer_grasps() -> None:
    T_obj_grasp = np.stack([make_transform(rot_z(0.1 * i), [0.01 * i, 0.0, 0.05]) for i in range(3)])
    contacts = np.stack([[[0.0, 0.02, 0.05], [0.0, -0.02, 0.05]]] * 3)
    normals = np.stack([[[0.0, 1.0, 0.0], [0.0, -1.0, 0.0]]] * 3)
    g = GraspSet(T_obj_grasp, np.full(3, 0.04), contacts, normals, np.array([0.9, 0.8, 0.7]))
    T_world_model = make_transform(rot_z(np.pi / 2), [1.0, 2.0, 0.0])
    w = transfer_grasps(g, T_world_model)
    assert w.frame == "world"
    assert np.allclose(w.T_frame_grasp[1], T_world_model @ T_obj_grasp[1], atol=1e-12)
    assert np.allclose(w.contacts[0, 0], [1.0 - 0.02, 2.0, 0.05])
    assert np.allclose(w.normals[0, 0], [-1.0, 0.0, 0.0])
    s = transfer_grasps(g, np.eye(4), scale=2.0)
    assert np.allclose(s.width_m, 0.08) and np.allclose(s.contacts, 2.0 * contacts)


def test_larger_object_matched_to_a_smaller_model_scaled(db, render_frame) -> None:  # type: ignore[no-untyped-def]
    """A soup can 1.35 times its size is matched to the soup can at about that scale, beating a
    taller model at its own size; its transferred grasps open wider and stay inside the stroke."""
    from beltgrasp.grasping.cache import load_or_plan
    from beltgrasp.grasping.transfer import transfer_match_grasps
    from beltgrasp.robot.gripper import ROBOTIQ_2F140

    can = db.get("005_tomato_soup_can")
    big = can.mesh.copy()
    big.apply_scale(1.35)
    T_true = make_transform(translation=[-1.2, 0.5, 0.0])
    frame = render_frame([(big, T_true)], np.random.default_rng(3))
    det = Detection.from_mask(frame.instance_ids == 0, "can", 0.9, 0)
    candidates = _Fixed(["005_tomato_soup_can", "006_mustard_bottle"])
    (r,) = match_objects(frame, [det], db, candidates, MatchConfig(k=2), belt_z_m=0.0)
    assert r.reference == "005_tomato_soup_can"
    assert r.scale == pytest.approx(1.35, rel=0.08)
    assert r.score > 0.85
    assert r.to_json()["scale"] == pytest.approx(r.scale, abs=1e-4)
    (plain,) = match_objects(frame, [det], db, candidates, MatchConfig(k=2, rescale=False), belt_z_m=0.0)
    assert plain.score < r.score - 0.1
    grasps = load_or_plan(can, ROBOTIQ_2F140).grasps
    world = transfer_match_grasps(grasps, r, ROBOTIQ_2F140.stroke_m, 0.006)
    scaled_widths = grasps.width_m * r.scale
    fits = scaled_widths + 0.006 <= ROBOTIQ_2F140.stroke_m
    assert 0 < len(world) == int(fits.sum()) < len(grasps)  # the grasps across the can's height go
    assert np.allclose(world.width_m, scaled_widths[fits])


def _registered(model_id: str, score: float, scale: float = 1.0) -> Registration:
    return Registration(model_id, np.eye(4), score, 0.002, score, score, score, 0.0, "upright0", {}, scale)


def _match(registrations: list[Registration], db: ObjectDatabase) -> MatchResult:
    best = registrations[0]
    return MatchResult(
        category="can",
        confidence=0.9,
        instance_index=0,
        candidates=tuple(r.model_id for r in registrations),
        reference=best.model_id,
        T_world_model=best.T_world_model,
        fitness=best.fitness,
        score=best.score,
        inlier_rmse_m=best.inlier_rmse_m,
        near_tie=False,
        runner_up=registrations[1].model_id,
        registrations=tuple(registrations),
        n_points=500,
        seconds={},
        reference_category=db.category_of(best.model_id),
    )


def test_the_fallback_reference_is_the_next_within_the_margin(db) -> None:  # type: ignore[no-untyped-def]
    regs = [
        _registered("061_foam_brick", 0.84, 1.27),
        _registered("016_pear", 0.80, 1.19),
        _registered("005_tomato_soup_can", 0.78),
        _registered("025_mug", 0.40),
    ]
    match = _match(regs, db)
    config = MatchConfig(fallback_references=2, fallback_margin=0.1)
    assert fallback_rank(match, config) == 1
    second = with_reference(match, 1, db)
    assert second.reference == "016_pear" and second.scale == 1.19 and second.score == 0.80
    assert second.reference_category == "fruit" and second.category_fallback  # a can's reference
    assert second.reference_rank == 1 and second.fallback_from == ("061_foam_brick",)
    assert fallback_rank(second, config) == 2
    third = with_reference(second, 2, db)
    assert third.category_relation == "same" and not third.category_fallback and third.category_note is None
    assert third.fallback_from == ("061_foam_brick", "016_pear")
    assert fallback_rank(third, config) is None  # the mug ranks 0.44 below the best; two were allowed
    assert fallback_rank(match, MatchConfig(fallback_references=0)) is None
    # The ranking counts the rescaling penalty: the brick at x1.27 ranks at 0.816, the pear at x1.19 at
    # 0.783, 0.034 lower, where their scores differ by 0.04.
    assert fallback_rank(match, MatchConfig(fallback_margin=0.035)) == 1
    assert fallback_rank(match, MatchConfig(fallback_margin=0.03)) is None
    back = with_reference(third, 0, db)
    assert back.reference == "061_foam_brick" and back.reference_rank == 0 and back.fallback_from == ()
    assert back.to_json()["reference_rank"] == 0
