"""The command line: a clear error, not a traceback, for an output path taken by a file."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest

from beltgrasp.cli import main


def test_out_pointing_at_a_file_is_a_clear_error(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    taken = tmp_path / "taken"
    taken.write_text("a file, not a folder")
    with caplog.at_level(logging.ERROR):
        rc = main(["speed", "--speed-cm-s", "11", "--trials", "1", "--out", str(taken)])
    assert rc == 2
    assert f"{taken} exists and is not a folder" in caplog.text
    assert taken.read_text() == "a file, not a folder"  # nothing lost
