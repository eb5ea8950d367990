"""The IK branch of a grasp keeps the arm's links off the clutter (kinematics only)."""

from __future__ import annotations

import numpy as np

from beltgrasp.cell import Cell
from beltgrasp.grasping.arm_geometry import arm_capsules
from beltgrasp.grasping.reachability import solve_ik
from beltgrasp.grasping.static_types import StaticPlannerConfig
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics

KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
BELT = Cell().belt
CFG = StaticPlannerConfig()
# The README demo's second grasp (box1 of P1-C2-A1): far downstream, nearest the configuration the
# arm came from, the shoulder is turned back over the base.
T_GRASP = KIN.tcp_pose(np.array([1.549, -3.392, 0.839, 0.672, -1.808, -4.054]))
Q_REF = np.array([1.549, -3.392, 0.839, 0.672, -1.808, -4.054])


def test_without_clutter_the_nearest_branch_is_the_one_with_the_shoulder_turned_back() -> None:
    q, reachable, free = solve_ik(T_GRASP[None], KIN, Q_REF, CFG, belt=BELT)
    assert reachable[0] and free[0]
    assert np.allclose(q[0], Q_REF, atol=1e-6)


def test_a_neighbour_where_the_elbow_passes_rules_that_branch_out() -> None:
    a, b = (p[0] for p in arm_capsules(Q_REF[None], KIN)["elbow"])
    # A 2 cm cube of points centred 4.5 cm beside the elbow's axis (within its radius and the margin).
    side = np.cross(b - a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    centre = (a + b) / 2.0 + 0.045 * side
    cloud = centre + np.random.default_rng(0).uniform(-0.01, 0.01, (200, 3))
    q, _, free = solve_ik(T_GRASP[None], KIN, Q_REF, CFG, belt=BELT, clutter_points_world=cloud)
    assert not np.allclose(q[0], Q_REF, atol=1e-3)  # NaN when no branch is left
    if free[0]:  # another branch clears both the belt and the neighbour
        a2, b2 = (p[0] for p in arm_capsules(q[:1], KIN)["elbow"])
        assert np.linalg.norm((a2 + b2) / 2.0 - centre) > 0.05
    # Moved 30 cm up and away, the same points leave the branch as it was.
    far = cloud + np.array([0.0, 0.0, 0.3]) + 0.3 * side
    q, _, free = solve_ik(T_GRASP[None], KIN, Q_REF, CFG, belt=BELT, clutter_points_world=far)
    assert free[0] and np.allclose(q[0], Q_REF, atol=1e-6)


def test_the_target_under_the_hand_does_not_rule_out_a_top_down_branch() -> None:
    # A usual top-down grasp over the belt, a 10 cm tall object under the TCP.
    q_top = np.array([1.2, -1.2, 1.6, -1.97, -1.57, 0.0])
    T = KIN.tcp_pose(q_top)
    under = T[:3, 3] + np.random.default_rng(1).uniform([-0.04, -0.04, -0.10], [0.04, 0.04, 0.0], (300, 3))
    q, _, free = solve_ik(T[None], KIN, q_top, CFG, belt=BELT, clutter_points_world=under)
    assert free[0] and np.allclose(q[0], q_top, atol=1e-6)
