"""Departures in the per-object tracker (dynamic grasping, step 5 of the method): the hypotheses.

A measurement outside the gate opens a window in which three hypotheses run side by side from the
prediction at the departure (a ``_Window`` of ``_Hypothesis``): "push" (``_relocated``: the measured
components take the measurement, the velocity is kept), "motion_change" (the same with the velocity free
along the jump, ``_with_velocity_std_along``) and "outlier" (the measurement dropped). The policy that
governs them is :class:`~beltgrasp.perception.object_track_config.DeparturePolicy`; the scoring and
switching run in :meth:`~beltgrasp.perception.object_tracking.ObjectTrack.update`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.perception.object_track_filter import _kalman, _Model, _Test
from beltgrasp.perception.object_track_types import _VX, _VY, Explanation

FloatArray = NDArray[np.float64]


@dataclass
class _Hypothesis:
    s: FloatArray
    P: FloatArray
    log_likelihood: float = 0.0


@dataclass
class _Window:
    """The hypotheses competing to explain a departure, and how many updates they have seen."""

    hypotheses: dict[Explanation, _Hypothesis]
    followed: Explanation
    updates: int = 0


def _relocated(test: _Test, model: _Model) -> tuple[FloatArray, FloatArray]:
    """The update with each measured component's prior variance grown by the excess of its squared
    innovation over its expected value, so a component that jumped takes the measurement and one that
    agreed keeps (nearly) the filter's estimate."""
    excess = np.maximum(test.innovation**2 - np.diag(test.S), 0.0)
    return _kalman(test.s, test.P + model.H.T @ np.diag(excess) @ model.H, model, test.innovation)


def _with_velocity_std_along(P: FloatArray, direction_xy: FloatArray | None, std_m_s: float) -> FloatArray:
    """``P`` with the std of the velocity along ``direction_xy`` (unit, (2,); None: every direction)
    raised to at least ``std_m_s`` (adds a positive semi-definite term)."""
    out = P.copy()
    directions = [direction_xy] if direction_xy is not None else [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    block = np.ix_((_VX, _VY), (_VX, _VY))
    for u in directions:
        deficit = std_m_s**2 - float(u @ out[block] @ u)
        if deficit > 0.0:
            out[block] += deficit * np.outer(u, u)
    return out
