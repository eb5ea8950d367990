"""Novel objects: deterministic per seed, unlike every database model of their category."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from object_checks import assert_canonical

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.objects.builtin import BuiltinDatabase
from beltgrasp.objects.novel import NOVEL_CATEGORIES, NovelConfig, generate_novel, is_distinct, leave_one_out
from beltgrasp.objects.ycb import YcbDatabase

SEEDS = range(4)


@pytest.fixture(scope="module")
def db() -> BuiltinDatabase:
    return BuiltinDatabase()


def test_same_seed_same_object(db: BuiltinDatabase) -> None:
    for category in NOVEL_CATEGORIES:
        a = generate_novel(category, np.random.default_rng(7), db)
        b = generate_novel(category, np.random.default_rng(7), db)
        assert a.model_id == b.model_id
        assert a.mesh_hash == b.mesh_hash
        assert a.rgba == b.rgba and a.mass_kg == b.mass_kg
        c = generate_novel(category, np.random.default_rng(8), db)
        assert c.model_id != a.model_id


@pytest.mark.parametrize("category", NOVEL_CATEGORIES)
def test_novel_objects_differ_from_the_database(db: BuiltinDatabase, category: str) -> None:
    references = [db.get(i) for i in db.with_category(category)]
    for seed in SEEDS:
        model = generate_novel(category, np.random.default_rng(seed), db)
        assert model.category == category
        assert model.model_id.startswith(f"novel_{category}_")
        assert model.model_id not in db
        assert model.source == "generated"
        assert model.mesh.is_watertight
        assert_canonical(model)
        assert 1 <= len(model.collision_hulls) <= 16
        assert model.mass_kg > 0.0
        for ref in references:
            assert is_distinct(model.extents_m, ref.extents_m, 0.05), (model.model_id, ref.model_id)


def test_cans_scale_within_the_configured_range(db: BuiltinDatabase) -> None:
    cans = [np.sort(db.get(i).extents_m) for i in db.with_category("can")]
    lo = 0.7 * np.min(cans) - 1e-9
    hi = 1.3 * np.max(cans) + 1e-9
    for seed in range(10):
        ext = generate_novel("can", np.random.default_rng(seed), db).extents_m
        assert np.all((ext >= lo) & (ext <= hi))
        assert abs(ext[0] - ext[1]) < 1e-3  # round section stays round


def test_category_missing_from_the_database_uses_a_default(db: BuiltinDatabase) -> None:
    no_cups = db.without(db.with_category("cup"))
    model = generate_novel("cup", np.random.default_rng(0), no_cups)
    assert model.category == "cup"


def test_unknown_category_raises(db: BuiltinDatabase) -> None:
    with pytest.raises(ConfigError, match="spaceship"):
        generate_novel("spaceship", np.random.default_rng(0), db)


def test_impossible_constraints_raise(db: BuiltinDatabase) -> None:
    with pytest.raises(InputDataError, match="no novel 'ball'"):
        generate_novel("ball", np.random.default_rng(0), db, NovelConfig(scale_min=1.0, scale_max=1.0))


def test_leave_one_out_builtin(db: BuiltinDatabase) -> None:
    novel, rest = leave_one_out(db, "006_mustard_bottle")
    assert novel.model_id == "006_mustard_bottle" and novel.category == "bottle"
    assert novel.model_id not in rest
    assert len(rest) == len(db) - 1


@pytest.mark.ycb
def test_leave_one_out_ycb(ycb_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    ycb = YcbDatabase(ycb_root)
    novel, rest = leave_one_out(ycb, "005_tomato_soup_can")
    assert novel.category == "can"
    assert len(rest) == 57 and "005_tomato_soup_can" not in rest
    # A generated can is unlike all four YCB cans.
    can = generate_novel("can", np.random.default_rng(0), ycb)
    for ref in ycb.with_category("can"):
        assert is_distinct(can.extents_m, ycb.get(ref).extents_m, 0.05)
