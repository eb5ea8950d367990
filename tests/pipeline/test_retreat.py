"""Backing away from a collision where no straight line leaves: a stretched arm, its reach ending a few
centimetres above the hand (measured over the box side, where sweeps ended with "cannot back away")."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_x
from beltgrasp.pipeline.actions import recover_from_stop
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
