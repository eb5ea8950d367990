"""The database interface: opening by spec, lookups, errors with near matches, exclusion views."""

from __future__ import annotations

from pathlib import Path

import pytest
from object_checks import write_ycb_item

from beltgrasp.errors import InputDataError
from beltgrasp.objects import open_database
from beltgrasp.objects.builtin import BuiltinDatabase, build_builtin
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.ycb import YcbDatabase


def test_open_builtin() -> None:
    db = open_database("builtin")
    assert isinstance(db, BuiltinDatabase)
    assert db.name == "YCB dataset"
    assert len(db) >= 20
    assert list(db.ids()) == sorted(db.ids())
    assert [m.model_id for m in db] == list(db.ids())
    assert "005_tomato_soup_can" in db and "nothing" not in db and 5 not in db


def test_get_caches_the_model() -> None:
    db = open_database("builtin")
    assert db.get("025_mug") is db.get("025_mug")


def test_unknown_id_names_it_and_lists_near_matches() -> None:
    db = open_database("builtin")
    with pytest.raises(InputDataError, match="tomato_can") as info:
        db.get("tomato_can")
    assert "005_tomato_soup_can" in str(info.value)
    with pytest.raises(InputDataError, match="025_mug"):
        db.get("mug")


def test_without_leaves_models_out() -> None:
    db = open_database("builtin")
    rest = db.without(["025_mug", "024_bowl"])
    assert len(rest) == len(db) - 2
    assert "025_mug" not in rest and "025_mug" in db
    assert rest.name == db.name
    with pytest.raises(InputDataError, match="025_mug"):
        rest.get("025_mug")
    with pytest.raises(InputDataError):
        rest.category_of("025_mug")
    assert rest.get("005_tomato_soup_can") is db.get("005_tomato_soup_can")
    assert "cup" not in {m.category for m in rest}
    fewer = rest.without(["005_tomato_soup_can"])
    assert len(fewer) == len(db) - 3
    assert isinstance(fewer, ObjectDatabase)


def test_without_an_unknown_id_raises() -> None:
    with pytest.raises(InputDataError, match="999_nothing"):
        open_database("builtin").without(["999_nothing"])


def test_open_a_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    write_ycb_item(tmp_path / "ycb", "005_tomato_soup_can", build_builtin("005_tomato_soup_can"))
    db = open_database(tmp_path / "ycb")
    assert isinstance(db, YcbDatabase)
    assert db.ids() == ("005_tomato_soup_can",)
    assert db.get("005_tomato_soup_can").category == "can"
    assert open_database(str(tmp_path / "ycb")).ids() == db.ids()


def test_open_a_missing_folder_raises(tmp_path: Path) -> None:
    with pytest.raises(InputDataError, match="no_such_folder"):
        open_database(tmp_path / "no_such_folder")


@pytest.mark.ycb
def test_open_the_shared_ycb_folder(ycb_root: Path) -> None:
    db = open_database(ycb_root)
    assert len(db) == 58
    assert db.name == "YCB dataset"
    assert open_database("ycb").ids() == db.ids()
    assert db.with_category("can") == (
        "002_master_chef_can",
        "005_tomato_soup_can",
        "007_tuna_fish_can",
        "010_potted_meat_can",
    )
