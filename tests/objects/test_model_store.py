"""The on-disk cache of loaded model geometry: a YCB item read once, then loaded as it was."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
from object_checks import write_ycb_item

from beltgrasp.objects.builtin import build_builtin
from beltgrasp.objects.model_store import store_path
from beltgrasp.objects.ycb import YcbDatabase, read_ycb_item


@pytest.fixture
def item(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    return write_ycb_item(tmp_path / "ycb", "025_mug", build_builtin("025_mug"))


def _stored(tmp_path: Path) -> list[Path]:
    return sorted((tmp_path / "cache" / "models").glob("*.npz"))


def test_an_item_read_once_loads_from_the_cache_as_it_was(item: Path, tmp_path: Path) -> None:
    parsed, source = read_ycb_item(item)
    assert source == "computed" and len(_stored(tmp_path)) == 1
    loaded, source = read_ycb_item(item)
    assert source == "disk"
    assert loaded.mesh_hash == parsed.mesh_hash  # every derived cache (grasps, features) still applies
    np.testing.assert_array_equal(loaded.mesh.vertices, parsed.mesh.vertices)
    np.testing.assert_array_equal(loaded.mesh.faces, parsed.mesh.faces)
    assert loaded.mesh.is_watertight and loaded.mesh.volume == pytest.approx(parsed.mesh.volume, rel=1e-12)
    assert len(loaded.collision_hulls) == len(parsed.collision_hulls) == 8
    for a, b in zip(loaded.collision_hulls, parsed.collision_hulls, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(loaded.T_source_canonical, parsed.T_source_canonical)
    assert loaded.rgba == parsed.rgba and loaded.mass_kg == parsed.mass_kg
    for name in ("category", "symmetry", "source", "texture_path"):
        assert getattr(loaded, name) == getattr(parsed, name), name


def test_an_edited_scan_is_read_afresh(item: Path, tmp_path: Path) -> None:
    read_ycb_item(item)
    obj = item / "google_16k" / "textured.obj"
    obj.write_text(obj.read_text() + "\n# edited\n")
    _, source = read_ycb_item(item)
    assert source == "computed" and len(_stored(tmp_path)) == 2


def test_other_hull_settings_are_another_entry(item: Path) -> None:
    read_ycb_item(item)
    model, source = read_ycb_item(item, max_hulls=3)
    assert source == "computed" and len(model.collision_hulls) == 3


def test_an_unreadable_entry_is_ignored_with_a_warning(
    item: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    first, _ = read_ycb_item(item)
    (entry,) = _stored(tmp_path)
    entry.write_bytes(b"not an npz")
    with caplog.at_level(logging.WARNING):
        again, source = read_ycb_item(item)
    assert source == "computed" and again.mesh_hash == first.mesh_hash
    assert "unreadable model cache file" in caplog.text
    assert store_path(entry.stem).stat().st_size > 1000  # written anew


def test_the_database_says_where_each_model_came_from(item: Path) -> None:
    db = YcbDatabase(item.parent)
    assert not db.is_loaded("025_mug")
    db.get("025_mug")
    assert db.is_loaded("025_mug") and db.load_source("025_mug") == "computed"
    again = YcbDatabase(item.parent)
    again.get("025_mug")
    assert again.load_source("025_mug") == "disk"
    assert again.without(["025_mug"]).is_loaded("025_mug")  # a view shares its base's models


def test_no_cache_reads_the_files_every_time(item: Path, tmp_path: Path) -> None:
    read_ycb_item(item, use_cache=False)
    _, source = read_ycb_item(item, use_cache=False)
    assert source == "computed" and not _stored(tmp_path)
