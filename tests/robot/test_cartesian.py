"""Straight-line TCP motions: the line is followed on one IK branch, and a rise never goes down."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.robot.cartesian import UnreachableError, linear_path, rise_path
from beltgrasp.robot.kinematics import UR5eKinematics

T_FLANGE_TCP = np.eye(4)
T_FLANGE_TCP[2, 3] = 0.1975  # the 2F-140's TCP, as the gripper spec gives it
KIN = UR5eKinematics(T_flange_tcp=T_FLANGE_TCP)

Q_AT_REACH_EDGE = np.array([0.7575, -3.2067, 0.6203, 1.4008, -1.6558, -1.7853])
"""A grasp the twin made 0.79 m out from the base, 3 cm above the belt (a CI run): lifted straight up,
the elbow stretches out at 13 cm and the IK branch flips."""

Q_MID_REACH = np.array([0.0, -1.9, 1.9, -1.571, -1.571, 0.0])
"""Hand down, half-way out: a straight rise of 20 cm stays on one branch."""


def tcp_track(trajectory, n: int = 200) -> np.ndarray:
    return np.array(
        [KIN.tcp_pose(trajectory.position(t))[:3, 3] for t in np.linspace(0, trajectory.duration_s, n)]
    )


def test_a_rise_in_mid_reach_is_a_vertical_line_with_the_orientation_kept():
    T0 = KIN.tcp_pose(Q_MID_REACH)
    trajectory = rise_path(KIN, Q_MID_REACH, 0.20, 0.8)
    track = tcp_track(trajectory)
    np.testing.assert_allclose(track[:, :2], np.tile(T0[:2, 3], (len(track), 1)), atol=2e-4)
    assert track[-1, 2] - T0[2, 3] == pytest.approx(0.20, abs=1e-6)
    np.testing.assert_allclose(KIN.tcp_pose(trajectory.end)[:3, :3], T0[:3, :3], atol=1e-9)
    assert trajectory.duration_s >= 0.8 - 1e-9


def test_at_the_edge_of_reach_a_rise_goes_up_first_then_in_and_never_down():
    T0 = KIN.tcp_pose(Q_AT_REACH_EDGE)
    with pytest.raises(UnreachableError):
        linear_path(KIN, Q_AT_REACH_EDGE, _up(0.18) @ T0, 0.7)  # the straight line is out of reach
    trajectory = rise_path(KIN, Q_AT_REACH_EDGE, 0.18, 0.7)
    track = tcp_track(trajectory)
    assert np.all(np.diff(track[:, 2]) >= -1e-6), "the TCP went down on the way up"
    assert track[-1, 2] - T0[2, 3] == pytest.approx(0.18, abs=1e-6)
    # The first 5 cm are straight up (clear of the neighbours), and the end is drawn in to the base.
    low = track[:, 2] < T0[2, 3] + 0.05
    np.testing.assert_allclose(track[low, :2], np.tile(T0[:2, 3], (int(low.sum()), 1)), atol=2e-4)
    assert np.linalg.norm(track[-1, :2]) < np.linalg.norm(T0[:2, 3]) - 0.04
    np.testing.assert_allclose(KIN.tcp_pose(trajectory.end)[:3, :3], T0[:3, :3], atol=1e-6)
    # Every step stays on one IK branch.
    assert np.max(np.abs(np.diff(trajectory.positions_rad, axis=0))) < 0.3


def test_a_rise_the_arm_cannot_start_is_unreachable():
    q_stretched = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])  # straight up: nowhere higher
    with pytest.raises(UnreachableError, match="cannot go straight up"):
        rise_path(KIN, q_stretched, 0.10, 0.5)


def _up(dz: float) -> np.ndarray:
    """A world-frame translation straight up by ``dz``."""
    T = np.eye(4)
    T[2, 3] = dz
    return T
