"""The carry's move to the box is chosen clear of the held object (kinematics only, no physics)."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.grasping.load_clearance import box_load_points_tcp, load_clearance_m
from beltgrasp.pipeline.actions import drop_point
from beltgrasp.pipeline.carry import MAX_DIP_M, choose_drop_move, levelled
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import plan_point_to_point
from beltgrasp.world.config import WorkcellConfig

WORKCELL = WorkcellConfig()
KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)  # the world frame is at the base
LIMITS = WORKCELL.arm.joint_limits().scaled(0.5)  # the carry's
LINK_RADIUS_M = 0.045
# The README demo's second grasp (box1 of P1-C2-A1) after the lift and the base swing: grasped with
# the shoulder turned back over the base, the hand tilted 22 degrees; it holds a box 8.7 cm across
# the jaws, its bottom 3 cm below the TCP.
Q_SWUNG = np.array([-1.24, -3.0, 0.49, 0.63, -1.81, -4.04])
LOAD = box_load_points_tcp(0.087, 0.03)


def _drop_poses() -> list[np.ndarray]:
    box = WORKCELL.cell.box
    T_keep = KIN.tcp_pose(Q_SWUNG)
    T_keep[:3, 3] = [*drop_point(box, 0), box.floor_z_m + 0.30]
    return [T_keep, levelled(T_keep)]


def _clearance_along(q_from: np.ndarray, q_to: np.ndarray) -> float:
    traj = plan_point_to_point(q_from, q_to, LIMITS)
    qs = np.array([traj.position(t) for t in np.linspace(0.0, traj.duration_s, 48)])
    return float(load_clearance_m(qs, KIN, LOAD).min()) - LINK_RADIUS_M


def test_the_nearest_drop_configuration_folds_the_forearm_onto_the_load() -> None:
    q_nearest = KIN.ik_nearest(_drop_poses()[0], Q_SWUNG)
    assert q_nearest is not None
    assert _clearance_along(Q_SWUNG, q_nearest) < 0.0  # the links' surfaces reach into the box


def test_the_chosen_move_keeps_the_links_off_the_load_and_the_hand_up() -> None:
    poses = _drop_poses()
    move = choose_drop_move(KIN, Q_SWUNG, poses, LOAD, LIMITS, LINK_RADIUS_M, 0.02)
    assert move is not None and move.clear and move.rank > 0
    # Checked again, twice as finely as the choice looked.
    assert _clearance_along(Q_SWUNG, move.trajectory.end) >= 0.02 - 0.005
    end = KIN.tcp_pose(move.trajectory.end)
    assert any(np.allclose(end, T, atol=1e-6) for T in poses)
    zs = [
        KIN.tcp_pose(move.trajectory.position(t))[2, 3]
        for t in np.linspace(0, move.trajectory.duration_s, 48)
    ]
    assert min(zs) >= min(KIN.tcp_pose(Q_SWUNG)[2, 3], end[2, 3]) - MAX_DIP_M - 0.005


def test_a_clear_nearest_move_is_kept() -> None:
    # The demo's first grasp (box2) after its swing: the usual shape, elbow up, hand near vertical.
    q_from = np.array([1.56, -0.91, 0.96, -0.93, -2.01, -2.06])
    T_drop = KIN.tcp_pose(q_from)
    T_drop[:3, 3] = [*drop_point(WORKCELL.cell.box, 0), WORKCELL.cell.box.floor_z_m + 0.30]
    move = choose_drop_move(KIN, q_from, [T_drop], LOAD, LIMITS, LINK_RADIUS_M, 0.02)
    assert move is not None and move.clear and move.rank == 0
    assert np.allclose(move.trajectory.end, KIN.ik_nearest(T_drop, q_from))


def test_levelled_points_the_hand_down_and_keeps_the_jaw_axis_heading() -> None:
    T = KIN.tcp_pose(Q_SWUNG)
    L = levelled(T)
    assert np.allclose(L[:3, 2], [0.0, 0.0, -1.0])
    assert np.allclose(L[:3, :3] @ L[:3, :3].T, np.eye(3), atol=1e-12)
    heading = T[:2, 1] / np.linalg.norm(T[:2, 1])
    assert np.allclose(L[:2, 1], heading) and L[2, 1] == pytest.approx(0.0)
    assert np.allclose(L[:3, 3], T[:3, 3])
