"""Straight-line Cartesian motions of the TCP, as joint trajectories."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation, Slerp

from beltgrasp.errors import BeltgraspError
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, timed_path


class UnreachableError(BeltgraspError):
    """A pose or path is outside the arm's reach (no IK solution)."""


def linear_path(
    kinematics: UR5eKinematics,
    q_start_rad: ArrayLike,
    T_world_goal: ArrayLike,
    duration_s: float,
    limits: JointLimits | None = None,
    step_m: float = 0.005,
    max_joint_jump_rad: float = 0.3,
) -> JointTrajectory:
    """Move the TCP along a straight line (and a slerp of orientation) to ``T_world_goal``.

    Args:
        kinematics: the arm's kinematics with its tool.
        q_start_rad: current configuration (6,); the path starts at its TCP pose.
        T_world_goal: goal TCP pose (4, 4).
        duration_s: requested duration; stretched if a joint limit requires it.
        limits: joint limits.
        step_m: spacing of IK samples along the line.
        max_joint_jump_rad: a larger joint change between samples means the IK branch flipped.

    Raises:
        UnreachableError: some pose along the line has no IK solution near the previous one.
    """
    q0 = np.asarray(q_start_rad, dtype=float).reshape(6)
    T0 = kinematics.tcp_pose(q0)
    T1 = np.asarray(T_world_goal, dtype=float)
    dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
    n = max(2, int(np.ceil(dist / step_m)) + 1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    s = np.linspace(0.0, 1.0, n)
    R = slerp(s).as_matrix()
    path = [q0]
    for i in range(1, n):
        T = np.eye(4)
        T[:3, :3] = R[i]
        T[:3, 3] = (1.0 - s[i]) * T0[:3, 3] + s[i] * T1[:3, 3]
        q = kinematics.ik_nearest(T, path[-1])
        if q is None or np.max(np.abs(q - path[-1])) > max_joint_jump_rad:
            raise UnreachableError(f"straight-line path leaves the arm's reach at {np.round(T[:3, 3], 3)} m")
        path.append(q)
    return timed_path(np.asarray(path), duration_s, limits)
