"""Every way out of the task cycle but its end leaves the arm still (an error, a bug, an interrupt)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.episode import EpisodeScene, episode_world
from beltgrasp.experiments.settings import Settings
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects import open_database
from beltgrasp.perception.segmentation import Detection
from beltgrasp.pipeline import run_task_cycle
from beltgrasp.robot.trajectory import plan_point_to_point


@pytest.fixture
def scene() -> Iterator[EpisodeScene]:
    settings = Settings().with_overrides(
        {"clock": {"compute_time_scale": 0.0}, "episode": {"record_video": False}}
    )
    with episode_world("P1-C1-A1", 5.5, open_database("builtin"), settings) as s:
        yield s


class _FailsMidMotion:
    """A segmenter that sets the arm moving (as a stage running beside a motion would) and fails."""

    def __init__(self, scene: EpisodeScene, error: BaseException) -> None:
        self.scene = scene
        self.error = error

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        arm = self.scene.world.arm
        q = arm.joint_positions()
        arm.start(plan_point_to_point(q, q + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0]), arm.limits))
        assert arm.is_moving()
        raise self.error


def test_a_stage_error_mid_motion_ends_the_cycle_with_the_arm_stopped(scene: EpisodeScene) -> None:
    world = scene.world
    segmenter = _FailsMidMotion(scene, InputDataError("the segmenter's model answered nonsense"))
    result = run_task_cycle(world, segmenter, scene.database, 2)
    assert result.error is not None and "nonsense" in result.error
    assert not world.arm.is_moving()
    q = world.arm.joint_positions()
    world.clock.wait(0.5)
    assert np.allclose(world.arm.joint_positions(), q, atol=1e-3)  # it holds where it stopped


def test_a_bug_mid_motion_stops_the_arm_and_is_raised(scene: EpisodeScene) -> None:
    world = scene.world
    with pytest.raises(ZeroDivisionError):
        run_task_cycle(world, _FailsMidMotion(scene, ZeroDivisionError("a bug")), scene.database, 2)
    assert not world.arm.is_moving()
