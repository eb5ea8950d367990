"""The category restriction of the pre-screen: its pools, the fallback (logged and recorded), an
"unknown" object ranked by shape alone, and the YCB table covering every scan."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.matching.matcher import MatchConfig, match_objects
from beltgrasp.matching.prescreen_categories import (
    category_distance,
    category_pool,
    category_relation,
)
from beltgrasp.matching.prescreen_offline import OfflineConfig, OfflinePreScreener
from beltgrasp.objects import open_database
from beltgrasp.objects.categories import RELATED_CATEGORIES, UNKNOWN_CATEGORY
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.clouds import ObjectCloud, object_cloud
from beltgrasp.perception.segmentation import Detection

pytestmark = pytest.mark.usefixtures("one_open3d_thread")

BOX_LIKE = {"box", "block", "sponge"}
ROUND = {"fruit", "ball"}


@pytest.fixture(scope="module")
def database() -> ObjectDatabase:
    return open_database("builtin")


def _seen(database: ObjectDatabase, model_id: str, label: str, render_frame) -> tuple[RGBDFrame, ObjectCloud]:  # type: ignore[no-untyped-def]
    """A frame of one database model on the belt, and its cloud labelled ``label``."""
    mesh = database.get(model_id).mesh
    frame = render_frame([(mesh, make_transform(rot_z(0.3), [-1.2, 0.5, 0.0]))], np.random.default_rng(0))
    return frame, object_cloud(frame, Detection.from_mask(frame.instance_ids == 0, label, 0.9, 0))


def test_relations_and_pools(database: ObjectDatabase) -> None:
    assert category_relation("box", "box") == "same"
    assert category_relation("cube", "box") == "related"  # a synonym of "block"
    assert category_relation("box", "fruit") == "other"
    assert category_relation("unknown", "box") == "unknown"
    assert category_relation("box", "object") == "unknown"
    assert category_distance("box", "unknown") == 1.0
    pool = category_pool(database, "boxes")
    assert pool.category == "box" and not pool.fallback
    assert {database.category_of(i) for i in pool.ids} == BOX_LIKE
    assert (
        pool.in_category == len(pool.ids) == sum(database.category_of(i) in BOX_LIKE for i in database.ids())
    )
    everything = category_pool(database, "unknown")
    assert everything.ids == database.ids() and not everything.fallback


def test_box_labelled_round_object_gets_only_box_like_candidates(
    database: ObjectDatabase, render_frame, isolated_cache
) -> None:  # type: ignore[no-untyped-def]
    """The bug of issue 15: an orange-shaped object labelled "box" was matched to fruit. The old,
    penalty-only ranking still proposes round models; the restriction proposes box-like ones only,
    ranked as the old ranking ranks them among themselves."""
    _, cloud = _seen(database, "017_orange", "box", render_frame)
    old = OfflinePreScreener(database, OfflineConfig(restrict_to_category=False), belt_z_m=0.0)
    new = OfflinePreScreener(database, OfflineConfig(restrict_to_category=True), belt_z_m=0.0)
    assert database.category_of(old.candidates("box", 5, cloud)[0]) in ROUND  # the test can fail
    ids = new.candidates("box", 5, cloud)
    assert len(ids) == 5
    assert {database.category_of(i) for i in ids} <= BOX_LIKE
    old_scores, new_scores = old.scores("box", cloud), new.scores("box", cloud)
    assert set(new_scores) == set(category_pool(database, "box").ids)
    for i, cost in new_scores.items():
        assert cost == pytest.approx(old_scores[i], abs=1e-12)
    in_pool = sorted(new_scores, key=lambda i: (old_scores[i], i))
    assert ids == in_pool[:5]
    # Without a cloud: the same category first, then the related ones.
    by_category = new.candidates("box", 10)
    kinds = [database.category_of(i) for i in by_category]
    assert kinds[: kinds.count("box")] == ["box"] * kinds.count("box")
    assert set(kinds) <= BOX_LIKE


def test_unknown_ranks_by_shape_alone(database: ObjectDatabase, render_frame, isolated_cache) -> None:  # type: ignore[no-untyped-def]
    """'unknown' (a segmenter that cannot name the object): every model, no category term at any
    category weight; the ranking is the shape ranking."""
    _, cloud = _seen(database, "017_orange", "unknown", render_frame)
    shape_only = OfflinePreScreener(
        database, OfflineConfig(restrict_to_category=False, category_weight=0.0), belt_z_m=0.0
    ).scores("box", cloud)
    for weight in (0.3, 10.0):
        pre = OfflinePreScreener(database, OfflineConfig(category_weight=weight), belt_z_m=0.0)
        scores = pre.scores(UNKNOWN_CATEGORY, cloud)
        assert set(scores) == set(database.ids())
        for i, cost in scores.items():
            assert cost == pytest.approx(shape_only[i], abs=1e-12), i
        ids = pre.candidates("unknown", 5, cloud)
        assert ids == sorted(shape_only, key=lambda i: (shape_only[i], i))[:5]
    # Shape alone still finds round models for a round object.
    assert database.category_of(ids[0]) in ROUND


def test_fallback_to_another_category_is_logged_and_recorded(
    database: ObjectDatabase, render_frame, isolated_cache, caplog: pytest.LogCaptureFixture
) -> None:  # type: ignore[no-untyped-def]
    """With no box-like model in the database, a "box" is matched by shape to another category, and
    the match says so; with them, it is matched to one of them and says nothing."""
    box_like = [i for i in database.ids() if database.category_of(i) in BOX_LIKE]
    no_boxes = database.without(box_like)
    frame, cloud = _seen(database, "009_gelatin_box", "box", render_frame)
    pool = category_pool(no_boxes, "box")
    assert pool.fallback and pool.ids == no_boxes.ids() and pool.in_category == 0
    pre = OfflinePreScreener(no_boxes, OfflineConfig(restrict_to_category=True), belt_z_m=0.0)
    shape_only = OfflinePreScreener(
        no_boxes, OfflineConfig(restrict_to_category=False, category_weight=0.0), belt_z_m=0.0
    ).scores("box", cloud)
    assert pre.screen("box", 3, cloud).fallback
    assert pre.candidates("box", 3, cloud) == sorted(shape_only, key=lambda i: (shape_only[i], i))[:3]

    config = MatchConfig(k=3)
    with caplog.at_level(logging.WARNING, logger="beltgrasp.matching.matcher"):
        (r,) = match_objects(frame, [cloud], no_boxes, pre, config, belt_z_m=0.0)
    assert r.ok, r.error
    assert r.category_fallback and r.category_relation == "other"
    assert r.reference_category == no_boxes.category_of(r.reference or "")
    assert "holds no model of category 'box'" in (r.category_note or "")
    rec = r.to_json()
    assert rec["category_fallback"] is True and rec["reference_category"] == r.reference_category
    warned = [m for m in caplog.records if "another category" in m.getMessage()]
    assert len(warned) == 1 and r.reference in warned[0].getMessage()

    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="beltgrasp.matching.matcher"):
        (ok,) = match_objects(
            frame,
            [cloud],
            database,
            OfflinePreScreener(database, OfflineConfig(restrict_to_category=True), belt_z_m=0.0),
            config,
            belt_z_m=0.0,
        )
    assert ok.ok and not ok.category_fallback and ok.category_note is None
    assert ok.category_relation in ("same", "related") and ok.reference_category in BOX_LIKE
    assert not [m for m in caplog.records if "another category" in m.getMessage()]


def test_fallback_note_when_the_prescreener_proposes_another_category(
    database: ObjectDatabase, render_frame
) -> None:  # type: ignore[no-untyped-def]
    """A pre-screener that proposes only other categories (an LLM's answer, the 'none' ablation):
    the match is recorded as a fallback, and the note says the database had models of the category."""

    class _Fruit:
        def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
            return ["017_orange"]

    frame, cloud = _seen(database, "009_gelatin_box", "box", render_frame)
    (r,) = match_objects(frame, [cloud], database, _Fruit(), MatchConfig(k=1, min_score=0.0), belt_z_m=0.0)
    assert r.reference == "017_orange" and r.category_fallback
    assert "proposed none of the" in (r.category_note or "")


@pytest.mark.ycb
def test_ycb_table_covers_every_scan(ycb_root: Path, caplog: pytest.LogCaptureFixture) -> None:
    """Every scan of the YCB folder has a category the table relates (no 'unknown' warning), and
    left out in turn, the rest holds a model of its or a related category, so the restriction never
    has to fall back on this set."""
    from beltgrasp.objects.ycb import YcbDatabase

    with caplog.at_level(logging.WARNING, logger="beltgrasp.objects.ycb_tables"):
        db = YcbDatabase(ycb_root)
        categories = {i: db.category_of(i) for i in db.ids()}
    folders = sorted(p.name for p in ycb_root.iterdir() if (p / "google_16k").is_dir())
    assert folders and sorted(categories) == folders
    assert len(folders) == 58
    assert not caplog.records
    for model_id, category in categories.items():
        assert category in RELATED_CATEGORIES, (model_id, category)
        pool = category_pool(db.without([model_id]), category)
        assert not pool.fallback and pool.in_category >= 1, model_id
    assert categories["061_foam_brick"] == categories["036_wood_block"] == "block"
    assert categories["009_gelatin_box"] == "box" and categories["017_orange"] == "fruit"
