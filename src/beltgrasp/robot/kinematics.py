"""UR5e kinematics: forward kinematics and every analytic inverse-kinematics branch.

Built on ``ur_analytic_ik`` (the UR5e's DH model, about 30 µs for all branches). Frames: the robot
base frame is MuJoCo Menagerie's UR5e base, the flange is Menagerie's ``attachment_site``, and the TCP
is the flange times ``T_flange_tcp`` (from the gripper spec). Orientations agree with Menagerie to
1e-15; positions differ by up to 2.1 mm (1.5 mm seen over 20k random configurations), because
Menagerie rounds five link offsets of the DH model (d1 0.163 vs 0.1625, a3 0.392 vs 0.3922,
d4 0.134 vs 0.1333, d5 0.1 vs 0.0997, d6 0.1 vs 0.0996 m). With those offsets set to the DH values
the two agree to 1e-15 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from ur_analytic_ik import ur5e as _ur5e

from beltgrasp.geometry.se3 import invert
from beltgrasp.robot.ur5e_dh import NOMINAL, DHCalibration, dh_frames, refine_ik

UR5E_JOINT_LOWER_RAD = np.array(
    [-2 * math.pi, -2 * math.pi, -math.pi, -2 * math.pi, -2 * math.pi, -2 * math.pi]
)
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
        calibration: the robot's own DH corrections (its controller's factory calibration). FK then
            runs the calibrated chain, and IK refines the nominal analytic branches on it by Newton
            steps (about 30x the analytic IK's cost, so the twin, whose arm is nominal, keeps none).
    """

    T_flange_tcp: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    T_world_base: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    lower_rad: NDArray[np.float64] = field(default_factory=lambda: UR5E_JOINT_LOWER_RAD.copy())
    upper_rad: NDArray[np.float64] = field(default_factory=lambda: UR5E_JOINT_UPPER_RAD.copy())
    calibration: DHCalibration = NOMINAL
    # Cached in __post_init__ from the fields above.
    _T_base_world: NDArray[np.float64] = field(init=False, repr=False)
    _T_tcp_flange: NDArray[np.float64] = field(init=False, repr=False)
    _base_is_identity: bool = field(init=False, repr=False)
    _tcp_is_identity: bool = field(init=False, repr=False)
    _calibrated: bool = field(init=False, repr=False)
    _wrap_in_limits: bool = field(init=False, repr=False)
    _lower_tol: NDArray[np.float64] = field(init=False, repr=False)
    _upper_tol: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Read-only copies: the inverses and flags below are cached from them.
        for name in ("T_flange_tcp", "T_world_base", "lower_rad", "upper_rad"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "_T_base_world", invert(self.T_world_base))
        object.__setattr__(self, "_T_tcp_flange", invert(self.T_flange_tcp))
        object.__setattr__(self, "_base_is_identity", bool(np.array_equal(self.T_world_base, np.eye(4))))
        object.__setattr__(self, "_tcp_is_identity", bool(np.array_equal(self.T_flange_tcp, np.eye(4))))
        object.__setattr__(self, "_calibrated", not self.calibration.is_nominal)
        # Wrapped solutions lie in [-π, π); when every range covers that, no limit check is needed.
        object.__setattr__(
            self,
            "_wrap_in_limits",
            bool(np.all(self.lower_rad <= -math.pi) and np.all(self.upper_rad >= math.pi)),
        )
        object.__setattr__(self, "_lower_tol", self.lower_rad - 1e-9)
        object.__setattr__(self, "_upper_tol", self.upper_rad + 1e-9)

    def flange_pose(self, q_rad: ArrayLike) -> NDArray[np.float64]:
        """``T_world_flange`` (4, 4) at joint angles ``q_rad`` (6,)."""
        if self._calibrated:
            T_base_flange = dh_frames(q_rad, self.calibration)[0, -1]
        else:
            T_base_flange = _ur5e.forward_kinematics(*np.asarray(q_rad, dtype=float).reshape(6).tolist())
        if self._base_is_identity:
            return T_base_flange
        return self.T_world_base @ T_base_flange

    def tcp_pose(self, q_rad: ArrayLike) -> NDArray[np.float64]:
        """``T_world_tcp`` (4, 4) at joint angles ``q_rad`` (6,)."""
        if self._tcp_is_identity:
            return self.flange_pose(q_rad)
        if self._calibrated:
            return self.flange_pose(q_rad) @ self.T_flange_tcp
        q = np.asarray(q_rad, dtype=float).reshape(6).tolist()
        # The library applies the tool in C++: cheaper than a NumPy product per call.
        T_base_tcp = _ur5e.forward_kinematics_with_tcp(*q, self.T_flange_tcp)
        if self._base_is_identity:
            return T_base_tcp
        return self.T_world_base @ T_base_tcp

    def ik_all(self, T_world_tcp: ArrayLike) -> NDArray[np.float64]:
        """Every IK solution (k, 6) for a TCP pose, within the joint limits; k = 0 when unreachable.

        Each analytic branch (up to 8) appears once, wrapped into [-π, π) (or shifted by 2π into the
        joint's range when the range does not cover [-π, π)); where a joint's range spans more than
        2π, the other equivalent angles are left to :meth:`ik_nearest`.
        """
        T = np.asarray(T_world_tcp, dtype=float)
        if not self._base_is_identity:
            T = self._T_base_world @ T
        if self._calibrated and not self._tcp_is_identity:
            T = T @ self._T_tcp_flange  # the Newton refinement below works on the flange pose
        T = np.ascontiguousarray(T)
        if self._calibrated or self._tcp_is_identity:
            sols = _ur5e.inverse_kinematics(T)
        else:
            sols = _ur5e.inverse_kinematics_with_tcp(T, self.T_flange_tcp)
        if not sols:
            return np.zeros((0, 6))
        q = np.array(sols, dtype=float).reshape(-1, 6)
        if not np.isfinite(q).all():
            q = q[np.isfinite(q).all(axis=1)]
        if self._calibrated:
            q = refine_ik(T, q, self.calibration)
        q += math.pi
        np.remainder(q, 2 * math.pi, out=q)
        q -= math.pi
        if self._wrap_in_limits:
            return q
        # A range such as [0, 2π) may hold the 2π-equivalent of a wrapped angle but not the angle.
        q = np.where(q < self._lower_tol, q + 2 * math.pi, q)
        q = np.where(q > self._upper_tol, q - 2 * math.pi, q)
        ok = ((q >= self._lower_tol) & (q <= self._upper_tol)).all(axis=1)
        return q[ok]

    def ik_all_near(self, T_world_tcp: ArrayLike, q_ref_rad: ArrayLike) -> NDArray[np.float64]:
        """Every IK solution (k, 6), each joint shifted by a multiple of 2π toward ``q_ref_rad`` where
        its range allows, nearest (max joint change) first; k = 0 when unreachable.

        The shift keeps the arm from unwinding a full turn to reach an equivalent angle.
        """
        sols = self.ik_all(T_world_tcp)
        if sols.shape[0] == 0:
            return sols
        ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
        # shifted = sols + 2π·round((ref - sols) / 2π), in place: this runs once per planning query.
        shifted = ref - sols
        shifted *= 1.0 / (2 * math.pi)
        np.rint(shifted, out=shifted)
        shifted *= 2 * math.pi
        shifted += sols
        inside = (shifted >= self.lower_rad) & (shifted <= self.upper_rad)
        if not inside.all():
            shifted = np.where(inside, shifted, sols)
        return shifted[np.argsort(np.abs(shifted - ref).max(axis=1), kind="stable")]

    def ik_nearest(self, T_world_tcp: ArrayLike, q_ref_rad: ArrayLike) -> NDArray[np.float64] | None:
        """The IK solution (6,) closest to ``q_ref_rad`` in joint space (see :meth:`ik_all_near`), or
        None when unreachable."""
        near = self.ik_all_near(T_world_tcp, q_ref_rad)
        return near[0] if near.shape[0] else None
