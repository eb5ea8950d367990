"""Real episodes of the task cycle in the twin: a grasp placed in the box, exact replay, plan == episode.

With ``compute_time_scale = 0`` compute costs no world time, so an episode is a pure function of its
scenario, speed and seed (Open3D's RANSAC aside: the scores of candidates that were not chosen can
differ in the last digits, which is why the comparisons below leave those out).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.episode import run_episode
from beltgrasp.experiments.inspect import run_plan
from beltgrasp.experiments.settings import Settings
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase

# Exact replay holds on one Open3D thread (sweep workers run on one): more threads sum ICP residuals
# in a different order each run, and a 1e-5 m difference in a pose changes a motion time.
pytestmark = pytest.mark.usefixtures("one_open3d_thread")

FROZEN = Settings().with_overrides({"clock": {"compute_time_scale": 0.0}})
SCENARIO, SPEED = "P1-C1-A3", 11.0  # three cans at 11 cm/s: one target, about 6 s here


@pytest.fixture(scope="module")
def database() -> ObjectDatabase:
    return open_database("builtin")


@pytest.fixture(scope="module")
def first(database: ObjectDatabase, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    out = tmp_path_factory.mktemp("episode")
    return run_episode(SCENARIO, SPEED, database, out, None, 0, FROZEN), out


def _attempt_key(a: dict[str, Any]) -> tuple[Any, ...]:
    return (a["object"], a["n"], a["t_n_s"], a["width_m"], a["outcome"], a["closed_on_target"], a["tries"])


def test_an_episode_grasps_a_can_and_places_it(first: tuple[dict[str, Any], Path]) -> None:
    ep, out = first
    assert ep["error"] is None
    assert ep["targets"] == 1 and ep["performed"] == 1 and ep["successes"] == 1
    (attempt,) = ep["attempts"]
    assert attempt["outcome"] == "success" and attempt["closed_on_target"]
    # The attempt names the reference its grasps came from: a can-like model, not a fallback.
    match = next(m for m in ep["matches"] if m["reference"] == attempt["reference"])
    assert attempt["reference_category"] == match["reference_category"] in ("can", "bottle", "cup", "pitcher")
    assert attempt["category_fallback"] is False and match["category_fallback"] is False
    # The hand closed on the can it planned for, within 2 cm of the can's axis.
    assert attempt["held_instances"] and attempt["tcp_offset_m"]["instance"] == attempt["held_instances"][0]
    assert abs(attempt["tcp_offset_m"]["xyz"][0]) < 0.02 and abs(attempt["tcp_offset_m"]["xyz"][1]) < 0.02
    # Algorithm 1 committed at t_n with the time condition t_c + t_a < (n - 2)·Δt.
    accepted = [t for t in attempt["tries"] if t["accepted"]]
    assert len(accepted) == 1 and accepted[0]["t_c_s"] + 0.5 < (accepted[0]["n"] - 2) * 1.0
    assert abs(ep["speed_estimate_cm_s"] - SPEED) < 0.1
    assert json.loads((out / "episode.json").read_text())["successes"] == 1
    assert (out / "timeline.png").is_file() and (out / "episode.mp4").stat().st_size > 10_000
    assert (out / "attempt0_closed.png").is_file() and (out / "attempt0_lifted.png").is_file()


def test_the_same_episode_replays_exactly(
    database: ObjectDatabase, first: tuple[dict[str, Any], Path]
) -> None:
    ep, _ = first
    again = run_episode(
        SCENARIO, SPEED, database, None, None, 0, FROZEN.with_overrides({"episode": {"record_video": False}})
    )
    assert [_attempt_key(a) for a in again["attempts"]] == [_attempt_key(a) for a in ep["attempts"]]
    assert again["timeline"] == ep["timeline"]
    assert again["plan"] == ep["plan"]


def test_plan_shows_what_the_episode_executes(
    database: ObjectDatabase, first: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    ep, _ = first
    plan = run_plan(tmp_path, SCENARIO, database, SPEED, FROZEN)
    assert plan["plan"] == ep["plan"]
    assert [m["reference"] for m in plan["matches"]] == [m["reference"] for m in ep["matches"]]
    assert (tmp_path / "plan.json").is_file() and (tmp_path / "plan.png").is_file()
    executed = ep["attempts"][0]["object"]
    assert executed == plan["plan"]["sequence"][0]["object"]


@pytest.mark.parametrize(
    ("speed", "targets", "match"),
    [(0.0, None, "above 0"), (-5.0, None, "above 0"), (float("nan"), None, "finite"), (5.5, -1, "targets")],
)
def test_bad_speed_or_targets_fail_before_anything_is_simulated(
    database: ObjectDatabase, speed: float, targets: int | None, match: str
) -> None:
    with pytest.raises(InputDataError, match=match):
        run_episode(SCENARIO, speed, database, None, targets, 0, FROZEN)
