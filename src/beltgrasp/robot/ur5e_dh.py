"""The UR5e's Denavit-Hartenberg model, nominal or with a robot's own factory calibration.

Every UR leaves the factory calibrated: its controller keeps corrections to the nominal DH parameters,
joint by joint, in the ``[mounting]`` section of its ``calibration.conf`` (``delta_theta``, ``delta_a``,
``delta_d``, ``delta_alpha``). The controller moves the arm by its calibrated model, so a planner that
uses the nominal one places the tool off by up to a few millimetres on one robot and differently on the
next. :class:`DHCalibration` holds the corrections, reads them from that file, and gives the calibrated
chain; :class:`~beltgrasp.robot.kinematics.UR5eKinematics` uses it for forward kinematics and refines
the nominal analytic IK on it.

The corrected parameters of one joint can be large and cancel those of its neighbour (joints 2-4 have
parallel axes, where DH puts the common normal anywhere along them), so the corrections are never
judged one by one; :meth:`DHCalibration.check` judges the flange they move.

Convention (standard DH, as ``ur_analytic_ik``'s FK, which agrees to 1e-15):
``A_i = Rz(θ_i + Δθ_i) · Tz(d_i + Δd_i) · Tx(a_i + Δa_i) · Rx(α_i + Δα_i)``.
"""

from __future__ import annotations

import configparser
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import ConfigError, InputDataError

FloatArray = NDArray[np.float64]

UR5E_DH_D_M = (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996)
UR5E_DH_A_M = (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)
UR5E_DH_ALPHA_RAD = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)

MAX_FLANGE_SHIFT_M = 0.05
"""A calibration that moves the flange farther than this from the nominal model, at any of a few test
configurations, is not a UR5e's factory calibration (another model's file, or a corrupted one)."""

_ZERO6 = (0.0,) * 6


@dataclass(frozen=True)
class DHCalibration:
    """Corrections to the UR5e's nominal DH parameters (a robot's factory calibration).

    Attributes:
        delta_theta_rad: joint angle offsets (6,).
        delta_a_m: link length corrections (6,).
        delta_d_m: link offset corrections (6,).
        delta_alpha_rad: link twist corrections (6,).
    """

    delta_theta_rad: tuple[float, ...] = _ZERO6
    delta_a_m: tuple[float, ...] = _ZERO6
    delta_d_m: tuple[float, ...] = _ZERO6
    delta_alpha_rad: tuple[float, ...] = _ZERO6

    def __post_init__(self) -> None:
        for name in ("delta_theta_rad", "delta_a_m", "delta_d_m", "delta_alpha_rad"):
            values = tuple(float(v) for v in getattr(self, name))
            if len(values) != 6 or not all(math.isfinite(v) for v in values):
                raise ConfigError(
                    f"DH calibration {name} must be 6 finite numbers, one per joint; got {values}"
                )
            object.__setattr__(self, name, values)
        if not self.is_nominal:
            self.check()

    @property
    def is_nominal(self) -> bool:
        """Whether every correction is zero."""
        return all(
            v == 0.0 for v in (*self.delta_theta_rad, *self.delta_a_m, *self.delta_d_m, *self.delta_alpha_rad)
        )

    @classmethod
    def from_calibration_conf(cls, path: Path) -> DHCalibration:
        """The ``[mounting]`` corrections of a UR controller's ``calibration.conf``, checked.

        Raises:
            InputDataError: the file is missing, has no ``[mounting]`` section or lacks a correction.
            ConfigError: the corrections are not six numbers each, or they move the flange too far.
        """
        if not path.is_file():
            raise InputDataError(
                f"{path}: no such calibration file; copy the UR controller's calibration.conf here"
            )
        parser = configparser.ConfigParser(strict=False, inline_comment_prefixes=("#",))
        try:
            parser.read_string(path.read_text())
        except configparser.Error as exc:
            raise InputDataError(f"{path}: not a UR calibration file ({exc})") from exc
        if not parser.has_section("mounting"):
            raise InputDataError(f"{path}: no [mounting] section; is this the controller's calibration.conf?")
        mounting = parser["mounting"]
        values: dict[str, tuple[float, ...]] = {}
        for key, field_name in (
            ("delta_theta", "delta_theta_rad"),
            ("delta_a", "delta_a_m"),
            ("delta_d", "delta_d_m"),
            ("delta_alpha", "delta_alpha_rad"),
        ):
            if key not in mounting:
                raise InputDataError(f"{path}: [mounting] has no {key}")
            text = mounting[key].strip().strip("[]")
            try:
                values[field_name] = tuple(float(v) for v in text.replace(",", " ").split())
            except ValueError as exc:
                raise InputDataError(f"{path}: [mounting] {key} is not a list of numbers: {exc}") from exc
        try:
            return cls(**values)
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from exc

    def check(self, source: str = "the DH calibration") -> None:
        """Refuse corrections that move the flange more than :data:`MAX_FLANGE_SHIFT_M` from the
        nominal model at a few spread-out configurations.

        Raises:
            ConfigError: they do.
        """
        q = np.array(
            [[0.0] * 6, [0.5, -1.2, 1.4, -1.8, -1.57, 0.3], [-2.0, -0.6, -1.9, 0.7, 1.2, -2.5]], dtype=float
        )
        shift = float(self.flange_shift_m(q).max())
        if shift > MAX_FLANGE_SHIFT_M:
            raise ConfigError(
                f"{source} moves the UR5e's flange {100 * shift:.1f} cm from the nominal model (at most "
                f"{100 * MAX_FLANGE_SHIFT_M:.0f} cm is a factory calibration): is it another robot model's?"
            )

    def flange_shift_m(self, q_rad: ArrayLike) -> FloatArray:
        """How far (m) the corrections move the flange from the nominal model at configurations (N, 6)."""
        return np.asarray(
            np.linalg.norm(dh_frames(q_rad, self)[:, -1, :3, 3] - dh_frames(q_rad)[:, -1, :3, 3], axis=1)
        )


NOMINAL = DHCalibration()


def dh_frames(q_rad: ArrayLike, calibration: DHCalibration = NOMINAL) -> FloatArray:
    """DH frames 1-6 (N, 6, 4, 4) in the base frame for configurations (N, 6).

    Frame ``i`` (1-based) has its z along joint ``i + 1``'s axis; frame 6 is the flange.
    """
    q = np.asarray(q_rad, dtype=float).reshape(-1, 6)
    n = len(q)
    c = calibration
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    frames = []
    for i in range(6):
        theta = q[:, i] + c.delta_theta_rad[i]
        a, d = UR5E_DH_A_M[i] + c.delta_a_m[i], UR5E_DH_D_M[i] + c.delta_d_m[i]
        alpha = UR5E_DH_ALPHA_RAD[i] + c.delta_alpha_rad[i]
        ct, st = np.cos(theta), np.sin(theta)
        ca, sa = math.cos(alpha), math.sin(alpha)
        A = np.zeros((n, 4, 4))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, a * ct
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, a * st
        A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, d
        A[:, 3, 3] = 1.0
        T = T @ A
        frames.append(T)
    return np.stack(frames, axis=1)


def refine_ik(
    T_base_flange: FloatArray,
    q_start_rad: FloatArray,
    calibration: DHCalibration,
    tol_m: float = 1e-8,
    max_iterations: int = 8,
) -> FloatArray:
    """Newton steps from the nominal IK's solutions (k, 6) to the calibrated chain's, for one flange pose.

    The nominal solutions are a few millimetres from the calibrated ones, well inside Newton's basin:
    two or three steps reach ``tol_m`` (metres, and radians for the orientation). Rows that do not
    converge (a branch at a singularity) are dropped. Returns (k', 6), k' <= k.
    """
    q = np.array(q_start_rad, dtype=float).reshape(-1, 6)
    target_p = T_base_flange[:3, 3]
    target_R = T_base_flange[:3, :3]
    converged = np.zeros(len(q), dtype=bool)
    for iteration in range(max_iterations + 1):
        frames = dh_frames(q, calibration)  # (k, 6, 4, 4)
        p = frames[:, -1, :3, 3]
        R = frames[:, -1, :3, :3]
        # Orientation error as a rotation vector (small here, so the skew part of R_err suffices).
        R_err = target_R @ np.transpose(R, (0, 2, 1))
        w = 0.5 * np.stack(
            [
                R_err[:, 2, 1] - R_err[:, 1, 2],
                R_err[:, 0, 2] - R_err[:, 2, 0],
                R_err[:, 1, 0] - R_err[:, 0, 1],
            ],
            axis=1,
        )
        err = np.concatenate([target_p - p, w], axis=1)  # (k, 6)
        converged = np.linalg.norm(err[:, :3], axis=1) < tol_m
        converged &= np.linalg.norm(err[:, 3:], axis=1) < tol_m
        if converged.all() or iteration == max_iterations:
            break
        # Geometric Jacobian: joint i turns about the z of frame i - 1 (the base's z for joint 1).
        z = np.concatenate([np.broadcast_to([0.0, 0.0, 1.0], (len(q), 1, 3)), frames[:, :-1, :3, 2]], axis=1)
        o = np.concatenate([np.zeros((len(q), 1, 3)), frames[:, :-1, :3, 3]], axis=1)
        J = np.concatenate([np.cross(z, p[:, None, :] - o), z], axis=2).transpose(0, 2, 1)  # (k, 6, 6)
        with np.errstate(all="ignore"):
            try:
                dq = np.linalg.solve(J, err[:, :, None])[:, :, 0]
            except np.linalg.LinAlgError:
                dq = np.stack([np.linalg.lstsq(Jk, ek, rcond=None)[0] for Jk, ek in zip(J, err, strict=True)])
        q = q + np.where(np.isfinite(dq), dq, 0.0)
    return q[converged]
