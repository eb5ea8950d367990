"""Joint trajectories within the UR5e's speed and acceleration limits.

A :class:`JointTrajectory` is a densely sampled joint path: knot times and joint positions,
linearly interpolated between knots. Point-to-point motions are synchronised trapezoidal velocity
profiles (every joint starts and stops together, the slowest joint sets the duration); Cartesian
segments are IK samples along a timed path. Its duration is the motion time charged on the world clock.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

UR5E_MAX_JOINT_SPEED_RAD_S = np.full(6, math.pi)
"""The UR5e's joint speed limit: 180°/s on every joint (datasheet)."""

UR5E_MAX_JOINT_ACCEL_RAD_S2 = np.full(6, 8.0)
"""Acceleration we allow the UR5e (the controller permits more; this keeps motions smooth)."""


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits used when timing a motion.

    Attributes:
        max_speed_rad_s: speed limit per joint (6,), rad/s.
        max_accel_rad_s2: acceleration limit per joint (6,), rad/s².
    """

    max_speed_rad_s: tuple[float, ...] = tuple(UR5E_MAX_JOINT_SPEED_RAD_S)
    max_accel_rad_s2: tuple[float, ...] = tuple(UR5E_MAX_JOINT_ACCEL_RAD_S2)

    def __post_init__(self) -> None:
        if len(self.max_speed_rad_s) != 6 or len(self.max_accel_rad_s2) != 6:
            raise ValueError("joint limits need 6 entries each")
        if min(self.max_speed_rad_s) <= 0 or min(self.max_accel_rad_s2) <= 0:
            raise ValueError("joint limits must be positive")
        if max(self.max_speed_rad_s) > math.pi + 1e-9:
            raise ValueError("max_speed_rad_s exceeds the UR5e's 180°/s joint speed limit")

    def scaled(self, speed_fraction: float, accel_fraction: float | None = None) -> JointLimits:
        """Limits scaled down (fractions in (0, 1]), e.g. for a gentle carry motion."""
        a = speed_fraction if accel_fraction is None else accel_fraction
        return JointLimits(
            tuple(v * speed_fraction for v in self.max_speed_rad_s),
            tuple(x * a for x in self.max_accel_rad_s2),
        )


@dataclass(frozen=True, eq=False)
class JointTrajectory:
    """A timed joint path.

    Attributes:
        times_s: knot times (n,), seconds from the trajectory's start, strictly increasing, first 0.
        positions_rad: joint positions (n, 6) at the knots.
    """

    times_s: NDArray[np.float64]
    positions_rad: NDArray[np.float64]

    def __post_init__(self) -> None:
        t = np.asarray(self.times_s, dtype=float)
        q = np.asarray(self.positions_rad, dtype=float)
        if t.ndim != 1 or q.shape != (t.shape[0], 6) or t.shape[0] < 1:
            raise ValueError(f"need times (n,) and positions (n, 6), got {t.shape} and {q.shape}")
        if not np.all(np.isfinite(q)) or not np.all(np.isfinite(t)):
            raise ValueError("trajectory contains NaN or infinite values")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0.0):
            raise ValueError("knot times must start at 0 and increase strictly")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "positions_rad", q)

    @property
    def duration_s(self) -> float:
        """Motion time, seconds."""
        return float(self.times_s[-1])

    @property
    def start(self) -> NDArray[np.float64]:
        """First configuration (6,)."""
        return self.positions_rad[0]

    @property
    def end(self) -> NDArray[np.float64]:
        """Last configuration (6,)."""
        return self.positions_rad[-1]

    def position(self, t_s: float) -> NDArray[np.float64]:
        """Joint positions (6,) at time ``t_s`` (held at the ends outside [0, duration])."""
        t = float(np.clip(t_s, 0.0, self.duration_s))
        if self.times_s.shape[0] == 1:
            return self.positions_rad[0].copy()
        i = int(np.clip(np.searchsorted(self.times_s, t, side="right") - 1, 0, len(self.times_s) - 2))
        t0, t1 = self.times_s[i], self.times_s[i + 1]
        s = (t - t0) / (t1 - t0)
        return (1.0 - s) * self.positions_rad[i] + s * self.positions_rad[i + 1]

    def velocity(self, t_s: float) -> NDArray[np.float64]:
        """Joint velocities (6,) at time ``t_s`` (zero outside the motion)."""
        if self.times_s.shape[0] == 1 or t_s < 0.0 or t_s >= self.duration_s:
            return np.zeros(6)
        i = int(np.clip(np.searchsorted(self.times_s, t_s, side="right") - 1, 0, len(self.times_s) - 2))
        return (self.positions_rad[i + 1] - self.positions_rad[i]) / (self.times_s[i + 1] - self.times_s[i])

    def then(self, other: JointTrajectory) -> JointTrajectory:
        """This trajectory followed by ``other`` (which must start where this one ends)."""
        if np.max(np.abs(other.start - self.end)) > 1e-6:
            raise ValueError("trajectories do not join: the second must start where the first ends")
        times = np.concatenate([self.times_s, self.duration_s + other.times_s[1:]])
        return JointTrajectory(times, np.vstack([self.positions_rad, other.positions_rad[1:]]))

    @staticmethod
    def hold(q_rad: ArrayLike, duration_s: float = 0.0) -> JointTrajectory:
        """A trajectory that stays at ``q_rad`` (6,) for ``duration_s`` (zero-length when not
        positive)."""
        q = np.asarray(q_rad, dtype=float).reshape(1, 6)
        if duration_s > 0.0:
            return JointTrajectory(np.array([0.0, duration_s]), np.vstack([q, q]))
        return JointTrajectory(np.zeros(1), q)


def _trapezoid_duration(distance: float, v_max: float, a_max: float) -> float:
    """Shortest time to travel ``distance`` from rest to rest under speed and acceleration limits."""
    if distance <= 0.0:
        return 0.0
    if distance <= v_max * v_max / a_max:  # never reaches v_max: triangular profile
        return 2.0 * math.sqrt(distance / a_max)
    return distance / v_max + v_max / a_max


def _trapezoid_fraction(t: NDArray[np.float64], duration: float, accel_time: float) -> NDArray[np.float64]:
    """Normalised path fraction s(t) in [0, 1] of a trapezoidal profile with the given ramp time."""
    T, ta = duration, accel_time
    v = 1.0 / (T - ta)  # peak normalised speed so that the area under the profile is 1
    a = v / ta
    s = np.where(
        t < ta,
        0.5 * a * t * t,
        np.where(t < T - ta, 0.5 * a * ta * ta + v * (t - ta), 1.0 - 0.5 * a * (T - t) ** 2),
    )
    return np.clip(s, 0.0, 1.0)


def plan_point_to_point(
    q_start_rad: ArrayLike,
    q_goal_rad: ArrayLike,
    limits: JointLimits | None = None,
    sample_dt_s: float = 0.01,
) -> JointTrajectory:
    """Synchronised trapezoidal motion between two configurations (rest to rest).

    Every joint follows the same normalised profile, so the path is a straight line in joint space;
    the duration is the shortest one for which no joint exceeds its speed or acceleration limit.

    Args:
        q_start_rad: start configuration (6,).
        q_goal_rad: goal configuration (6,).
        limits: joint limits (UR5e defaults when None).
        sample_dt_s: spacing of the knots, seconds.
    """
    limits = limits or JointLimits()
    q0 = np.asarray(q_start_rad, dtype=float).reshape(6)
    q1 = np.asarray(q_goal_rad, dtype=float).reshape(6)
    if not (np.all(np.isfinite(q0)) and np.all(np.isfinite(q1))):
        raise ValueError("start or goal configuration contains NaN or infinite values")
    delta = q1 - q0
    dist = np.abs(delta)
    vmax = np.asarray(limits.max_speed_rad_s)
    amax = np.asarray(limits.max_accel_rad_s2)
    if float(np.max(dist)) < 1e-9:
        return JointTrajectory.hold(q1)
    # With a common normalised profile s(t), joint i's peak speed is dist_i * s'_max and its peak
    # acceleration dist_i * s''_max, so the binding joint is the one with the largest ratio.
    v_ratio = float(np.max(dist / vmax))  # = 1 / s'_max needed
    a_ratio = float(np.max(dist / amax))  # = 1 / s''_max needed
    duration = _trapezoid_duration(1.0, 1.0 / v_ratio, 1.0 / a_ratio)
    peak_speed = min(1.0 / v_ratio, math.sqrt(1.0 / a_ratio))
    accel_time = min(peak_speed * a_ratio, duration / 2.0)
    if accel_time >= duration / 2.0 - 1e-12:  # triangular profile
        accel_time = duration / 2.0
    n = max(2, math.ceil(duration / sample_dt_s) + 1)
    t = np.linspace(0.0, duration, n)
    if accel_time >= duration / 2.0:
        s = np.where(
            t < duration / 2.0, 2.0 * (t / duration) ** 2, 1.0 - 2.0 * ((duration - t) / duration) ** 2
        )
    else:
        s = _trapezoid_fraction(t, duration, accel_time)
    return JointTrajectory(t, q0 + s[:, None] * delta)


def plan_through(
    waypoints_rad: ArrayLike, limits: JointLimits | None = None, sample_dt_s: float = 0.01
) -> JointTrajectory:
    """Point-to-point motions through waypoints (m, 6), stopping at each."""
    wps = np.asarray(waypoints_rad, dtype=float).reshape(-1, 6)
    traj = JointTrajectory.hold(wps[0])
    for a, b in itertools.pairwise(wps):
        traj = traj.then(plan_point_to_point(a, b, limits, sample_dt_s))
    return traj


def timed_path(path_rad: ArrayLike, duration_s: float, limits: JointLimits | None = None) -> JointTrajectory:
    """A joint path (m, 6) (e.g. IK samples along a straight Cartesian line) traversed in ``duration_s``.

    The path parameter follows a smooth rest-to-rest profile. If the requested duration would break a
    joint limit, the duration is stretched until it does not, so the returned trajectory is always
    executable; check ``duration_s`` of the result.

    Raises:
        ValueError: if the path or the duration is NaN or infinite, or the duration is negative.
    """
    limits = limits or JointLimits()
    path = np.asarray(path_rad, dtype=float).reshape(-1, 6)
    if not np.all(np.isfinite(path)):
        raise ValueError("path contains NaN or infinite values")
    if not (math.isfinite(duration_s) and duration_s >= 0.0):
        raise ValueError(f"duration_s must be finite and non-negative, got {duration_s}")
    if path.shape[0] < 2:
        return JointTrajectory.hold(path[0])
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] < 1e-12:
        return JointTrajectory.hold(path[-1])
    frac_knots = arc / arc[-1]
    vmax = np.asarray(limits.max_speed_rad_s)
    amax = np.asarray(limits.max_accel_rad_s2)
    # Per-joint path "stretch": how far joint i moves per unit of path fraction, at worst.
    dq_ds = np.abs(np.diff(path, axis=0)) / np.maximum(np.diff(frac_knots), 1e-12)[:, None]
    worst_v = float(np.max(dq_ds / vmax))
    worst_a = float(np.max(dq_ds / amax))
    # A smoothstep profile s = 3u² - 2u³ peaks at speed 1.5/T and acceleration 6/T².
    T = max(float(duration_s), 1.5 * worst_v, math.sqrt(6.0 * worst_a), 1e-3)

    def sample(T: float) -> JointTrajectory:
        n = max(len(path), math.ceil(T / 0.01) + 1)
        t = np.linspace(0.0, T, n)
        u = t / T
        s = 3.0 * u * u - 2.0 * u**3
        q = np.column_stack([np.interp(s, frac_knots, path[:, j]) for j in range(6)])
        return JointTrajectory(t, q)

    # The bound above ignores the path's curvature: where a bent path turns at a knot, the sampled
    # acceleration scales like 1/T rather than 1/T². Measure and stretch (with 1% margin) until it fits.
    for _ in range(100):
        traj = sample(T)
        v, a = peak_speed_and_accel(traj)
        v_over = float(np.max(v / vmax))
        a_over = float(np.max(a / amax))
        if v_over <= 1.0 + 1e-9 and a_over <= 1.0 + 1e-9:
            return traj
        T *= 1.01 * max(v_over, math.sqrt(a_over), 1.0)
    raise RuntimeError("timed_path found no duration within the joint limits")  # pragma: no cover


def peak_speed_and_accel(traj: JointTrajectory) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Largest |speed| (6,) and |acceleration| (6,) per joint, by finite differences over the knots."""
    if traj.times_s.shape[0] < 3:
        return np.zeros(6), np.zeros(6)
    dt = np.diff(traj.times_s)
    v = np.diff(traj.positions_rad, axis=0) / dt[:, None]
    tm = 0.5 * (traj.times_s[1:] + traj.times_s[:-1])
    a = np.diff(v, axis=0) / np.diff(tm)[:, None]
    return np.max(np.abs(v), axis=0), np.max(np.abs(a), axis=0)
