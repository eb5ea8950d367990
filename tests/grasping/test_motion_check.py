"""Motion check of joint trajectories against synthetic clutter: columns and boxes sampled as points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import translation
from beltgrasp.grasping.arm_geometry import ARM_LINKS, arm_capsules
from beltgrasp.grasping.motion_check import MotionCheck, motion_is_clear
from beltgrasp.grasping.motion_check_config import LINK_NAMES, MotionCheckConfig
from beltgrasp.grasping.motion_samples import sample_times
from beltgrasp.grasping.static_types import HOME_Q_RAD
from beltgrasp.robot.cartesian import linear_path
from beltgrasp.robot.gripper import ROBOTIQ_2F140, Box
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point

GRIPPER = ROBOTIQ_2F140
KIN = UR5eKinematics(T_flange_tcp=GRIPPER.T_flange_tcp)
HOME = np.array(HOME_Q_RAD)
CFG = MotionCheckConfig()
# At HOME the forearm is level at z = 0.5875 m, pointing along +y; the pan swings it ±0.8 rad.
PAN = np.array([0.8, 0.0, 0.0, 0.0, 0.0, 0.0])
SWING = plan_point_to_point(HOME - PAN, HOME + PAN)  # 0.90 s


def column(x: float, y: float, radius_m: float = 0.02, height_m: float = 0.7) -> np.ndarray:
    """Points (n, 3) on a vertical cylinder standing on the belt: 12 around, every centimetre up."""
    th, z = np.meshgrid(np.linspace(0.0, 2.0 * math.pi, 13)[:-1], np.arange(0.0, height_m + 1e-9, 0.01))
    return np.c_[x + radius_m * np.cos(th.ravel()), y + radius_m * np.sin(th.ravel()), z.ravel()]


def box_faces(center_xy: tuple[float, float], size: tuple[float, float, float], step: float) -> np.ndarray:
    """Points (n, 3) on the top and the four sides of a box standing on the belt, ``step`` apart."""
    sx, sy, sz = size
    xs = np.arange(-sx / 2, sx / 2 + 1e-9, step)
    ys = np.arange(-sy / 2, sy / 2 + 1e-9, step)
    zs = np.arange(0.0, sz + 1e-9, step)
    X, Y = np.meshgrid(xs, ys)
    pts = [np.c_[X.ravel(), Y.ravel(), np.full(X.size, sz)]]
    for s in (-1.0, 1.0):
        X, Z = np.meshgrid(xs, zs)
        pts.append(np.c_[X.ravel(), np.full(X.size, s * sy / 2), Z.ravel()])
        Y, Z = np.meshgrid(ys, zs)
        pts.append(np.c_[np.full(Y.size, s * sx / 2), Y.ravel(), Z.ravel()])
    return np.vstack(pts) + np.array([center_xy[0], center_xy[1], 0.0])


def segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (n,) of points (n, 3) to one segment a-b (3,)."""
    u = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + u[:, None] * (b - a)), axis=1)


# --- the forearm through a column ---------------------------------------------------------------------


def test_forearm_through_a_tall_column_is_not_clear_and_reports_link_and_time() -> None:
    col = column(0.0, 0.25)  # under the forearm's middle at HOME, the swing's midpoint
    res = motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: col, start_time_s=10.0)
    assert not res.clear
    assert (res.hit_link, res.hit_obstacle, res.hit_box) == ("forearm", "clutter", None)
    assert res.hit_point_world is not None and res.min_clearance_link == "forearm"
    # The reported time is the first sample at which the forearm's capsule reaches the column,
    # checked by brute force on the capsule: at it within the radius, one sample earlier not.
    assert res.hit_time_s is not None and 10.0 < res.hit_time_s < 10.0 + SWING.duration_s / 2
    k = int(np.flatnonzero(res.sample_times_s == res.hit_time_s)[0])
    for t, inside in ((res.sample_times_s[k], True), (res.sample_times_s[k - 1], False)):
        a, b = arm_capsules(SWING.position(t - 10.0)[None], KIN)["forearm"]
        assert (segment_distance(col, a[0], b[0]).min() < CFG.link_radius_m) == inside
    # Halfway the forearm's axis passes through the column: its points come within millimetres of
    # the axis, nearly a whole radius inside the capsule.
    assert res.min_clearance_m == pytest.approx(-CFG.link_radius_m, abs=0.01)


def test_same_swing_with_the_column_moved_away_is_clear() -> None:
    col = column(0.0, -0.25)  # behind the robot, where no link goes
    res = motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: col)
    assert res.clear and res.hit_time_s is None and res.hit_link is None
    assert math.isinf(res.min_clearance_m) or res.min_clearance_m > 0.0


def test_points_are_taken_where_they_are_at_each_sample_time() -> None:
    # A column on the belt at 10 cm/s, 20 cm upstream of the forearm's path at world time 0.
    start = column(-0.2, 0.25)
    v_m_s = np.array([0.1, 0.0, 0.0])
    asked: list[float] = []

    def points_at(t_s: float) -> np.ndarray:
        asked.append(t_s)
        return start + v_m_s * t_s

    # Started at t = 2 s, the swing meets the column on the path (it arrived there at 2 s); the
    # check stops asking after the block of samples with the hit.
    hit = motion_is_clear(SWING, KIN, GRIPPER, 0.08, points_at, start_time_s=2.0)
    assert not hit.clear and hit.hit_link == "forearm"
    assert asked[0] == pytest.approx(2.0, abs=1e-12) and asked[-1] > hit.hit_time_s
    np.testing.assert_allclose(asked, hit.sample_times_s[: len(asked)], atol=1e-12)
    # Started at t = 8 s, the column has passed 40 cm downstream by the time the arm swings there.
    asked.clear()
    clear = motion_is_clear(SWING, KIN, GRIPPER, 0.08, points_at, start_time_s=8.0)
    assert clear.clear
    np.testing.assert_allclose(asked, clear.sample_times_s, atol=1e-12)  # every sample, in world time
    assert asked[0] == pytest.approx(8.0, abs=1e-12) and asked[-1] == pytest.approx(8.0 + SWING.duration_s)


def test_only_the_configured_links_are_checked() -> None:
    col = column(0.0, 0.25)
    hand_only = MotionCheckConfig(links=("hand",))
    assert motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: col, config=hand_only).clear
    no_forearm = MotionCheckConfig(links=tuple(n for n in LINK_NAMES if n != "forearm"))
    assert motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: col, config=no_forearm).clear


# --- the approach into a grasp ----------------------------------------------------------------------


def top_grasp(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]).T
    T[:3, 3] = (x, y, z)
    return T


T_GRASP = top_grasp(0.0, 0.5, 0.03)  # mid-height on a 6 cm cube on the belt
T_PRE = T_GRASP @ translation([0.0, 0.0, -0.08])
Q_PRE = KIN.ik_nearest(T_PRE, HOME)
assert Q_PRE is not None
APPROACH = linear_path(KIN, Q_PRE, T_GRASP, 0.5)
CUBE = box_faces((0.0, 0.5), (0.06, 0.06, 0.06), 0.004)


def test_approach_with_a_neighbour_under_a_finger_hits_with_the_hand() -> None:
    # Finger 0 at an 8 cm opening spans y 0.540-0.558; a 5 cm tall box stands at y 0.545-0.585.
    neighbour = box_faces((0.0, 0.565), (0.04, 0.04, 0.05), 0.004)
    res = motion_is_clear(APPROACH, KIN, GRIPPER, 0.08, lambda t: neighbour, target_points_at=lambda t: CUBE)
    assert not res.clear and res.hit_link == "hand" and res.hit_box in ("finger0", "pad0")
    assert res.hit_obstacle == "clutter"
    assert res.hit_time_s is not None and 0.0 < res.hit_time_s < APPROACH.duration_s
    moved = box_faces((0.0, 0.595), (0.04, 0.04, 0.05), 0.004)  # 3 cm further: clear
    assert motion_is_clear(
        APPROACH, KIN, GRIPPER, 0.08, lambda t: moved, target_points_at=lambda t: CUBE
    ).clear


def test_target_points_are_checked_against_the_hand_without_its_margin() -> None:
    # Opened to 6.8 cm the pads pass 4 mm from the cube's flanks: inside the 5 mm hand margin.
    as_clutter = motion_is_clear(APPROACH, KIN, GRIPPER, 0.068, lambda t: CUBE)
    assert not as_clutter.clear and as_clutter.hit_link == "hand" and as_clutter.hit_obstacle == "clutter"
    as_target = motion_is_clear(
        APPROACH, KIN, GRIPPER, 0.068, lambda t: np.zeros((0, 3)), target_points_at=lambda t: CUBE
    )
    assert as_target.clear
    # The pads' 4 mm gap, to the microns by which joint interpolation strays from the line.
    assert as_target.min_clearance_m == pytest.approx(0.004, abs=5e-5)
    # Opened to 5.8 cm the pads land on the cube: a hit even for the target.
    closed = motion_is_clear(
        APPROACH, KIN, GRIPPER, 0.058, lambda t: np.zeros((0, 3)), target_points_at=lambda t: CUBE
    )
    assert (
        not closed.clear
        and closed.hit_obstacle == "target"
        and closed.hit_box in ("pad0", "pad1", "finger0", "finger1")
    )


def test_hand_into_the_belt_is_not_clear_with_a_belt() -> None:
    low = linear_path(KIN, Q_PRE, top_grasp(0.0, 0.5, 0.01), 0.5)  # fingertips 1.25 cm under the top
    none = lambda t: np.zeros((0, 3))  # noqa: E731
    res = motion_is_clear(low, KIN, GRIPPER, 0.08, none, belt=BeltConfig())
    assert not res.clear and (res.hit_link, res.hit_obstacle) == ("hand", "belt")
    assert res.hit_point_world is None
    assert motion_is_clear(low, KIN, GRIPPER, 0.08, none).clear
    assert motion_is_clear(APPROACH, KIN, GRIPPER, 0.08, none, belt=BeltConfig()).clear


def test_flange_boxes_count_as_the_hand() -> None:
    housing = Box("camera_housing", translation([0.075, 0.0, 0.111]), np.array([0.0125, 0.045, 0.0125]))
    # A few points where the housing ends up at the grasp (3.75 cm beside the palm).
    centre = (KIN.flange_pose(APPROACH.end) @ np.array([0.075, 0.0, 0.111, 1.0]))[:3]
    pts = centre + np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, -0.01, 0.0]])
    assert motion_is_clear(APPROACH, KIN, GRIPPER, 0.08, lambda t: pts).clear
    res = motion_is_clear(APPROACH, KIN, GRIPPER, 0.08, lambda t: pts, flange_boxes=[housing])
    assert not res.clear and (res.hit_link, res.hit_box) == ("hand", "camera_housing")


# --- agreement with brute force, sampling, speed ------------------------------------------------------


def brute_force(
    traj: JointTrajectory, width_m: float, points: np.ndarray, times_s: np.ndarray, cfg: MotionCheckConfig
) -> np.ndarray:
    """Clearance (S, L) of every link (:data:`LINK_NAMES`) at every sample: all points, no culling.

    The hand is posed by the IK library's FK (``tcp_pose``) and built from ``collision_boxes``,
    not from the module's own hand geometry.
    """
    boxes = GRIPPER.collision_boxes(width_m)
    out = np.full((len(times_s), len(LINK_NAMES)), np.inf)
    for s, t in enumerate(times_s):
        q = traj.position(t)
        for name, (a, b) in arm_capsules(q[None], KIN).items():
            r = cfg.upper_arm_radius_m if name in ("upper_arm", "elbow") else cfg.link_radius_m
            out[s, LINK_NAMES.index(name)] = segment_distance(points, a[0], b[0]).min() - r
        T = KIN.tcp_pose(q)
        p_tcp = (points - T[:3, 3]) @ T[:3, :3]
        for box in boxes:
            d = np.abs(p_tcp - box.T_parent_box[:3, 3]) - box.half_extents_m
            sd = np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)
            out[s, -1] = min(out[s, -1], sd.min() - cfg.hand_margin_m)
    return out


FULL = MotionCheckConfig(stop_at_first_hit=False)


def test_agrees_with_brute_force_on_random_motions_and_clutter() -> None:
    rng = np.random.default_rng(3)
    outcomes = set()
    for _ in range(10):
        q0 = HOME + rng.uniform(-0.5, 0.5, 6)
        traj = plan_point_to_point(q0, q0 + rng.uniform(-0.8, 0.8, 6))
        # An 8 cm cube of clutter 10-40 cm from the middle of a link, halfway through the move.
        caps = arm_capsules(traj.position(traj.duration_s / 2)[None], KIN)
        a, b = caps[ARM_LINKS[rng.integers(2, 6)]]
        d = rng.normal(size=3)
        centre = (a[0] + b[0]) / 2 + rng.uniform(0.1, 0.4) * d / np.linalg.norm(d)
        pts = centre + rng.uniform(-0.04, 0.04, (300, 3))
        res = motion_is_clear(traj, KIN, GRIPPER, 0.08, lambda t, pts=pts: pts, config=FULL)
        ref = brute_force(traj, 0.08, pts, res.sample_times_s, FULL)
        per_sample = ref.min(axis=1)
        assert res.clear == bool(np.all(per_sample >= 0.0))
        outcomes.add(res.clear)
        if not res.clear:
            k = int(np.flatnonzero(per_sample < 0.0)[0])
            assert res.hit_time_s == res.sample_times_s[k]
            assert res.hit_link is not None
            assert ref[k, LINK_NAMES.index(res.hit_link)] == pytest.approx(per_sample[k], abs=1e-9)
            # Stopping early (the default) finds the same first hit, from fewer samples.
            fast = motion_is_clear(traj, KIN, GRIPPER, 0.08, lambda t, pts=pts: pts)
            assert (fast.hit_time_s, fast.hit_link, fast.hit_box) == (
                res.hit_time_s,
                res.hit_link,
                res.hit_box,
            )
            assert fast.min_clearance_m >= res.min_clearance_m
        # Exact within the horizon; beyond it, never below the true clearance.
        assert res.min_clearance_m >= ref.min() - 1e-9
        if ref.min() < FULL.clearance_horizon_m:
            assert res.min_clearance_m == pytest.approx(ref.min(), abs=1e-9)
            assert res.min_clearance_link is not None
            assert ref[:, LINK_NAMES.index(res.min_clearance_link)].min() == pytest.approx(
                ref.min(), abs=1e-9
            )
    assert outcomes == {True, False}  # the cases cover both


def test_samples_keep_joint_point_and_time_steps() -> None:
    traj = plan_point_to_point(HOME - PAN, HOME + PAN + [0.0, 0.3, -0.3, 0.4, 0.0, 1.5])
    t = sample_times(traj, KIN, GRIPPER, 0.08, CFG)
    assert t[0] == 0.0 and t[-1] == pytest.approx(traj.duration_s, abs=1e-12) and np.all(np.diff(t) > 0)
    assert np.diff(t).max() <= CFG.max_time_step_s + 1e-12
    q = np.array([traj.position(ti) for ti in t])
    assert np.abs(np.diff(q, axis=0)).max() <= CFG.max_joint_step_rad + 1e-9
    # The fingertips move farthest (the wrist turns 1.5 rad); each step is kept within 5% of 1 cm.
    tips = np.array([KIN.tcp_pose(qi) @ [0.0, 0.077, GRIPPER.fingertip_z_m, 1.0] for qi in q])[:, :3]
    assert np.linalg.norm(np.diff(tips, axis=0), axis=1).max() <= 1.05 * CFG.max_point_step_m


def test_a_two_second_move_skimming_2000_moving_points_is_stopped_by_the_hand() -> None:
    # Its latency is measured in benchmarks/bench_motion_check.py ("skim"), not timed here.
    slow = JointLimits().scaled(0.35)
    traj = plan_point_to_point(HOME - PAN, HOME + PAN + [0.0, 0.2, -0.2, 0.3, 0.0, 1.0], slow)
    assert 1.5 < traj.duration_s < 2.5
    rng = np.random.default_rng(1)
    # 2000 points filling the belt under the hand's path (the hand skims them), moving at 11 cm/s.
    pts = np.c_[rng.uniform(-0.3, 0.3, 2000), rng.uniform(0.3, 0.7, 2000), rng.uniform(0.0, 0.25, 2000)]
    v_m_s = np.array([0.11, 0.0, 0.0])
    res = motion_is_clear(traj, KIN, GRIPPER, 0.08, lambda t: pts + v_m_s * t, belt=BeltConfig())
    assert isinstance(res, MotionCheck) and not res.clear and res.hit_link == "hand"
    # 5 cm lower, the same points pass under the hand: every sample is checked and the move is clear.
    low = motion_is_clear(
        traj, KIN, GRIPPER, 0.08, lambda t: pts + v_m_s * t - [0, 0, 0.05], belt=BeltConfig()
    )
    assert low.clear


def test_bad_config_and_input_raise() -> None:
    with pytest.raises(ConfigError, match="max_joint_step_rad"):
        MotionCheckConfig(max_joint_step_rad=0.0)
    with pytest.raises(ConfigError, match="links"):
        MotionCheckConfig(links=("forearm", "gripper"))
    with pytest.raises(ConfigError, match="hand_margin_m"):
        MotionCheckConfig(hand_margin_m=-0.001)
    with pytest.raises(InputDataError, match="NaN"):
        motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(InputDataError, match=r"\(n, 3\)"):
        motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: np.zeros((5, 2)))
    # Point counts may change between calls (padding is not mistaken for points).
    seq = iter([column(0.0, -0.25)] + [column(0.0, -0.25)[:10]] * 1000)
    assert motion_is_clear(SWING, KIN, GRIPPER, 0.08, lambda t: next(seq)).clear


def test_arm_capsules_follow_the_ur5e() -> None:
    caps = arm_capsules(HOME[None], KIN)
    # At HOME: upper arm up 13.8 cm beside the DH line, the elbow across, the forearm level along +y.
    np.testing.assert_allclose(caps["upper_arm"][0][0], [-0.138, 0.0, 0.1625], atol=1e-9)
    np.testing.assert_allclose(caps["upper_arm"][1][0], [-0.138, 0.0, 0.5875], atol=1e-9)
    np.testing.assert_allclose(caps["forearm"][1][0], [0.0, 0.3922, 0.5875], atol=1e-9)
    # The last capsule ends at the flange, wherever the base is.
    rng = np.random.default_rng(0)
    T_world_base = translation([0.1, -0.2, 0.05])
    kin = UR5eKinematics(T_flange_tcp=GRIPPER.T_flange_tcp, T_world_base=T_world_base)
    q = rng.uniform(-math.pi, math.pi, (5, 6))
    ends = arm_capsules(q, kin)["wrist3"][1]
    np.testing.assert_allclose(ends, [kin.flange_pose(qi)[:3, 3] for qi in q], atol=1e-9)
