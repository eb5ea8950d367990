"""The closed-loop execution in the twin: it looks again, corrects, checks, and notices a miss.

Episodes run with ``compute_time_scale = 0`` (compute costs no world time), so each is deterministic
and the times of one run place the disturbances of the next: a push of the target after ``t_2``
(which the open-loop plan cannot know of) and one just before the jaws close (a miss).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from beltgrasp.experiments.disturbances import Push
from beltgrasp.experiments.episode import run_episode
from beltgrasp.experiments.settings import Settings
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase

# Open3D on one thread: its ICP and RANSAC then repeat bit for bit, so each episode does too (the
# belt-step tests failed on one machine and passed on another without it).
pytestmark = pytest.mark.usefixtures("one_open3d_thread")

SCENARIO, SPEED = "P1-C2-A2", 5.5  # three boxes; the first target has free belt on its -y side


def _settings(mode: str) -> Settings:
    return Settings().with_overrides(
        {
            "clock": {"compute_time_scale": 0.0},
            "episode": {"record_video": False},
            "pipeline": {"execution": {"mode": mode}},
        }
    )


@pytest.fixture(scope="module")
def database() -> ObjectDatabase:
    return open_database("builtin")


@pytest.fixture(scope="module")
def undisturbed(database: ObjectDatabase) -> dict[str, Any]:
    """The closed loop's attempt with nothing pushed: the target, ``t_2`` and the closing time."""
    ep = run_episode(SCENARIO, SPEED, database, None, None, 0, _settings("closed"))
    attempt = ep["attempts"][0]
    assert attempt["outcome"] == "success" and attempt["closed_on_target"]
    assert attempt["gripper_detected_object"]
    return attempt


def test_the_loop_looks_again_and_the_grasp_is_checked(undisturbed: dict[str, Any]) -> None:
    loop = undisturbed["closed_loop"]
    accepted = [r for r in loop["reregistrations"] if r.get("ok")]
    assert accepted, loop["reregistrations"]
    # Re-registered against the truth at each frame: within 5 mm of the target's true centre.
    errors = undisturbed["reregistration_errors_m"]
    assert errors and float(np.median(errors)) <= 0.005
    executed = loop["executed"]
    assert executed["verification"]["ok"] and executed["verification"]["n_between_jaws"] >= 8


def test_a_target_pushed_4cm_across_the_belt_after_t2_is_still_grasped(
    database: ObjectDatabase, undisturbed: dict[str, Any]
) -> None:
    target = undisturbed["held_instances"][0]
    push = Push(undisturbed["t_2_s"] + 0.1, target, (0.0, -0.04, 0.0))
    ours = run_episode(SCENARIO, SPEED, database, None, None, 0, _settings("closed"), [push])
    attempt = ours["attempts"][0]
    assert ours["disturbances"][0]["instance"] == target
    assert attempt["outcome"] == "success" and attempt["closed_on_target"], attempt.get("closed_loop")
    # The first look from the pregrasp found the target about the push away from its prediction,
    # across the belt, and the track (hence the grasp) followed it.
    first_look = next(r for r in attempt["closed_loop"]["reregistrations"] if r.get("ok"))
    assert abs(first_look["correction"][1] - (-0.04)) < 0.015, first_look
    # Open loop, the same push makes the hand land where the can was planned to be.
    paper = run_episode(SCENARIO, SPEED, database, None, None, 0, _settings("paper"), [push])
    assert paper["attempts"][0]["outcome"] != "success"


def test_jaws_closing_on_nothing_are_noticed_and_the_target_tried_again(
    database: ObjectDatabase, undisturbed: dict[str, Any]
) -> None:
    # The target knocked 10 cm aside as the jaws reach it: they close on nothing.
    target = undisturbed["held_instances"][0]
    push = Push(undisturbed["t_n_s"] - 0.02, target, (0.0, -0.10, 0.0))
    ep = run_episode(SCENARIO, SPEED, database, None, None, 0, _settings("closed"), [push])
    attempt = ep["attempts"][0]
    (first,) = attempt["earlier_tries"]
    assert first["outcome"] == "missed" and first["miss_detected"] and first["performed"]
    assert first["closed_width_m"] < 0.01 and not first["gripper_detected_object"]
    # The target is tried again (it counts once for ER, performed by the missed try).
    assert attempt["try"] == 1 and attempt["performed"]


@pytest.mark.parametrize("sign", [-1, 1])
def test_a_belt_speed_step_after_t2_is_seen_at_the_pregrasp_and_both_targets_are_grasped(
    database: ObjectDatabase, sign: int
) -> None:
    # The belt runs 30% slower (or faster) from a moment after t_2: open loop, the second target is
    # planned where the old speed puts it, centimetres off. The loop fits the view at the pregrasp
    # to the clutter's predicted points, finds them off along the belt, and re-plans on a new speed.
    step = {"speed_step_p": 1.0, "speed_step_sign": sign, "speed_step_within_s": 1.0}
    settings = _settings("closed").with_overrides({"faults": step})
    ep = run_episode("P1-C1-A1", SPEED, database, None, None, 0, settings)
    (injected,) = ep["faults"]["injected"]
    true_m_s = injected["to_m_s"]
    changes = [a["closed_loop"]["belt_change"] for a in ep["attempts"] if "belt_change" in a["closed_loop"]]
    assert changes, [a["closed_loop"].get("belt_checks") for a in ep["attempts"]]
    assert changes[-1]["to_m_s"] == pytest.approx(true_m_s, rel=0.15)
    assert changes[0]["at_s"] > injected["at_s"]
    # Both targets grasped (here both land in the box; the grasp, not the landing, is the loop's).
    assert all(a["performed"] for a in ep["attempts"]), [a["outcome"] for a in ep["attempts"]]


def test_without_a_step_the_belt_checks_confirm_the_speed(undisturbed: dict[str, Any]) -> None:
    checks = undisturbed["closed_loop"]["belt_checks"]
    assert checks, undisturbed["closed_loop"]
    # A clear fit, if any, is within the tolerance: the belt is confirmed, never changed.
    assert all(abs(c["shift_x_m"]) < 0.03 for c in checks if c["found"]), checks
    assert "belt_change" not in undisturbed["closed_loop"]
