"""Moving the wrist camera to a calibration view (the pipeline's ``stages.move_camera_to`` does the
same for the task cycle's views; calibration sits beside the pipeline, so it keeps its own)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from beltgrasp.interfaces import World
from beltgrasp.robot.camera_poses import tcp_for_camera
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import plan_point_to_point


def move_camera(
    world: World,
    kinematics: UR5eKinematics,
    T_world_camera: NDArray[np.float64],
    speed_fraction: float,
    stage: str,
) -> bool:
    """Move the arm so the camera is at ``T_world_camera``, at ``speed_fraction`` of the arm's limits.

    Returns False (and moves nothing) when the pose is out of the arm's reach.
    """
    arm = world.arm
    T_tcp = tcp_for_camera(T_world_camera, world.camera.T_flange_camera, kinematics.T_flange_tcp)
    q = kinematics.ik_nearest(T_tcp, arm.joint_positions())
    if q is None:
        return False
    arm.move(plan_point_to_point(arm.joint_positions(), q, arm.limits.scaled(speed_fraction)), stage)
    return True
