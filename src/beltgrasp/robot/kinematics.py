"""UR5e kinematics: forward kinematics and every analytic inverse-kinematics branch.

Built on ``ur_analytic_ik`` (the UR5e's DH model, about 30 µs for all branches). Frames: the robot
base frame matches MuJoCo Menagerie's UR5e base (within 0.7 mm at the flange; Menagerie's link offsets
differ slightly from the DH values), the flange is Menagerie's ``attachment_site``, and the TCP is the
flange times ``T_flange_tcp`` (from the gripper spec).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ur_analytic_ik import ur5e as _ur5e

from beltgrasp.geometry.se3 import invert

UR5E_JOINT_LOWER_RAD = np.array([-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi])
UR5E_JOINT_UPPER_RAD = -UR5E_JOINT_LOWER_RAD
"""Joint ranges of the Menagerie UR5e (the elbow is limited to ±180° to keep the arm off itself)."""


@dataclass(frozen=True, eq=False)
class UR5eKinematics:
    """FK and IK of a UR5e with a tool.

    Attributes:
        T_flange_tcp: pose (4, 4) of the tool centre point in the flange frame.
        T_world_base: pose (4, 4) of the robot base in the world frame.
        lower_rad: lower joint limits (6,).
        upper_rad: upper joint limits (6,).
    """

    T_flange_tcp: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    T_world_base: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    lower_rad: NDArray[np.float64] = field(default_factory=lambda: UR5E_JOINT_LOWER_RAD.copy())
    upper_rad: NDArray[np.float64] = field(default_factory=lambda: UR5E_JOINT_UPPER_RAD.copy())

    def __post_init__(self) -> None:
        object.__setattr__(self, "_T_tcp_flange", invert(self.T_flange_tcp))
        object.__setattr__(self, "_T_base_world", invert(self.T_world_base))

    def flange_pose(self, q_rad: ArrayLike) -> NDArray[np.float64]:
        """``T_world_flange`` (4, 4) at joint angles ``q_rad`` (6,)."""
        q = np.asarray(q_rad, dtype=float).reshape(6)
        return self.T_world_base @ np.asarray(_ur5e.forward_kinematics(*q))

    def tcp_pose(self, q_rad: ArrayLike) -> NDArray[np.float64]:
        """``T_world_tcp`` (4, 4) at joint angles ``q_rad`` (6,)."""
        return self.flange_pose(q_rad) @ self.T_flange_tcp

    def ik_all(self, T_world_tcp: ArrayLike) -> NDArray[np.float64]:
        """Every IK solution (k, 6) for a TCP pose, within the joint limits; k = 0 when unreachable.

        Each analytic branch (up to 8) appears once, wrapped into (-π, π]; where a joint's range
        spans more than 2π, the equivalent angles ±2π are left to :meth:`ik_nearest`.
        """
        T_base_flange = self._T_base_world @ np.asarray(T_world_tcp, dtype=float) @ self._T_tcp_flange
        sols = _ur5e.inverse_kinematics(np.ascontiguousarray(T_base_flange))
        if not sols:
            return np.zeros((0, 6))
        q = np.asarray(sols, dtype=float).reshape(-1, 6)
        q = q[np.all(np.isfinite(q), axis=1)]
        q = (q + math.pi) % (2 * math.pi) - math.pi
        ok = np.all((q >= self.lower_rad - 1e-9) & (q <= self.upper_rad + 1e-9), axis=1)
        return q[ok]

    def ik_nearest(self, T_world_tcp: ArrayLike, q_ref_rad: ArrayLike) -> NDArray[np.float64] | None:
        """The IK solution (6,) closest to ``q_ref_rad`` in joint space, or None when unreachable.

        Each joint is shifted by a multiple of 2π toward the reference where its range allows, so the
        arm never unwinds a full turn to reach an equivalent angle.
        """
        sols = self.ik_all(T_world_tcp)
        if sols.shape[0] == 0:
            return None
        ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
        shifted = sols + 2 * math.pi * np.round((ref - sols) / (2 * math.pi))
        inside = (shifted >= self.lower_rad) & (shifted <= self.upper_rad)
        sols = np.where(inside, shifted, sols)
        best = int(np.argmin(np.max(np.abs(sols - ref), axis=1)))
        return sols[best]
