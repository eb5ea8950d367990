"""``beltgrasp database prepare``: a bad --database is one clear line and exit status 2."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from beltgrasp.cli import main


def _item(root: Path, name: str, obj_text: str | None = None) -> Path:
    """A YCB-layout item folder; with ``obj_text`` its textured.obj holds that text."""
    folder = root / name / "google_16k"
    folder.mkdir(parents=True)
    if obj_text is not None:
        (folder / "textured.obj").write_text(obj_text)
    return root / name


def _prepare(database: Path | str, caplog: pytest.LogCaptureFixture, *extra: str) -> int:
    with caplog.at_level(logging.ERROR):
        return main(["database", "prepare", "--database", str(database), *extra])


def test_a_missing_folder(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    assert _prepare(tmp_path / "nowhere", caplog) == 2
    assert "neither 'builtin' nor an existing folder" in caplog.text and "nowhere" in caplog.text


def test_a_file(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    (tmp_path / "db.txt").write_text("not a folder")
    assert _prepare(tmp_path / "db.txt", caplog) == 2
    assert "is a file" in caplog.text


def test_an_empty_folder(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    (tmp_path / "empty").mkdir()
    assert _prepare(tmp_path / "empty", caplog) == 2
    assert "holds no object" in caplog.text and "<root>/<name>/google_16k/textured.obj" in caplog.text


def test_one_object_s_folder_names_its_parent(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    item = _item(tmp_path / "ycb", "025_mug", "v 0 0 0\n")
    assert _prepare(item, caplog) == 2
    assert f"looks like one object's folder: pass its parent, {tmp_path / 'ycb'}" in caplog.text


def test_the_database_one_level_down(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    _item(tmp_path / "data" / "ycb", "025_mug", "v 0 0 0\n")
    assert _prepare(tmp_path / "data", caplog) == 2
    assert f"Objects were found one level down, in {tmp_path / 'data' / 'ycb'}" in caplog.text


def test_an_unknown_model(caplog: pytest.LogCaptureFixture) -> None:
    assert _prepare("builtin", caplog, "--model", "025_mugg") == 2
    assert "'025_mugg' is not in the database" in caplog.text and "025_mug" in caplog.text


def test_broken_items_are_named_and_the_exit_status_is_1(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("BELTGRASP_CACHE_DIR", str(tmp_path / "cache"))
    _item(tmp_path / "ycb", "090_missing_mesh")
    _item(tmp_path / "ycb", "091_garbage_mesh", "this is not\x00 an OBJ file\n")
    assert main(["database", "prepare", "--database", str(tmp_path / "ycb")]) == 1
    out = capsys.readouterr().out
    assert "090_missing_mesh" in out and "091_garbage_mesh" in out and out.count("FAILED") == 2
    assert "could not prepare 090_missing_mesh, 091_garbage_mesh" in out
