"""The journal loses nothing: fsync'ed lines, a cut last line dropped and re-run, corrupt lines named."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sweep_fakes import QUIET, SMALL, fake_episode

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.experiments.journal import DuplicateRecordError, Journal, encode_record
from beltgrasp.experiments.metrics import episode_key, latest_records, load_records
from beltgrasp.experiments.sweep import plan_episodes, run_sweep
from beltgrasp.experiments.sweep_config import SweepConfig, default_targets

CONFIG = SweepConfig(**SMALL, workers=2)
PLAN = plan_episodes(CONFIG)


def record(index: int, **extra: Any) -> dict[str, Any]:
    """The record of episode ``PLAN[index]`` as an earlier run wrote it."""
    scenario, speed, _ = PLAN[index]
    return {
        "key": episode_key(scenario, speed, "offline", 0),
        "scenario": scenario,
        "speed_cm_s": speed,
        "seed": 0,
        "prescreen": "offline",
        "targets": default_targets(speed),
        "performed": 0,
        "successes": 0,
        "attempts": [],
        "crashed": False,
        "from_before": True,
        **extra,
    }


def line(index: int, **extra: Any) -> bytes:
    return encode_record(record(index, **extra))


def key(index: int) -> str:
    return episode_key(*PLAN[index][:2], "offline", 0)


# ---------------------------------------------------------------------------------------------- writing


def test_each_record_is_one_line_on_disk_before_append_returns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "episodes.jsonl"
    synced: list[bytes] = []
    real_fsync = os.fsync

    def spy(fd: int) -> None:
        real_fsync(fd)
        if os.path.isfile(path):
            synced.append(path.read_bytes())

    monkeypatch.setattr(os, "fsync", spy)
    multiline = {"error": "Traceback (most recent call last):\n  boom\n", "t": np.float64(0.25)}
    with Journal(path) as journal:
        journal.append(record(0, **multiline))
        journal.append(record(1, arr=np.arange(3)))
    data = path.read_bytes()
    lines = data.split(b"\n")
    assert lines[-1] == b"" and len(lines) == 3  # two lines, each ended by its newline
    first, second = (json.loads(x) for x in lines[:2])
    assert first["error"] == multiline["error"] and first["t"] == 0.25 and second["arr"] == [0, 1, 2]
    # fsync'ed after each record, with the whole record already in the file
    assert synced[-2:] == [lines[0] + b"\n", data]


def test_a_record_json_cannot_hold_is_refused_and_nothing_written(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    with Journal(path) as journal, pytest.raises(TypeError, match="set"):
        journal.append(record(0, oops={1, 2}))
    assert path.read_bytes() == b""


def test_only_one_sweep_writes_a_folder_at_a_time(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    with Journal(path), pytest.raises(ConfigError, match="another sweep"):
        Journal(path)
    with Journal(path) as again:  # released on close
        assert again.records == []


# ---------------------------------------------------------------------------------------------- duplicates


def test_a_key_already_in_the_journal_is_never_appended_again(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    path.write_bytes(line(0) + line(1, crashed=True, error="boom"))
    before = path.read_bytes()
    with Journal(path) as journal:
        assert journal.finished_keys() == {key(0), key(1)}
        for index in (0, 1):
            with pytest.raises(DuplicateRecordError, match="already holds"):
                journal.append(record(index, from_before=False))
    with Journal(path, retry_crashed=True) as journal:
        assert journal.finished_keys() == {key(0)}  # only the crash is to be run again
        with pytest.raises(DuplicateRecordError):
            journal.append(record(0, from_before=False))
        journal.append(record(1, from_before=False, crashed=True, error="boom again"))
        with pytest.raises(DuplicateRecordError):  # once per run, even when it crashed again
            journal.append(record(1, from_before=False))
    assert path.read_bytes() == before + line(1, from_before=False, crashed=True, error="boom again")


def test_a_retried_crash_wins_as_the_report_reads_it(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    path.write_bytes(line(0, crashed=True, error="boom"))
    with Journal(path, retry_crashed=True) as journal:
        journal.append(record(0, from_before=False))
    (latest,) = latest_records(load_records(path))
    assert latest["crashed"] is False and latest["from_before"] is False
    with Journal(path, retry_crashed=True) as journal:
        assert journal.latest(key(0)) == latest and journal.finished_keys() == {key(0)}


# ---------------------------------------------------------------------------------------------- resume


@pytest.mark.parametrize(
    "cut",
    ["first byte", "half", "all but the closing brace", "zeros", "garbled with its newline"],
)
def test_a_cut_short_last_line_is_dropped_with_a_warning_and_its_episode_run_again(
    tmp_path: Path, caplog: pytest.LogCaptureFixture, cut: str
) -> None:
    path = tmp_path / "episodes.jsonl"
    kept = line(0) + line(1) + line(2)
    whole = line(3).rstrip(b"\n")
    tail = {
        "first byte": whole[:1],
        "half": whole[: len(whole) // 2],
        "all but the closing brace": whole[:-1],
        "zeros": b"\0" * 64,
        "garbled with its newline": whole[:40] + b"\0\0\n",
    }[cut]
    path.write_bytes(kept + tail)

    with caplog.at_level(logging.WARNING, logger="beltgrasp.experiments.journal"):
        result = run_sweep(tmp_path, CONFIG, episode_fn=fake_episode, **QUIET)

    warning = " ".join(r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert str(path) in warning and f"{len(tail)} bytes" in warning
    assert (result.skipped, result.finished) == (3, 5)
    data = path.read_bytes()
    assert data.startswith(kept)  # the records before the cut are untouched, byte for byte
    records = load_records(path)
    assert [r["key"] for r in records[:3]] == [key(0), key(1), key(2)]
    assert sorted(r["key"] for r in records) == sorted(key(i) for i in range(8))  # once each
    assert not any(r.get("from_before") for r in records[3:])  # the cut episode ran again


def test_a_complete_last_record_without_its_newline_is_kept(tmp_path: Path) -> None:
    path = tmp_path / "episodes.jsonl"
    kept = line(0) + line(1) + line(2) + line(3)
    path.write_bytes(kept[:-1])
    result = run_sweep(tmp_path, CONFIG, episode_fn=fake_episode, **QUIET)
    assert (result.skipped, result.finished) == (4, 4)
    assert path.read_bytes().startswith(kept)
    assert len(load_records(path)) == 8


@pytest.mark.parametrize(
    ("after", "bad", "why"),
    [
        (line(2), b'{"scenario": "P1-C1-A2", "speed_c', "not valid JSON"),
        (line(2) + b'{"scen', b"\0\0\0", "not valid JSON"),  # a cut last line does not excuse it
        (line(2), b"[1, 2, 3]", "valid JSON, but not an episode record"),
        (b"", b'{"scenario": 7, "speed_cm_s": 5.5}', "valid JSON, but not an episode record"),
    ],
    ids=["cut in the middle", "before a cut last line", "not a record", "last, but whole"],
)
def test_a_corrupt_line_that_is_not_a_cut_write_is_an_error_naming_file_and_line(
    tmp_path: Path, after: bytes, bad: bytes, why: str
) -> None:
    path = tmp_path / "episodes.jsonl"
    path.write_bytes(line(0) + line(1) + bad + b"\n" + after)
    before = path.read_bytes()
    with pytest.raises(InputDataError, match=f"line 3 is corrupt: {why}") as info:
        Journal(path)
    message = str(info.value)
    assert str(path) in message and "delete that line" in message and "new --out" in message
    with pytest.raises(InputDataError, match="line 3"):
        run_sweep(tmp_path, CONFIG, episode_fn=fake_episode, **QUIET)
    assert path.read_bytes() == before  # nothing dropped, nothing appended
    assert not (tmp_path / "sweep.json").exists()  # and no run started
