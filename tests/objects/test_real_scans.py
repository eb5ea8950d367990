"""The real-scan family: scans of each category made novel by scaling, the source left out or recorded.

Most tests run on a YCB-layout folder written here from the built-in parametric models under YCB
names (objects these code paths have never seen, as a user's folder would hold); those marked ``ycb``
run on the 58 real scans of ../shared/ycb.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from object_checks import assert_canonical, write_ycb_item

from beltgrasp.errors import InputDataError
from beltgrasp.objects.builtin import build_builtin
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.real_scans import (
    _CACHE,
    RealScanConfig,
    extent_difference,
    real_clutter,
    scaled_model,
)
from beltgrasp.objects.scenarios import (
    CLUTTER_SETS,
    CLUTTERS,
    PATTERNS,
    load_scenario,
    parse_scenario_id,
    real_clutter_set,
    scenario_ids,
)
from beltgrasp.objects.ycb import YcbDatabase
from textured_scans import write_textured_cup

MIN_DIFFERENCE = RealScanConfig().min_difference

# Two cans, two boxes, one cup (the textured test scan), one fruit: the cup is its category's only model.
ITEMS = ("002_master_chef_can", "005_tomato_soup_can", "003_cracker_box", "009_gelatin_box", "013_apple")


@pytest.fixture
def folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> YcbDatabase:
    """A YCB-layout folder of scans these tests have never seen, with a fresh cache."""
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    root = tmp_path / "scans"
    for item in ITEMS:
        write_ycb_item(root, item, build_builtin(item))
    write_textured_cup(root / "025_mug" / "google_16k", stem="textured")
    _CACHE.clear()
    return YcbDatabase(root)


def _check_clutter(database: ObjectDatabase, categories: tuple[str, ...], seed: int, identical: bool) -> None:
    clutter = real_clutter(categories, database, seed, identical=identical)
    assert [m.category for m in clutter.models] == list(categories)
    references = {m.model_id: m.extents_m for m in database}
    for model, source, factors in zip(clutter.models, clutter.source_ids, clutter.factors, strict=True):
        assert database.category_of(source) == model.category
        assert_canonical(model)
        # Made novel by scaling its source per axis: the extents are the source's times the factors.
        np.testing.assert_allclose(model.extents_m, database.get(source).extents_m * factors, rtol=1e-9)
        assert np.all((np.array(factors) >= 0.75) & (np.array(factors) <= 1.3))
        # It differs from every database model (its source included) by >= 10 % in some extent.
        for ref_id, ref in references.items():
            assert extent_difference(model.extents_m, ref) >= MIN_DIFFERENCE, (model.model_id, ref_id)
        assert model.model_id not in references
        # The scan's hulls and texture come along, scaled.
        assert len(model.collision_hulls) == len(database.get(source).collision_hulls)
        assert model.source == database.get(source).source
        np.testing.assert_allclose(model.source_scale, factors, rtol=1e-12)
    # Sources are left out where their category keeps another model, and recorded where they stay.
    for source in set(clutter.source_ids):
        others = [m for m in database.with_category(database.category_of(source)) if m != source]
        assert (source in clutter.excluded_ids) == bool(others)
        assert (source in clutter.kept_ids) == (not others)
    assert not set(clutter.excluded_ids) & set(clutter.kept_ids)


def test_each_object_is_a_scaled_scan_of_its_category_unlike_every_model(folder: YcbDatabase) -> None:
    _check_clutter(folder, ("can", "box", "cup", "fruit"), seed=7, identical=False)
    _check_clutter(folder, ("box",) * 3, seed=8, identical=True)


def test_the_only_model_of_a_category_stays_and_is_recorded(folder: YcbDatabase) -> None:
    clutter = real_clutter(("cup", "can"), folder, seed=3)
    assert clutter.source_ids[0] == "025_mug"
    assert clutter.kept_ids == ("025_mug",)
    assert clutter.excluded_ids == (clutter.source_ids[1],)


def test_the_same_seed_and_folder_give_the_same_objects(folder: YcbDatabase, tmp_path: Path) -> None:
    first = real_clutter(("can", "box", "cup"), folder, seed=11)
    _CACHE.clear()
    again = real_clutter(("can", "box", "cup"), YcbDatabase(folder.root), seed=11)
    assert [m.model_id for m in first.models] == [m.model_id for m in again.models]
    assert first.factors == again.factors and first.source_ids == again.source_ids
    for a, b in zip(first.models, again.models, strict=True):
        np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    other = real_clutter(("can", "box", "cup"), folder, seed=12)
    assert other.factors != first.factors


def test_a_category_the_folder_lacks_is_a_clear_error(folder: YcbDatabase) -> None:
    with pytest.raises(InputDataError, match="no scan of category 'bottle'"):
        real_clutter(("can", "bottle"), folder, seed=1)


def test_scaling_keeps_the_scan_canonical_and_its_mass_per_volume(folder: YcbDatabase) -> None:
    mug = folder.get("025_mug")
    scaled = scaled_model(mug, [1.2, 0.8, 1.1], "big_mug")
    assert_canonical(scaled)
    assert scaled.mass_kg == pytest.approx(mug.mass_kg * 1.2 * 0.8 * 1.1)
    assert scaled.mesh.volume == pytest.approx(mug.mesh.volume * 1.2 * 0.8 * 1.1, rel=1e-9)
    assert scaled.texture_path == mug.texture_path is not None
    with pytest.raises(ValueError, match="finite and > 0"):
        scaled_model(mug, [1.0, 0.0, 1.0], "flat")


def test_real_ids_parse_and_list(folder: YcbDatabase) -> None:
    ids = scenario_ids("real")
    assert len(ids) == 150 and ids[0] == "real-P1-C1-A1" and ids[-1] == "real-P3-C5-A10"
    assert parse_scenario_id("real-P2-C3-A7") == ("P2", "C3", "A7")
    with pytest.raises(InputDataError, match="real-"):
        parse_scenario_id("real-P4-C1-A1")


def test_real_scenario_arranged_from_the_folder_records_its_sources(folder: YcbDatabase) -> None:
    s = load_scenario("real-P1-C2-A1", database=folder)  # three boxes: one scaled scan, three times
    assert [o.model.category for o in s.objects] == ["box"] * 3
    assert len({o.model.model_id for o in s.objects}) == 1
    assert s.source == "real" and len(set(s.source_model_ids)) == 1
    assert s.excluded_model_ids == (s.source_model_ids[0],) and s.kept_model_ids == ()
    data = s.to_json()
    assert data["excluded_model_ids"] == list(s.excluded_model_ids)
    assert data["objects"][0]["source_model"] == s.source_model_ids[0]


def test_real_scenarios_need_a_folder_of_scans(monkeypatch: pytest.MonkeyPatch) -> None:
    from beltgrasp.objects import open_database, ycb

    with pytest.raises(InputDataError, match="has no scans: pass --database DIR"):
        load_scenario("real-P1-C1-A1", database=open_database("builtin"))
    monkeypatch.setattr(ycb, "find_ycb_root", lambda: None)
    with pytest.raises(InputDataError, match="needs a YCB folder"):
        load_scenario("real-P1-C1-A1")


# --- the real scans of ../shared/ycb ----------------------------------------------------------------


@pytest.fixture(scope="module")
def ycb(ycb_root: Path) -> YcbDatabase:
    return YcbDatabase(ycb_root)


@pytest.mark.ycb
def test_every_real_clutter_set_from_the_ycb_scans(ycb: YcbDatabase) -> None:
    for i, pattern in enumerate(PATTERNS):
        for j, clutter in enumerate(CLUTTERS):
            categories = CLUTTER_SETS[pattern][clutter]
            _check_clutter(ycb, categories, seed=10 * i + j, identical=pattern == "P1")
            real = real_clutter_set(pattern, clutter, ycb)
            assert [m.category for m in real.models] == list(categories)
    # The mug is the only cup of the set: it stays in the database, and the scenario says so.
    cups = real_clutter_set("P1", "C4", ycb)
    assert cups.source_ids == ("025_mug",) * 3 and cups.kept_ids == ("025_mug",) and not cups.excluded_ids


@pytest.mark.ycb
def test_real_clutter_sets_are_deterministic(ycb: YcbDatabase, ycb_root: Path) -> None:
    first = real_clutter_set("P3", "C2", ycb)
    _CACHE.clear()
    again = real_clutter_set("P3", "C2", YcbDatabase(ycb_root))
    assert first.source_ids == again.source_ids and first.factors == again.factors
    assert [m.model_id for m in first.models] == [m.model_id for m in again.models]
