"""The times at which the motion check samples a joint trajectory, and the robot's geometry there.

Samples are spaced so that no joint moves more than ``max_joint_step_rad``, no point of the links
or hand more than ``max_point_step_m`` and the clock no more than ``max_time_step_s`` between two
(:class:`~beltgrasp.grasping.motion_check_config.MotionCheckConfig`). The geometry
(:mod:`~beltgrasp.grasping.arm_geometry`) is computed while spacing them, so
:func:`~beltgrasp.grasping.motion_check.motion_is_clear` gets it with the times.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from beltgrasp.grasping.arm_geometry import Geometry, Hand, hand_at_width, robot_geometry
from beltgrasp.grasping.motion_check_config import MotionCheckConfig
from beltgrasp.robot.gripper import GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointTrajectory

FloatArray = NDArray[np.float64]


def _q_at(trajectory: JointTrajectory, t: FloatArray) -> FloatArray:
    """Joint positions (S, 6) at times t (S,), as :meth:`JointTrajectory.position` (linear between knots)."""
    times, qs = trajectory.times_s, trajectory.positions_rad
    if len(times) == 1:
        return np.broadcast_to(qs[0], (len(t), 6)).copy()
    tc = np.clip(t, 0.0, trajectory.duration_s)
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(times) - 2)
    s = ((tc - times[i]) / (times[i + 1] - times[i]))[:, None]
    return np.asarray((1.0 - s) * qs[i] + s * qs[i + 1])


def _refine(t: FloatArray, step: FloatArray, max_step: float) -> FloatArray:
    """Times t (S,) with each interval split evenly so that its ``step`` (S-1,) falls to ``max_step``."""
    parts = np.maximum(np.ceil(step / max_step - 1e-9), 1).astype(np.int64)
    if np.all(parts == 1):
        return t
    i = np.repeat(np.arange(len(parts)), parts)
    j = np.arange(int(parts.sum())) - np.repeat(np.cumsum(parts) - parts, parts)
    return np.concatenate([t[i] + (t[i + 1] - t[i]) * j / parts[i], t[-1:]])


def samples_with_geometry(
    trajectory: JointTrajectory, kinematics: UR5eKinematics, hand: Hand, cfg: MotionCheckConfig
) -> tuple[FloatArray, Geometry]:
    """The sample times (S,) of :func:`sample_times` and the robot's geometry at them."""
    T = trajectory.duration_s
    if T <= 0.0:
        t = np.zeros(1)
        return t, robot_geometry(_q_at(trajectory, t), kinematics, hand)
    n_time = max(1, math.ceil(T / cfg.max_time_step_s - 1e-9))
    # Even in time, and even along the joint path's arc (max over joints, cumulated over the knots,
    # between which the path is linear): a step's largest joint change is at most its arc.
    knots = trajectory.times_s
    arc = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(trajectory.positions_rad, axis=0)).max(axis=1))])
    n_joint = max(1, math.ceil(arc[-1] / cfg.max_joint_step_rad - 1e-9))
    t = np.union1d(
        np.linspace(0.0, T, n_time + 1), np.interp(np.linspace(0.0, arc[-1], n_joint + 1), arc, knots)
    )
    t = t[np.concatenate([[True], np.diff(t) > 1e-9])]
    t[-1] = T
    # Then split the steps in which a point of the links or hand moves too far; the motion is not
    # even within a step (it accelerates), so measure again.
    for _ in range(4):
        geometry = robot_geometry(_q_at(trajectory, t), kinematics, hand)
        caps, _, corners = geometry
        pts = np.concatenate([corners, *[np.stack(ab, axis=1) for ab in caps.values()]], axis=1)  # (S, M, 3)
        d = np.diff(pts, axis=0)
        step = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2).max(axis=1)
        if step.max() <= cfg.max_point_step_m:
            return t, geometry
        t = _refine(t, step, cfg.max_point_step_m)
    return t, robot_geometry(_q_at(trajectory, t), kinematics, hand)


def sample_times(
    trajectory: JointTrajectory,
    kinematics: UR5eKinematics,
    gripper: GripperSpec,
    gripper_width_m: float,
    config: MotionCheckConfig | None = None,
) -> FloatArray:
    """The times (S,) (from the trajectory's start) at which
    :func:`~beltgrasp.grasping.motion_check.motion_is_clear` checks it.

    Spaced so that no joint moves more than ``max_joint_step_rad``, no point of the links or hand more
    than ``max_point_step_m`` and the clock no more than ``max_time_step_s`` between two; the first
    and last are the trajectory's ends.
    """
    cfg = config or MotionCheckConfig()
    return samples_with_geometry(trajectory, kinematics, hand_at_width(gripper, gripper_width_m, ()), cfg)[0]
