"""Straight-line Cartesian motions of the TCP, as joint trajectories."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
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
    path, stop_m = _ik_along_line(kinematics, q_start_rad, T_world_goal, step_m, max_joint_jump_rad)
    if stop_m is not None:
        raise UnreachableError(f"straight-line path leaves the arm's reach at {np.round(stop_m, 3)} m")
    return timed_path(path, duration_s, limits)


def rise_path(
    kinematics: UR5eKinematics,
    q_start_rad: ArrayLike,
    rise_m: float,
    duration_s: float,
    limits: JointLimits | None = None,
    min_straight_m: float = 0.05,
    pull_in_m: tuple[float, ...] = (0.05, 0.10, 0.15, 0.20),
) -> JointTrajectory:
    """Raise the TCP by ``rise_m``, orientation kept: straight up, or as near to it as the arm allows.

    Near the edge of the workspace a straight vertical line can run into the elbow's stretched-out
    singularity, where the analytic IK branch flips. Then the TCP goes straight up as far as the
    branch holds (at least ``min_straight_m``, which clears what lies around the hand), and on from
    there along a straight line that rises to the full height while drawing the TCP in towards the
    base by one of ``pull_in_m`` (the first that the arm can follow). The TCP never goes down, which
    a joint-space move out of such a pose can do (measured: a shoulder-up move took it from 3 cm above
    the belt to 16 cm below it).

    Args:
        duration_s: the time for the whole rise (each leg gets its share by length; stretched where
            a joint limit requires it).

    Raises:
        UnreachableError: the TCP cannot go straight up by ``min_straight_m`` (or by ``rise_m``, if
            smaller) from here.
    """
    q0 = np.asarray(q_start_rad, dtype=float).reshape(6)
    T0 = kinematics.tcp_pose(q0)
    T_top = T0.copy()
    T_top[2, 3] += rise_m
    path, stop_m = _ik_along_line(kinematics, q0, T_top)
    if stop_m is None:
        return timed_path(path, duration_s, limits)
    risen_m = float(kinematics.tcp_pose(path[-1])[2, 3] - T0[2, 3])
    if risen_m < min(min_straight_m, rise_m) - 1e-9:
        raise UnreachableError(
            f"the TCP cannot go straight up from {np.round(T0[:3, 3], 3)} m: the arm's reach ends "
            f"{risen_m * 100:.1f} cm up"
        )
    up = timed_path(path, duration_s * risen_m / rise_m, limits)
    T_here = kinematics.tcp_pose(path[-1])
    inward = -(T0[:2, 3] - kinematics.T_world_base[:2, 3])
    inward /= max(float(np.linalg.norm(inward)), 1e-9)
    for pull_m in pull_in_m:
        T_goal = T_here.copy()
        T_goal[:3, :3] = T0[:3, :3]
        T_goal[:2, 3] += pull_m * inward
        T_goal[2, 3] = T_top[2, 3]
        rest, stop_m = _ik_along_line(kinematics, path[-1], T_goal)
        if stop_m is None:
            leg_m = float(np.linalg.norm(T_goal[:3, 3] - T_here[:3, 3]))
            return up.then(timed_path(rest, duration_s * leg_m / rise_m, limits))
    return up  # as high as the arm goes straight up: clear of the clutter, if not of the full height


def _ik_along_line(
    kinematics: UR5eKinematics,
    q_start_rad: ArrayLike,
    T_world_goal: ArrayLike,
    step_m: float = 0.005,
    max_joint_jump_rad: float = 0.3,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """IK samples along the straight line (and orientation slerp) from the TCP's pose to the goal.

    Returns the joint path (m, 6) as far as it goes on one IK branch, and the TCP position (3,) where
    it stopped (None if it reached the goal): there is no IK solution there, or only one across a
    joint change of more than ``max_joint_jump_rad`` (the branch flipped).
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
            return np.asarray(path), T[:3, 3]
        path.append(q)
    return np.asarray(path), None
