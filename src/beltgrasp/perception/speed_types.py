"""Value types of belt-speed estimation (local detection, step 4 of the method).

The stage's settings (:class:`SpeedConfig`), its result (:class:`SpeedEstimate`), the two key frames of
the paper's local detection (:class:`KeyTimes`), the least-squares line fit (:class:`LineFit`), and the
error raised when the stream never shows the clutter entering the view and reaching the centreline
(:class:`ClutterNotObservedError`). The estimators: :mod:`beltgrasp.perception.speed`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.perception.tracking import TrackerConfig


class ClutterNotObservedError(InputDataError):
    """The stream never showed the clutter entering the view and reaching the centreline.

    Attributes:
        reason: "already_in_view" (it was in view from the first frame: the stream started too late),
            "never_entered", "never_reached_centre" or "no_frames".
    """

    def __init__(self, message: str, reason: str = "no_frames") -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class SpeedConfig:
    """Settings of the speed estimation (local detection) stage.

    Attributes:
        tracker: the clutter tracker's settings.
        fps_hz: expected frame rate of the stream, Hz (the D435 colour stream runs at 30).
        dropped_gap_factor: a timestamp gap above this many frame periods counts as dropped frames.
        confirm_frames: ``t_1`` needs the clutter in this many consecutive usable frames (guards
            against a spurious blob).
        robust_scale_m: soft-L1 loss scale of the robust line fit, m.
        outlier_sigma: residuals beyond this many robust sigmas (MAD) are excluded from the final fit.
        min_fit_frames: fewest frames the least-squares estimator accepts.
        fit_without_entry: when the clutter is already in view in the first usable frame (the stages
            before took longer than the clutter needed to reach the view, as at 22 cm/s and faster),
            fit our estimator from that frame to ``t_2`` instead of failing. Eq. 2 needs the entry
            time ``t_1`` and is then not available (NaN, ``entry_seen`` False). Off: such a stream
            raises ``ClutterNotObservedError(reason="already_in_view")``, as the paper's method must.
    """

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    fps_hz: float = 30.0
    dropped_gap_factor: float = 1.5
    confirm_frames: int = 2
    robust_scale_m: float = 0.001
    outlier_sigma: float = 4.0
    min_fit_frames: int = 4
    fit_without_entry: bool = True

    def __post_init__(self) -> None:
        if self.fps_hz <= 0.0 or self.dropped_gap_factor <= 1.0:
            raise ConfigError("fps_hz must be > 0 and dropped_gap_factor > 1")
        if self.confirm_frames < 1 or self.min_fit_frames < 2:
            raise ConfigError("confirm_frames must be >= 1 and min_fit_frames >= 2")
        if self.robust_scale_m <= 0.0 or self.outlier_sigma <= 0.0:
            raise ConfigError("robust_scale_m and outlier_sigma must be > 0")


@dataclass(frozen=True, eq=False)
class SpeedEstimate:
    """A belt-speed estimate and the clutter's position at ``t_2``.

    Attributes:
        speed_m_s: estimated speed along the motion axis, m/s.
        std_m_s: its standard error, m/s (eq. 2: from the ±0.5 px quantisation of Δh_1, Δh_2 only;
            least squares: from the fit residuals, assuming independent frames).
        t_1_s: time the clutter entered the view, s.
        t_2_s: time its leading edge reached the horizontal centreline, s.
        p_2_world: leading-edge position (3,) at ``t_2`` in the world frame, m.
        d_1_m: depth of the first emerging point at ``t_1``, m.
        d_2_m: depth of the first emerging point at ``t_2``, m.
        dh_1_px: pixels the leading edge was past the entry edge at ``t_1``.
        dh_2_px: pixels the leading edge was past the centreline at ``t_2``.
        frames_used: frames that entered the estimate.
        dropped_frames: frames missing from the stream (timestamp gaps) up to ``t_2``.
        zero_depth_frames: frames without usable depth up to ``t_2``.
        method: "eq2" or "least_squares".
        outlier_frames: frames the robust fit rejected (least squares only).
        entry_seen: whether the clutter's entry into the view was seen. When it was not
            (``SpeedConfig.fit_without_entry``), ``t_1_s``, ``d_1_m`` and ``dh_1_px`` are those of the
            first usable frame, and eq. 2's speed is NaN.
    """

    speed_m_s: float
    std_m_s: float
    t_1_s: float
    t_2_s: float
    p_2_world: NDArray[np.float64]
    d_1_m: float
    d_2_m: float
    dh_1_px: float
    dh_2_px: float
    frames_used: int
    dropped_frames: int
    zero_depth_frames: int
    method: Literal["eq2", "least_squares"]
    outlier_frames: int = 0
    entry_seen: bool = True

    @property
    def speed_cm_s(self) -> float:
        """The speed in cm/s (the paper's unit)."""
        return 100.0 * self.speed_m_s

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values."""
        return {
            "method": self.method,
            "speed_m_s": self.speed_m_s if math.isfinite(self.speed_m_s) else None,
            "std_m_s": self.std_m_s if math.isfinite(self.std_m_s) else None,
            "t_1_s": self.t_1_s,
            "t_2_s": self.t_2_s,
            "p_2_world": [float(x) for x in self.p_2_world],
            "d_1_m": self.d_1_m,
            "d_2_m": self.d_2_m,
            "dh_1_px": self.dh_1_px,
            "dh_2_px": self.dh_2_px,
            "frames_used": self.frames_used,
            "dropped_frames": self.dropped_frames,
            "zero_depth_frames": self.zero_depth_frames,
            "outlier_frames": self.outlier_frames,
            "entry_seen": self.entry_seen,
        }


@dataclass(frozen=True)
class KeyTimes:
    """The two key frames of the paper's local detection.

    Attributes:
        index_1: index (into the observation sequence) of the ``t_1`` frame.
        index_2: index of the ``t_2`` frame.
        t_1_s: first time the clutter is in view, s.
        t_2_s: first time its leading edge is at or past the centreline, s.
        dh_1_px: pixels past the entry edge at ``t_1`` (≥ 1).
        dh_2_px: pixels past the centreline at ``t_2`` (≥ 0).
        d_1_m: leading-point depth at ``t_1``, m.
        d_2_m: leading-point depth at ``t_2``, m.
    """

    index_1: int
    index_2: int
    t_1_s: float
    t_2_s: float
    dh_1_px: float
    dh_2_px: float
    d_1_m: float
    d_2_m: float
    entry_seen: bool = True


@dataclass(frozen=True, eq=False)
class LineFit:
    """Robust fit of the leading point's coordinate along the motion axis against time.

    Attributes:
        speed_m_s: fitted slope, m/s.
        std_m_s: its standard error from the inlier residuals, m/s.
        p_2_world: fitted leading-point position (3,) at ``t_2`` in the world frame, m (along the axis
            from the fit, across it the median of the inliers).
        frames_used: inlier frames in the final fit.
        outlier_frames: frames rejected as outliers.
        residual_rms_m: RMS of the inlier residuals, m.
    """

    speed_m_s: float
    std_m_s: float
    p_2_world: NDArray[np.float64]
    frames_used: int
    outlier_frames: int
    residual_rms_m: float
