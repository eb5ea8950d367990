"""How far back a hand waiting above its target stays (``ClosedLoopActions.backoff_m``): over the top
of what rides through its lane, not of the whole clutter.

The twin's gripper and clock, the real hand geometry; the clutter is a stand-in for the tracks' lanes:
a 6 cm box (the target) and a 16 cm bottle in the next lane.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform
from beltgrasp.pipeline.closed_loop import ClosedLoopActions
from beltgrasp.pipeline.config import PipelineConfig

BOX_TOP_M = 0.06
BOTTLE_TOP_M = 0.16


class TwoLanes:
    """Stands in for the tracks: the target box across y 0.47-0.53, a bottle across ``bottle_y``."""

    def __init__(self, world: Any, bottle_y: tuple[float, float]) -> None:
        self.world = world
        self.config = PipelineConfig()
        self.speed_m_s = 0.055
        self.bottle_y = bottle_y

    def lanes_m(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.array([0.47, self.bottle_y[0]]),
            np.array([0.53, self.bottle_y[1]]),
            np.array([BOX_TOP_M, BOTTLE_TOP_M]),
        )


@pytest.fixture(scope="module")
def world() -> Iterator[Any]:
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database

    settings = Settings().with_overrides({"episode": {"record_video": False}})
    with episode_world("P1-C1-A1", 5.5, open_database("builtin"), settings) as scene:
        yield scene.world


def top_down(yaw_rad: float, z_m: float = 0.04) -> np.ndarray:
    """A grasp from straight above the box's centre (0, 0.5), the jaws at ``yaw_rad`` from +y."""
    jaw = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    return make_transform(np.column_stack([np.cross(jaw, z), jaw, z]), [0.0, 0.5, z_m])


def fingertips_at_wait_m(actions: ClosedLoopActions, T: np.ndarray) -> float:
    """Height of the fingertips' centre at the wait (the grasp backed off straight up)."""
    return float(T[2, 3]) - actions.world.gripper.spec.fingertip_z_m + actions.backoff_m(T)


def test_a_bottle_in_the_next_lane_does_not_lift_the_wait(world: Any) -> None:
    cfg = PipelineConfig()
    # Jaws along the belt: the fingers cover y 0.5 ± 3 cm or so, the bottle rides past at 0.62-0.72.
    # The planned back-off already keeps the fingertips over the box: the wait stays there (with the
    # whole clutter's top it was 18 cm).
    actions = ClosedLoopActions(TwoLanes(world, (0.62, 0.72)), "box")  # type: ignore[arg-type]
    T = top_down(math.pi / 2)
    assert actions.backoff_m(T) == pytest.approx(cfg.static.pregrasp_distance_m)
    assert fingertips_at_wait_m(actions, T) >= BOX_TOP_M + cfg.closed_loop.hover_clearance_m


def test_a_bottle_under_the_open_fingers_lifts_the_wait_over_it(world: Any) -> None:
    clearance = PipelineConfig().closed_loop.hover_clearance_m
    # Jaws across the belt, open to the full stroke: the far finger reaches over the bottle's lane.
    actions = ClosedLoopActions(TwoLanes(world, (0.58, 0.68)), "box")  # type: ignore[arg-type]
    tips = fingertips_at_wait_m(actions, top_down(0.0))
    # The shortest back-off, in 1 cm steps, that keeps the fingertips over the bottle.
    assert BOTTLE_TOP_M + clearance <= tips < BOTTLE_TOP_M + clearance + 0.01


def test_a_grasp_from_the_side_waits_at_the_planned_back_off(world: Any) -> None:
    actions = ClosedLoopActions(TwoLanes(world, (0.58, 0.68)), "box")  # type: ignore[arg-type]
    side = make_transform(
        np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), [0.0, 0.47, 0.03]
    )
    assert actions.backoff_m(side) == pytest.approx(PipelineConfig().static.pregrasp_distance_m)
