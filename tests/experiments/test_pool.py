"""The worker pool in real spawned workers: one record per task, pinned threads, crashes and deaths."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from sweep_fakes import SMALL, dying_episode, fake_episode, raising_episode, unserialisable_episode

from beltgrasp.experiments.metrics import episode_key
from beltgrasp.experiments.pool import THREAD_ENV_VARS, EpisodeTask, run_local
from beltgrasp.experiments.sweep import plan_tasks
from beltgrasp.experiments.sweep_config import SweepConfig


def tasks(tmp_path: Path, **changes: Any) -> list[EpisodeTask]:
    _, planned = plan_tasks(SweepConfig(**{**SMALL, **changes}), tmp_path, set())
    return planned


def test_every_task_comes_back_once_from_a_pinned_worker(tmp_path: Path) -> None:
    todo = tasks(tmp_path)
    records: list[dict[str, Any]] = []
    run_local(todo, 2, fake_episode, records.append)
    assert sorted(r["key"] for r in records) == sorted(t.key for t in todo)
    pinned = dict.fromkeys(THREAD_ENV_VARS, "1") | {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    for r in records:
        assert r["env"] == pinned and r["worker_pid"] != os.getpid() and r["crashed"] is False
        assert r["wall_s"] >= 0.0 and r["cpu_s"] >= 0.0


def test_a_raising_episode_or_a_record_json_cannot_hold_is_a_crashed_record(tmp_path: Path) -> None:
    for fn, scenario, error in (
        (raising_episode, "P2-C1-A2", "RuntimeError: planner exploded"),
        (unserialisable_episode, "P1-C1-A1", "TypeError: a value of type set"),
    ):
        records: list[dict[str, Any]] = []
        run_local(tasks(tmp_path), 2, fn, records.append)
        assert len(records) == 8
        bad = [r for r in records if r["crashed"]]
        assert {r["scenario"] for r in bad} == {scenario} and len(bad) == 2
        assert all("Traceback" in r["error"] and error in r["error"] for r in bad)


def test_a_dead_worker_is_retried_once_then_recorded_as_crashed(tmp_path: Path) -> None:
    records: list[dict[str, Any]] = []
    run_local(tasks(tmp_path, patterns=("P1",)), 2, dying_episode, records.append)
    assert len(records) == 4 and len({r["key"] for r in records}) == 4
    (dead,) = [r for r in records if r["crashed"]]
    assert dead["key"] == episode_key("P1-C1-A2", 5.5, "offline", 0)
    assert "died" in dead["error"] and dead["worker_pid"] is None


def test_an_error_taking_a_record_stops_the_pool_and_is_not_recorded_as_a_crash(tmp_path: Path) -> None:
    records: list[dict[str, Any]] = []

    def on_record(record: dict[str, Any]) -> None:
        records.append(record)
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        run_local(tasks(tmp_path), 2, fake_episode, on_record)
    assert len(records) == 1 and records[0]["crashed"] is False
