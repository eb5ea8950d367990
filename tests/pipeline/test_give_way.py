"""A hand left in the clutter's way between future states rises over it (``ClosedLoopActions.give_way``).

The twin's arm, clock and camera, the real kinematics and motion check; the clutter's predicted points
come from a stand-in for the tracks: a 12 cm box riding the belt towards the hand.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform
from beltgrasp.grasping.arm_geometry import hand_at_width, hand_corners_tcp
from beltgrasp.pipeline.closed_loop import ClosedLoopActions
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.pregrasp_route import RouteConfig, hand_lowest_offset_m
from beltgrasp.pipeline.stages import kinematics_for
from beltgrasp.robot.camera_poses import camera_housing_box
from beltgrasp.robot.trajectory import plan_point_to_point

SPEED_M_S = 0.055
BOX_TOP_M = 0.12
# A side pregrasp low beside the belt's centre line, the approach along +y (away from the base).
R_SIDE = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
T_WAIT = make_transform(R_SIDE, [0.0, 0.54, 0.10])


def _box(x_m: float) -> np.ndarray:
    """Points on a 10 x 10 x 12 cm box standing on the belt at (x, 0.5), 1 cm apart."""
    g = np.arange(-0.05, 0.05 + 1e-9, 0.01)
    X, Y, Z = np.meshgrid(g, g, np.arange(0.0, BOX_TOP_M + 1e-9, 0.01))
    return np.c_[X.ravel() + x_m, Y.ravel() + 0.5, Z.ravel()]


class RidingBox:
    """Stands in for the tracks (``TrackedClutter``): a box whose front starts ``gap_m`` upstream of
    the hand at ``t0_s`` and rides the belt, the only object, the target."""

    def __init__(self, world: Any, gap_m: float) -> None:
        self.world = world
        # give_way is off by default (route.step_up_m = 0).
        cl = PipelineConfig().closed_loop
        self.config = dataclasses.replace(
            PipelineConfig(), closed_loop=dataclasses.replace(cl, route=RouteConfig(step_up_m=0.05))
        )
        self.speed_m_s = SPEED_M_S
        self.t0_s = world.clock.now_s()
        self.x0_m = float(T_WAIT[0, 3]) - 0.06 - gap_m - 0.05  # the hand reaches 6 cm upstream

    def object_points_at(self, name: str, t_s: float) -> np.ndarray:
        return _box(self.x0_m + SPEED_M_S * (t_s - self.t0_s))

    def clutter_points_at(self, t_s: float, skip: str | None = None) -> np.ndarray:
        return np.zeros((0, 3))

    def clutter_top_z_m(self, t_s: float) -> float:
        return BOX_TOP_M


@pytest.fixture(scope="module")
def world(twin_world: Any) -> Any:
    return twin_world


def _wait_beside_the_belt(world: Any) -> None:
    kin = kinematics_for(world)
    q = kin.ik_nearest(T_WAIT, world.arm.joint_positions())
    assert q is not None
    world.arm.move(plan_point_to_point(world.arm.joint_positions(), q, world.arm.limits), "test")


def test_a_hand_the_box_rides_into_rises_over_the_box(world: Any) -> None:
    _wait_beside_the_belt(world)
    kin = kinematics_for(world)
    actions = ClosedLoopActions(RidingBox(world, gap_m=0.02), "box")  # type: ignore[arg-type]
    actions.give_way()
    assert actions.log.get("gave_way") == 1
    T = kin.tcp_pose(world.arm.joint_positions())
    np.testing.assert_allclose(T[:2, 3], T_WAIT[:2, 3], atol=2e-3)  # straight up
    # The hand's lowest point (camera housing included) is now over the box's top by the clearance.
    hand = hand_at_width(
        world.gripper.spec, world.gripper.width_m(), (camera_housing_box(world.camera.T_flange_camera),)
    )
    lowest = T[2, 3] + hand_lowest_offset_m(hand_corners_tcp(hand), T[:3, :3])
    assert lowest == pytest.approx(BOX_TOP_M + actions.cfg.closed_loop.route.over_clearance_m, abs=2e-3)


def test_by_default_the_hand_stays_where_it_is(world: Any) -> None:
    _wait_beside_the_belt(world)
    q = world.arm.joint_positions().copy()
    loop = RidingBox(world, gap_m=0.02)
    loop.config = PipelineConfig()
    actions = ClosedLoopActions(loop, "box")  # type: ignore[arg-type]
    actions.give_way()
    assert "gave_way" not in actions.log
    np.testing.assert_allclose(world.arm.joint_positions(), q, atol=1e-6)


def test_a_hand_clear_of_the_clutter_stays_where_it_is(world: Any) -> None:
    _wait_beside_the_belt(world)
    q = world.arm.joint_positions().copy()
    actions = ClosedLoopActions(RidingBox(world, gap_m=0.5), "box")  # type: ignore[arg-type]
    actions.give_way()
    assert "gave_way" not in actions.log
    np.testing.assert_allclose(world.arm.joint_positions(), q, atol=1e-6)
