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
