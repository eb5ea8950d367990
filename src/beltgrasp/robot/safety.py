"""The cell's safety envelope: what any commanded motion must keep, checked before it is sent.

The UR controller has its own safety system (joint and TCP limits, protective stops on force). This is
the cell's layer in front of it, so that a bad plan, a wrong calibration or a typo in a config is refused
here with a message that says what was wrong, instead of moving the arm:

- the TCP stays inside a box in the world frame (the cell's fenced workspace);
- each joint stays inside its position range and under a speed cap;
- the TCP's linear speed stays under a cap;
- over the belt's footprint, the TCP stays a minimum height above the belt's surface.

The trajectory is checked at its knots and, between them, at ``check_period_s`` (positions are linear
between knots, so a finer grid cannot find a joint value the knots and grid miss by more than the
grid's own step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError, SafetyEnvelopeError
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import UR5E_MAX_JOINT_SPEED_RAD_S, JointTrajectory

_FLOAT_TOL = 1e-9


@dataclass(frozen=True)
class SafetyEnvelope:
    """Limits every motion sent to the arm must keep.

    Attributes:
        workspace_min_m: lower corner (x, y, z) of the box the TCP must stay in, world frame, metres.
            Its floor is 10 cm below the belt's top by default. The twin's lift after a grasp is a
            joint-space arc that can dip the TCP 5-10 cm below the belt's top beside it (a known bug
            of the lift's planning); on the real arm this envelope refuses such a lift. Raise the
            floor to your cell's lowest safe height.
        workspace_max_m: upper corner of that box.
        max_joint_speed_rad_s: speed cap for every joint, rad/s (the UR5e's own limit is π).
        max_tcp_speed_m_s: cap on the TCP's linear speed, m/s. The default sits above the fastest moves
            the task cycle plans in the twin (1.9-2.5 m/s at full joint speed, measured with
            tests/robot/test_safety.py). Check the controller's own tool speed limit: where it is
            lower, lower ``[arm] speed_fraction`` rather than let the controller stop the arm.
        min_height_above_belt_m: over the belt (its footprint grown by ``belt_margin_m``), the TCP must
            stay this far above the belt's top surface. A grasp on a 2 cm block puts the TCP about
            1 cm above it; the fingertips reach lower, which the twin's contact forces judge.
        belt_margin_m: how far beyond the belt's edges the height rule applies.
        check_period_s: spacing of the checks between a trajectory's knots, seconds.
    """

    workspace_min_m: tuple[float, float, float] = (-1.0, -1.0, -0.10)
    workspace_max_m: tuple[float, float, float] = (1.0, 1.0, 1.2)
    max_joint_speed_rad_s: float = math.pi
    max_tcp_speed_m_s: float = 3.0
    min_height_above_belt_m: float = 0.002
    belt_margin_m: float = 0.02
    check_period_s: float = 0.01

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.workspace_min_m, float), np.asarray(self.workspace_max_m, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)):
            raise ConfigError("SafetyEnvelope.workspace_min_m and workspace_max_m must be 3 finite numbers")
        if np.any(lo >= hi):
            raise ConfigError(
                f"SafetyEnvelope.workspace_min_m {tuple(lo)} must be below workspace_max_m {tuple(hi)} "
                "on every axis"
            )
        if not 0.0 < self.max_joint_speed_rad_s <= float(UR5E_MAX_JOINT_SPEED_RAD_S.max()) + _FLOAT_TOL:
            raise ConfigError(
                f"SafetyEnvelope.max_joint_speed_rad_s must be in (0, π], got {self.max_joint_speed_rad_s}"
            )
        for name in ("max_tcp_speed_m_s", "check_period_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"SafetyEnvelope.{name} must be positive and finite, got {value}")
        for name in ("min_height_above_belt_m", "belt_margin_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"SafetyEnvelope.{name} must be >= 0 and finite, got {value}")


def _check_times(trajectory: JointTrajectory, period_s: float) -> NDArray[np.float64]:
    grid = np.arange(0.0, trajectory.duration_s, period_s)
    t = np.unique(np.concatenate([trajectory.times_s, grid, [trajectory.duration_s]]))
    # A grid point a rounding error from a knot would make a speed out of two equal positions.
    return t[np.concatenate([[True], np.diff(t) > 1e-6])]


def check_trajectory(
    trajectory: JointTrajectory,
    kinematics: UR5eKinematics,
    belt: BeltConfig,
    envelope: SafetyEnvelope,
) -> None:
    """Refuse ``trajectory`` if any point of it leaves ``envelope``.

    Raises:
        SafetyEnvelopeError: the first violation in time, with what, when, the value and the limit.
    """
    t = _check_times(trajectory, envelope.check_period_s)
    q = np.stack([trajectory.position(float(ti)) for ti in t])

    def refuse(check: str, i: int, value: float, limit: float, what: str, todo: str) -> SafetyEnvelopeError:
        return SafetyEnvelopeError(
            f"motion refused before sending: {what} at {t[i]:.3f} s of {trajectory.duration_s:.3f} s "
            f"({value:.4g} against a limit of {limit:.4g}); {todo}",
            {"check": check, "t_s": float(t[i]), "value": float(value), "limit": float(limit)},
        )

    low, high = kinematics.lower_rad, kinematics.upper_rad
    outside = (q < low - _FLOAT_TOL) | (q > high + _FLOAT_TOL)
    if outside.any():
        i, j = np.argwhere(outside)[0]
        limit = float(low[j] if q[i, j] < low[j] else high[j])
        raise refuse(
            "joint_range",
            i,
            q[i, j],
            limit,
            f"joint {j} leaves its range",
            "the plan is out of the arm's range",
        )
    if len(t) > 1:
        dt = np.diff(t)[:, None]
        speed = np.abs(np.diff(q, axis=0)) / dt
        cap = envelope.max_joint_speed_rad_s * (1.0 + 1e-6)
        if (speed > cap).any():
            i, j = np.argwhere(speed > cap)[0]
            raise refuse(
                "joint_speed",
                i,
                speed[i, j],
                envelope.max_joint_speed_rad_s,
                f"joint {j} moves at {speed[i, j]:.3f} rad/s",
                "slow the motion (the arm's limits in the cell config) or raise the envelope's cap",
            )
    tcp = np.stack([kinematics.tcp_pose(qi)[:3, 3] for qi in q])
    lo, hi = np.asarray(envelope.workspace_min_m), np.asarray(envelope.workspace_max_m)
    out = (tcp < lo) | (tcp > hi)
    if out.any():
        i, j = np.argwhere(out)[0]
        limit = float(lo[j] if tcp[i, j] < lo[j] else hi[j])
        raise refuse(
            "workspace",
            i,
            tcp[i, j],
            limit,
            f"the TCP leaves the workspace along {'xyz'[j]}",
            "check the target pose and the cell's calibration, or widen [real.arm.envelope] workspace",
        )
    if len(t) > 1:
        v = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / np.diff(t)
        if (v > envelope.max_tcp_speed_m_s).any():
            i = int(np.argmax(v > envelope.max_tcp_speed_m_s))
            raise refuse(
                "tcp_speed",
                i,
                v[i],
                envelope.max_tcp_speed_m_s,
                "the TCP moves too fast",
                "slow the motion or raise [real.arm.envelope] max_tcp_speed_m_s",
            )
    over_belt = belt.contains_xy(tcp, margin_m=envelope.belt_margin_m)
    floor = belt.top_z_m + envelope.min_height_above_belt_m
    low_over_belt = over_belt & (tcp[:, 2] < floor)
    if low_over_belt.any():
        i = int(np.argmax(low_over_belt))
        raise refuse(
            "belt_height",
            i,
            tcp[i, 2] - belt.top_z_m,
            envelope.min_height_above_belt_m,
            "the TCP comes too close to the belt (height above it)",
            "check the grasp's height and the belt plane's calibration ([cell.belt] top_z_m)",
        )
