"""The distance from the arm's links to the object its hand holds, against the links' own geometry."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import invert
from beltgrasp.grasping.arm_geometry import arm_capsules, segment_distance
from beltgrasp.grasping.load_clearance import box_load_points_tcp, load_clearance_m
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics

KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
# The README demo's second grasp after its base swing (shoulder turned back over the base), and a
# usual top-down pose.
Q = np.array([[-1.24, -3.0, 0.49, 0.63, -1.81, -4.04], [0.0, -1.9, 1.9, -1.57, -1.57, 0.0]])


def _in_tcp(points_world: np.ndarray, q: np.ndarray) -> np.ndarray:
    T = invert(KIN.tcp_pose(q))
    return points_world @ T[:3, :3].T + T[:3, 3]


@pytest.mark.parametrize("s", [0, 1])
def test_a_load_point_on_the_forearms_axis_is_at_zero_and_one_beside_it_at_its_offset(s: int) -> None:
    # 2 cm beside the forearm's middle: no other link's axis is nearer.
    a, b = (p[0] for p in arm_capsules(Q[s : s + 1], KIN)["forearm"])
    middle = (a + b) / 2.0
    side = np.cross(b - a, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    on_axis = _in_tcp(middle[None], Q[s])
    beside = _in_tcp((middle + 0.02 * side)[None], Q[s])
    assert load_clearance_m(Q[s], KIN, on_axis)[0] == pytest.approx(0.0, abs=1e-9)
    assert load_clearance_m(Q[s], KIN, beside)[0] == pytest.approx(0.02, abs=1e-9)


def test_the_clearance_is_the_least_distance_over_every_link_and_point() -> None:
    load = box_load_points_tcp(0.087, 0.05)
    got = load_clearance_m(Q, KIN, load)
    capsules = arm_capsules(Q, KIN)
    for s, q in enumerate(Q):
        T = KIN.tcp_pose(q)
        world = load @ T[:3, :3].T + T[:3, 3]
        brute = min(
            float(
                segment_distance(world, np.tile(a[s], (len(world), 1)), np.tile(b[s], (len(world), 1))).min()
            )
            for a, b in capsules.values()
        )
        assert got[s] == pytest.approx(brute, abs=1e-12)
    # The shoulder-back pose holds its load near the upper arm; the top-down pose far from every link.
    assert got[0] < 0.15 < got[1]


def test_the_stand_in_box_spans_the_opening_and_hangs_to_its_depth() -> None:
    load = box_load_points_tcp(0.08, 0.05)
    assert load[:, 0].min() == pytest.approx(-0.04) and load[:, 1].max() == pytest.approx(0.04)
    assert load[:, 2].min() == pytest.approx(0.0) and load[:, 2].max() == pytest.approx(0.05)
