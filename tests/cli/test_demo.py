"""The README's main job, ``beltgrasp demo``, end to end in the twin (it once stopped at once: an
option added to ``run`` was missing from the demo's arguments)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from beltgrasp.cli import main
from beltgrasp.experiments.judge import OUTCOMES, PERFORMED

pytestmark = pytest.mark.usefixtures("one_open3d_thread")


def test_the_demo_runs_one_episode_of_the_task_cycle(tmp_path: Path) -> None:
    assert main(["demo", "--out", str(tmp_path)]) == 0
    record = json.loads((tmp_path / "episode.json").read_text())
    assert (record["scenario"], record["speed_cm_s"], record["targets"]) == ("P1-C2-A1", 5.5, 2)
    assert record["error"] is None
    assert len(record["attempts"]) == 2
    # Each target is judged from the twin's truth, and the record's counts agree with the judgements.
    outcomes = [a["outcome"] for a in record["attempts"]]
    assert all(o in OUTCOMES for o in outcomes), outcomes
    assert record["performed"] == sum(o in PERFORMED for o in outcomes)
    assert record["successes"] == outcomes.count("success")
    assert (tmp_path / "timeline.png").stat().st_size > 0


def test_the_scene_only_demo_writes_the_workcell_views(tmp_path: Path) -> None:
    assert main(["demo", "--scene-only", "--out", str(tmp_path)]) == 0
    for name in ("scene.json", "overview.png", "global_rgb.png"):
        assert (tmp_path / name).stat().st_size > 0


def test_run_times_compute_by_cpu_when_asked_and_a_flag_beats_the_config(tmp_path: Path) -> None:
    from beltgrasp.cli import build_parser
    from beltgrasp.cli.common import settings_from

    path = tmp_path / "clock.toml"
    path.write_text('[clock]\ntime_measure = "process"\n')
    parse = build_parser().parse_args
    assert settings_from(parse(["run"])).clock.time_measure == "wall"
    assert settings_from(parse(["run", "--time-measure", "process"])).clock.time_measure == "process"
    assert settings_from(parse(["run", "--config", str(path)])).clock.time_measure == "process"
    assert (
        settings_from(parse(["run", "--config", str(path), "--time-measure", "wall"])).clock.time_measure
        == "wall"
    )
