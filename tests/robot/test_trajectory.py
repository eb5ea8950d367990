"""Tests for beltgrasp.robot.trajectory: limits respected, minimal time, synchronised joints."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from beltgrasp.robot.trajectory import (
    UR5E_MAX_JOINT_ACCEL_RAD_S2,
    UR5E_MAX_JOINT_SPEED_RAD_S,
    JointLimits,
    JointTrajectory,
    peak_speed_and_accel,
    plan_point_to_point,
    plan_through,
    timed_path,
)

LIMIT_SLACK = 1.01  # finite differences over 10 ms knots may overshoot a limit by at most 1%
BINDING_TOL = 0.02  # the binding joint must come within 2% of its limit (else the motion is slow)

TWO_PI = 2.0 * math.pi
VMAX = UR5E_MAX_JOINT_SPEED_RAD_S
AMAX = UR5E_MAX_JOINT_ACCEL_RAD_S2


def min_time_one_joint(d: float, v: float, a: float) -> float:
    """Closed-form rest-to-rest minimum time for one joint moving ``d`` under limits ``v``, ``a``."""
    return 2.0 * math.sqrt(d / a) if d <= v * v / a else d / v + v / a


def random_pairs(seed: int, n: int, scale: float) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-scale, scale, 6), rng.uniform(-scale, scale, 6)) for _ in range(n)]


def assert_within_limits(traj: JointTrajectory, limits: JointLimits) -> tuple[np.ndarray, np.ndarray]:
    v, a = peak_speed_and_accel(traj)
    assert np.all(v <= LIMIT_SLACK * np.asarray(limits.max_speed_rad_s)), v
    assert np.all(a <= LIMIT_SLACK * np.asarray(limits.max_accel_rad_s2)), a
    return v, a


LIMIT_SETS = {
    "ur5e": JointLimits(),
    "mixed": JointLimits((3.0, 3.0, 3.1, 2.0, 1.0, 0.5), (8.0, 6.0, 10.0, 4.0, 12.0, 3.0)),
    "gentle": JointLimits().scaled(0.3, 0.2),
}


@pytest.mark.parametrize("name", list(LIMIT_SETS))
@pytest.mark.parametrize("scale", [0.2, 3.0])  # mostly triangular profiles, mostly trapezoids
def test_point_to_point_respects_limits_starts_and_ends_at_rest(name: str, scale: float) -> None:
    limits = LIMIT_SETS[name]
    amax = np.asarray(limits.max_accel_rad_s2)
    seed = 10 * list(LIMIT_SETS).index(name) + int(10 * scale)
    for q0, q1 in random_pairs(seed=seed, n=20, scale=scale):
        traj = plan_point_to_point(q0, q1, limits)
        assert_within_limits(traj, limits)
        np.testing.assert_allclose(traj.start, q0, atol=1e-12)
        np.testing.assert_allclose(traj.end, q1, atol=1e-12)
        # At rest at both ends: the first and last 10 ms segments move only as fast as a ramp allows.
        dt = np.diff(traj.times_s)
        assert np.all(dt <= 0.01 + 1e-12)
        first = np.abs(traj.positions_rad[1] - traj.positions_rad[0]) / dt[0]
        last = np.abs(traj.positions_rad[-1] - traj.positions_rad[-2]) / dt[-1]
        assert np.all(first <= LIMIT_SLACK * amax * dt[0])
        assert np.all(last <= LIMIT_SLACK * amax * dt[-1])
        np.testing.assert_array_equal(traj.velocity(traj.duration_s), np.zeros(6))
        np.testing.assert_array_equal(traj.velocity(-0.1), np.zeros(6))
        np.testing.assert_allclose(traj.position(-1.0), q0, atol=0)
        np.testing.assert_allclose(traj.position(traj.duration_s + 1.0), q1, atol=0)


@pytest.mark.parametrize("name", list(LIMIT_SETS))
def test_point_to_point_duration_is_minimal(name: str) -> None:
    limits = LIMIT_SETS[name]
    vmax = np.asarray(limits.max_speed_rad_s)
    amax = np.asarray(limits.max_accel_rad_s2)
    n_trapezoid = n_triangle = 0
    for q0, q1 in random_pairs(seed=11, n=60, scale=2.5) + random_pairs(seed=12, n=30, scale=0.1):
        traj = plan_point_to_point(q0, q1, limits)
        v, a = peak_speed_and_accel(traj)
        d = np.abs(q1 - q0)
        # No joint can be faster than its own rest-to-rest minimum, so neither can the synchronised motion.
        slowest = max(min_time_one_joint(di, vi, ai) for di, vi, ai in zip(d, vmax, amax, strict=True))
        assert traj.duration_s >= slowest - 1e-9
        # The normalised profile is bound by the largest ratios d_i/v_i and d_i/a_i.
        v_ratio, a_ratio = float(np.max(d / vmax)), float(np.max(d / amax))
        speed_joint, accel_joint = int(np.argmax(d / vmax)), int(np.argmax(d / amax))
        if v_ratio * v_ratio > a_ratio:  # trapezoid: cruise at the speed limit of the binding joint
            n_trapezoid += 1
            assert traj.duration_s == pytest.approx(v_ratio + a_ratio / v_ratio, rel=1e-9)
            assert v[speed_joint] >= (1.0 - BINDING_TOL) * vmax[speed_joint]
        else:  # triangle: the accel-binding joint accelerates at its limit and never cruises
            n_triangle += 1
            assert traj.duration_s == pytest.approx(2.0 * math.sqrt(a_ratio), rel=1e-9)
        assert a[accel_joint] >= (1.0 - BINDING_TOL) * amax[accel_joint]
        if len(set(limits.max_speed_rad_s)) == 1 and len(set(limits.max_accel_rad_s2)) == 1:
            # Equal limits on every joint: synchronising costs nothing.
            assert traj.duration_s == pytest.approx(slowest, rel=1e-9)
    assert n_trapezoid > 0 and n_triangle > 0


def test_point_to_point_known_durations() -> None:
    # One joint moving 0.5 rad: triangle, 2·sqrt(0.5/8) = 0.5 s, peak speed 2 rad/s.
    traj = plan_point_to_point(np.zeros(6), [0.5, 0, 0, 0, 0, 0])
    assert traj.duration_s == pytest.approx(0.5, rel=1e-12)
    v, a = peak_speed_and_accel(traj)
    # A 10 ms difference quotient straddling the apex averages away a·dt/2 = 0.04 rad/s.
    assert v[0] == pytest.approx(2.0, abs=8.0 * 0.01 / 2.0 + 1e-9)
    assert a[0] == pytest.approx(8.0, rel=0.01)
    # One joint moving π rad: trapezoid, π/π + π/8 s, cruising at π rad/s.
    traj = plan_point_to_point(np.zeros(6), [0, 0, math.pi, 0, 0, 0])
    assert traj.duration_s == pytest.approx(1.0 + math.pi / 8.0, rel=1e-12)
    v, _ = peak_speed_and_accel(traj)
    assert v[2] == pytest.approx(math.pi, rel=1e-9)


@pytest.mark.parametrize("scale", [0.2, 3.0])
def test_point_to_point_is_synchronised(scale: float) -> None:
    for q0, q1 in random_pairs(seed=21, n=20, scale=scale):
        q1 = q1.copy()
        q1[3] = q0[3]  # a joint that does not move stays put
        traj = plan_point_to_point(q0, q1)
        delta = q1 - q0
        moving = np.abs(delta) > 1e-9
        progress = (traj.positions_rad[:, moving] - q0[moving]) / delta[moving]
        np.testing.assert_allclose(progress, progress[:, :1].repeat(progress.shape[1], axis=1), atol=1e-12)
        assert np.all(np.diff(progress[:, 0]) >= -1e-15)  # monotone: a straight line in joint space
        np.testing.assert_allclose(progress[[0, -1], 0], [0.0, 1.0], atol=1e-12)
        np.testing.assert_array_equal(traj.positions_rad[:, 3], q0[3])


def test_point_to_point_without_motion_is_a_hold() -> None:
    q = np.array([0.1, -1.0, 1.2, 0.0, 0.5, -0.3])
    traj = plan_point_to_point(q, q)
    assert traj.duration_s == 0.0
    np.testing.assert_array_equal(traj.position(0.3), q)


def test_timed_path_stretches_to_respect_limits() -> None:
    limits = JointLimits()
    goal = np.array([3.0, 1.0, -0.5, 0.0, 0.2, 0.0])
    line = np.linspace(np.zeros(6), goal, 20)
    traj = timed_path(line, 0.1, limits)
    assert traj.duration_s > 0.1
    v, a = assert_within_limits(traj, limits)
    # A straight path: the smoothstep bound (peak speed 1.5/T, accel 6/T²) is exact, so T is minimal.
    expected = max(
        1.5 * float(np.max(np.abs(goal) / VMAX)), math.sqrt(6.0 * float(np.max(np.abs(goal) / AMAX)))
    )
    assert traj.duration_s == pytest.approx(expected, rel=1e-9)
    assert max(float(np.max(v / VMAX)), float(np.max(a / AMAX))) >= 1.0 - BINDING_TOL
    np.testing.assert_allclose(traj.start, line[0], atol=1e-12)
    np.testing.assert_allclose(traj.end, line[-1], atol=1e-12)


def test_timed_path_keeps_a_feasible_duration() -> None:
    line = np.linspace(np.zeros(6), np.full(6, 0.3), 10)
    traj = timed_path(line, 4.0)
    assert traj.duration_s == pytest.approx(4.0, abs=1e-12)
    assert_within_limits(traj, JointLimits())


def test_timed_path_on_a_curved_path_respects_limits() -> None:
    # A circle in joint space, 50 knots: the turn at each knot adds acceleration that the
    # straight-line bound misses; the timing must still respect the limits.
    s = np.linspace(0.0, 1.0, 50)
    path = np.zeros((50, 6))
    path[:, 0] = np.cos(TWO_PI * s)
    path[:, 1] = np.sin(TWO_PI * s)
    for limits in LIMIT_SETS.values():
        traj = timed_path(path, 0.1, limits)
        assert_within_limits(traj, limits)
        np.testing.assert_allclose(traj.end, path[-1], atol=1e-12)


def test_then_joins_trajectories() -> None:
    a = np.zeros(6)
    b = np.array([0.5, -0.2, 0.3, 0.0, 0.1, 0.0])
    c = np.array([1.0, 0.4, -0.3, 0.2, 0.1, -0.5])
    first, second = plan_point_to_point(a, b), plan_point_to_point(b, c)
    joined = first.then(second)
    assert joined.duration_s == pytest.approx(first.duration_s + second.duration_s, abs=1e-12)
    assert joined.times_s.shape[0] == first.times_s.shape[0] + second.times_s.shape[0] - 1
    np.testing.assert_allclose(joined.position(first.duration_s), b, atol=1e-12)
    np.testing.assert_allclose(joined.position(first.duration_s + 0.1), second.position(0.1), atol=1e-12)
    np.testing.assert_allclose(joined.end, c, atol=1e-12)
    assert_within_limits(joined, JointLimits())
    # Joining a hold changes nothing.
    assert JointTrajectory.hold(a).then(first).duration_s == first.duration_s
    with pytest.raises(ValueError, match="do not join"):
        first.then(plan_point_to_point(c, a))


def test_plan_through_stops_at_every_waypoint() -> None:
    wps = np.array([[0.0] * 6, [0.5, 0, 0, 0, 0, 0], [0.5, 1.0, 0, 0, 0, 0], [0.0, 1.0, 0.3, 0, 0, 0]])
    traj = plan_through(wps)
    t = 0.0
    for a, b in itertools.pairwise(wps):
        np.testing.assert_allclose(traj.position(t), a, atol=1e-12)
        t += plan_point_to_point(a, b).duration_s
    assert traj.duration_s == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(traj.end, wps[-1], atol=1e-12)


@pytest.mark.parametrize("where", ["start", "goal"])
def test_nan_configuration_raises(where: str) -> None:
    q = np.zeros(6)
    bad = q.copy()
    bad[2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        plan_point_to_point(bad, q) if where == "start" else plan_point_to_point(q, bad)


def test_nan_elsewhere_raises() -> None:
    bad = np.zeros(6)
    bad[4] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        timed_path(np.stack([np.zeros(6), bad, np.ones(6)]), 1.0)
    with pytest.raises(ValueError):
        timed_path(np.stack([np.zeros(6), np.ones(6)]), float("nan"))
    with pytest.raises(ValueError, match="NaN"):
        JointTrajectory.hold(bad)
    with pytest.raises(ValueError, match="NaN"):
        JointTrajectory(np.array([0.0, 1.0]), np.stack([np.zeros(6), bad]))
    with pytest.raises(ValueError, match="NaN"):
        plan_through([np.zeros(6), bad])


def test_trajectory_validates_its_knots() -> None:
    q = np.zeros((3, 6))
    with pytest.raises(ValueError, match="start at 0"):
        JointTrajectory(np.array([0.1, 0.2, 0.3]), q)
    with pytest.raises(ValueError, match="increase strictly"):
        JointTrajectory(np.array([0.0, 0.2, 0.2]), q)
    with pytest.raises(ValueError, match="positions"):
        JointTrajectory(np.array([0.0, 0.1]), q)


def test_joint_limits_reject_speeds_above_pi() -> None:
    with pytest.raises(ValueError, match="180"):
        JointLimits(max_speed_rad_s=(math.pi + 0.01,) * 6)
    with pytest.raises(ValueError, match="180"):
        JointLimits().scaled(1.5)
    JointLimits(max_speed_rad_s=(math.pi,) * 6)  # the limit itself is allowed
    with pytest.raises(ValueError, match="positive"):
        JointLimits(max_accel_rad_s2=(8.0, 8.0, 0.0, 8.0, 8.0, 8.0))
    with pytest.raises(ValueError, match="6 entries"):
        JointLimits(max_speed_rad_s=(1.0,) * 5)


def test_scaled_limits() -> None:
    limits = JointLimits().scaled(0.5)
    np.testing.assert_allclose(limits.max_speed_rad_s, VMAX * 0.5, atol=0)
    np.testing.assert_allclose(limits.max_accel_rad_s2, AMAX * 0.5, atol=0)
    limits = JointLimits().scaled(0.5, 0.25)
    np.testing.assert_allclose(limits.max_accel_rad_s2, AMAX * 0.25, atol=0)


def test_a_hold_with_a_duration_stands_still_for_it() -> None:
    q = np.linspace(-1.0, 1.0, 6)
    stand = JointTrajectory.hold(q, 1.5)
    assert stand.duration_s == 1.5
    for t in (0.0, 0.7, 1.5):
        np.testing.assert_allclose(stand.position(t), q, atol=1e-12)  # interpolation rounds
        np.testing.assert_array_equal(stand.velocity(t), np.zeros(6))
    assert JointTrajectory.hold(q, 0.0).duration_s == 0.0
