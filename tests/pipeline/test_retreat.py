"""Backing away from a collision where no straight line leaves: a stretched arm, its reach ending a few
centimetres above the hand (measured over the box side, where sweeps ended with "cannot back away")."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_x, rot_z
from beltgrasp.pipeline.actions import lift_and_place, recover_from_stop
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.stages import kinematics_for
from beltgrasp.robot.cartesian import UnreachableError, rise_path
from beltgrasp.world.sim import SimWorld

CONFIG = PipelineConfig()


@pytest.mark.parametrize("xyz", [(0.0, -0.74, 0.35), (0.37, -0.641, 0.35), (0.325, -0.563, 0.2)])
def test_a_stretched_arm_backs_away_by_a_joint_move_up_and_in(xyz: tuple[float, float, float]) -> None:
    with SimWorld(objects=[]) as world:
        kin = kinematics_for(world)
        q = kin.ik_nearest(make_transform(rot_x(np.pi), list(xyz)), world.arm.joint_positions())
        assert q is not None
        world.arm.set_joint_positions(q)
        with pytest.raises(UnreachableError, match="reach ends"):  # the straight way up is not there
            rise_path(kin, q, CONFIG.execution.retreat_m, 0.5)
        z0 = world.tcp_pose()[2, 3]
        recover_from_stop(world, CONFIG)
        T = world.tcp_pose()
        assert T[2, 3] > z0 + 0.5 * CONFIG.execution.retreat_m - 0.005
        assert np.hypot(*T[:2, 3]) <= np.hypot(*xyz[:2]) + 0.005  # drawn in, never out
        assert not world.arm.is_moving() and world.gripper.width_m() > 0.1  # open, still


def test_a_held_object_at_the_edge_of_the_reach_is_lifted_and_carried_to_the_box() -> None:
    # Measured in a sweep (P2-C5-A1): a hand pointing down 7 cm above the belt's far side, the straight
    # way up ending 1-4 cm above it; the lift raised, the cycle ended and the executed grasp was lost.
    with SimWorld(objects=[]) as world:
        kin = kinematics_for(world)
        R = rot_z(2.09) @ rot_x(np.pi)
        q = kin.ik_nearest(make_transform(R, [0.5, 0.5, 0.03]), world.arm.joint_positions())
        assert q is not None
        world.arm.set_joint_positions(q)
        with pytest.raises(UnreachableError, match="reach ends"):
            rise_path(kin, q, CONFIG.execution.lift_m, 0.5)
        world.gripper.close()
        times = lift_and_place(world, CONFIG)
        assert times["lifted_s"] < times["carried_s"] <= times["released_s"]
        box = world.cell.box
        T = world.tcp_pose()
        assert abs(T[0, 3] - box.center_x_m) < 0.5 * box.inner_size_m[0]
        assert abs(T[1, 3] - box.center_y_m) < 0.5 * box.inner_size_m[1]
        assert T[2, 3] > box.rim_z_m
        assert world.gripper.width_m() > 0.1  # let go over the box
