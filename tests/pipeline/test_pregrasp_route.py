"""Routes to a pregrasp: leaving late, and going over the clutter when the direct swing hits it.

Real UR5e kinematics and the real motion check, against a tall box sampled as points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform
from beltgrasp.grasping.arm_geometry import hand_at_width, hand_corners_tcp, robot_geometry
from beltgrasp.grasping.motion_check import motion_is_clear
from beltgrasp.grasping.motion_check_config import MotionCheckConfig
from beltgrasp.grasping.static_types import HOME_Q_RAD
from beltgrasp.pipeline.config import ClosedLoopConfig
from beltgrasp.pipeline.pregrasp_route import (
    PregraspRoute,
    RouteConfig,
    candidate_routes,
    hand_lowest_offset_m,
)
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits

GRIPPER = ROBOTIQ_2F140
KIN = UR5eKinematics(T_flange_tcp=GRIPPER.T_flange_tcp)
LIMITS = JointLimits()
WIDTH_M = 0.10
HAND = hand_at_width(GRIPPER, WIDTH_M, ())
CHECK = MotionCheckConfig(hand_margin_m=0.01)
BOX_TOP_M = 0.24

# A 24 cm box on the belt (z = 0), 70 cm out in front of the base.
_xs = np.arange(-0.04, 0.04 + 1e-9, 0.01)
_zs = np.arange(0.0, BOX_TOP_M + 1e-9, 0.01)


def _tall_box() -> np.ndarray:
    X, Y = np.meshgrid(_xs, _xs)
    faces = [np.c_[X.ravel(), Y.ravel(), np.full(X.size, BOX_TOP_M)]]
    for s in (-0.04, 0.04):
        A, Z = np.meshgrid(_xs, _zs)
        faces.append(np.c_[A.ravel(), np.full(A.size, s), Z.ravel()])
        faces.append(np.c_[np.full(A.size, s), A.ravel(), Z.ravel()])
    return np.vstack(faces) + np.array([0.0, 0.7, 0.0])


BOX = _tall_box()
# A side pregrasp at mid-height in front of the box, the approach along +y (away from the base).
R_SIDE = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
T_PRE = make_transform(R_SIDE, [0.0, 0.7 - 0.04 - 0.12, 0.12])
# The arm looking straight down from above the box's far corner (as after a local view).
Q_START = KIN.ik_nearest(make_transform(np.diag([1.0, -1.0, -1.0]), [-0.15, 0.7, 0.35]), np.array(HOME_Q_RAD))
Q_PRE = KIN.ik_nearest(T_PRE, Q_START)
LOWEST_M = hand_lowest_offset_m(hand_corners_tcp(HAND), R_SIDE)


ON = RouteConfig(max_wait_s=1.0, over=True)  # both off by default


def _routes(
    now_s: float = 0.0, approach_s: float = 6.0, cfg: RouteConfig | None = None
) -> list[PregraspRoute]:
    assert Q_START is not None and Q_PRE is not None
    return list(
        candidate_routes(
            KIN, LIMITS, Q_START, Q_PRE, T_PRE, now_s, approach_s, LOWEST_M, BOX_TOP_M, cfg or ON
        )
    )


def _clear(route: PregraspRoute, now_s: float = 0.0, until_s: float = 6.0) -> bool:
    check = motion_is_clear(
        route.trajectory(now_s, until_s), KIN, GRIPPER, WIDTH_M, lambda t: BOX, now_s, CHECK
    )
    return bool(check.clear)


def test_the_route_over_clears_a_tall_box_that_the_direct_swing_hits() -> None:
    direct, over = _routes()
    assert (direct.via, over.via) == ("direct", "over")
    assert not _clear(direct)
    assert _clear(over)
    # Above the pregrasp, the hand's lowest corner (posed by forward kinematics) clears the box's top
    # by the configured clearance, within a millimetre.
    swing, descent = over.legs
    _, T_tcp, corners = robot_geometry(swing.end[None], KIN, HAND)
    assert corners[0, :, 2].min() == pytest.approx(BOX_TOP_M + RouteConfig().over_clearance_m, abs=1e-3)
    np.testing.assert_allclose(T_tcp[0, :2, 3], T_PRE[:2, 3], atol=1e-4)
    # The descent is a straight vertical line that ends at the pregrasp and never goes back up.
    t = np.linspace(0.0, descent.duration_s, 60)
    tcp = np.array([KIN.tcp_pose(descent.position(s))[:3, 3] for s in t])
    assert np.abs(tcp[:, :2] - T_PRE[:2, 3]).max() < 2e-3
    assert np.all(np.diff(tcp[:, 2]) <= 1e-4)
    np.testing.assert_allclose(KIN.tcp_pose(over.end), T_PRE, atol=1e-3)


def test_a_route_leaves_late_to_arrive_the_configured_wait_before_the_approach() -> None:
    cfg = RouteConfig(max_wait_s=0.8, over=True)
    for route in _routes(now_s=10.0, approach_s=16.0, cfg=cfg):
        assert route.depart_s == pytest.approx(16.0 - 0.8 - route.motion_s)
        traj = route.trajectory(10.0, 16.0)
        assert traj.duration_s == pytest.approx(6.0)
        # Still until it leaves, moving after, at the pregrasp for the last 0.8 s.
        stand = route.depart_s - 10.0
        np.testing.assert_allclose(traj.position(0.5 * stand), Q_START, atol=1e-9)
        assert np.abs(traj.position(stand + 0.5 * route.motion_s) - Q_START).max() > 0.05
        np.testing.assert_allclose(traj.position(6.0 - 0.4), route.end, atol=1e-9)


def test_a_route_leaves_at_once_when_there_is_no_time_to_stand() -> None:
    for route in _routes(now_s=10.0, approach_s=10.5):
        assert route.depart_s == 10.0
        assert route.trajectory(10.0, 10.5).duration_s == pytest.approx(route.motion_s)


def test_by_default_the_arm_leaves_at_once_and_swings_directly_as_the_paper_does() -> None:
    routes = _routes(now_s=10.0, approach_s=16.0, cfg=RouteConfig())
    assert [(r.via, r.depart_s) for r in routes] == [("direct", 10.0)]
    for route in _routes(now_s=10.0, approach_s=16.0, cfg=RouteConfig(max_wait_s=math.inf, over=True)):
        assert route.depart_s == 10.0


def test_no_route_over_a_pregrasp_already_above_the_clutter_or_when_switched_off() -> None:
    assert Q_START is not None and Q_PRE is not None
    low_clutter = list(
        candidate_routes(KIN, LIMITS, Q_START, Q_PRE, T_PRE, 0.0, 6.0, LOWEST_M, 0.02, RouteConfig())
    )
    assert [r.via for r in low_clutter] == ["direct"]
    assert [r.via for r in _routes(cfg=RouteConfig(max_wait_s=1.0, over=False))] == ["direct"]


def test_bad_route_settings_are_refused_with_the_reason() -> None:
    with pytest.raises(ValueError, match="max_wait_s"):
        RouteConfig(max_wait_s=0.0)
    with pytest.raises(ValueError, match="descent_speed_m_s"):
        RouteConfig(descent_speed_m_s=-1.0)
    with pytest.raises(ValueError, match="observe_window_s"):
        ClosedLoopConfig(observe_window_s=0.5, route=RouteConfig(max_wait_s=0.3))
    with pytest.raises(ValueError, match="step_up_m"):
        RouteConfig(step_up_m=-0.01)
