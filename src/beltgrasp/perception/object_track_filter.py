"""The Kalman filter core of the per-object tracker (dynamic grasping, step 5 of the method).

A linear measurement model (``_Model``), the innovation of a measurement against a prediction
(``_Test``), the constant-velocity prediction (``_propagate``: each of x, y, yaw is driven by white
acceleration, so over ``dt`` its (value, rate) block of ``Q`` is ``q [[dt³/3, dt²/2], [dt²/2, dt]]``),
the Joseph-form update (``_kalman``) and the chi-square gate (``_chi2_gate``). Plain arrays in, plain
arrays out; :class:`~beltgrasp.perception.object_tracking.ObjectTrack` holds the state. The names stay
private: they are the tracker's internals, shared only by its modules.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from beltgrasp.geometry.planar import wrap_angle
from beltgrasp.perception.object_track_config import TrackerNoise
from beltgrasp.perception.object_track_types import _VX, _VY, _VYAW, _X, _Y, _YAW

FloatArray = NDArray[np.float64]


@functools.lru_cache(maxsize=64)
def _chi2_gate(probability: float, dof: int) -> float:
    return float(chi2.ppf(probability, dof))


@dataclass(frozen=True)
class _Model:
    """A linear measurement ``z = H s + offset + noise(R)``; ``yaw_row`` indexes its yaw, if any."""

    kind: Literal["pose", "position", "leading_edge"]
    z: FloatArray
    H: FloatArray
    R: FloatArray
    offset: FloatArray
    yaw_row: int | None


@dataclass(frozen=True)
class _Test:
    """A prediction ``(s, P)`` at a measurement's time and the measurement's innovation against it."""

    s: FloatArray
    P: FloatArray
    innovation: FloatArray
    S: FloatArray
    d2: float

    @property
    def log_likelihood(self) -> float:
        return -0.5 * (self.d2 + float(np.linalg.slogdet(self.S)[1]))


def _propagate(
    s: FloatArray, P: FloatArray, dt_s: float, noise: TrackerNoise
) -> tuple[FloatArray, FloatArray]:
    """State (6,) and covariance (6, 6) carried ``dt_s`` ahead by the constant-velocity model."""
    F = np.eye(6)
    F[_X, _VX] = F[_Y, _VY] = F[_YAW, _VYAW] = dt_s
    Q = np.zeros((6, 6))
    q_pos, q_yaw = noise.position_accel_psd_m2_s3, noise.yaw_accel_psd_rad2_s3
    for i, q in ((_X, q_pos), (_Y, q_pos), (_YAW, q_yaw)):
        Q[i, i] = q * dt_s**3 / 3.0
        Q[i, i + 3] = Q[i + 3, i] = q * dt_s**2 / 2.0
        Q[i + 3, i + 3] = q * dt_s
    s_next = F @ s
    s_next[_YAW] = wrap_angle(float(s_next[_YAW]))
    P_next = F @ P @ F.T + Q
    return s_next, 0.5 * (P_next + P_next.T)


def _kalman(
    s: FloatArray, P: FloatArray, model: _Model, innovation: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The Kalman update in Joseph form (stays symmetric positive definite)."""
    H, R = model.H, model.R
    K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
    I_KH = np.eye(6) - K @ H
    s_new = s + K @ innovation
    s_new[_YAW] = wrap_angle(float(s_new[_YAW]))
    P_new = I_KH @ P @ I_KH.T + K @ R @ K.T
    return s_new, 0.5 * (P_new + P_new.T)
