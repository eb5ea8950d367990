"""Settings of the per-object tracker (closing the loop of dynamic grasping, step 5 of the method).

Process noise and initial uncertainty (:class:`TrackerNoise`), the noise of each kind of observation
(:class:`MeasurementStd`), the gate and the explanation of departures (:class:`DeparturePolicy`), and
the tracker's config that holds them (:class:`ObjectTrackerConfig`). The filter itself:
:mod:`beltgrasp.perception.object_tracking`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from beltgrasp.errors import ConfigError


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise ConfigError(message)


def _positive(value: float) -> bool:
    return math.isfinite(value) and value > 0.0


@dataclass(frozen=True)
class TrackerNoise:
    """Process noise and the initial uncertainty of a track.

    Attributes:
        position_accel_psd_m2_s3: spectral density of the white acceleration on x and y, m²/s³: the
            velocity's variance grows by ``q dt``. 1e-7 is a 0.3 mm/s random walk per √s (1 mm/s over
            10 s, ~1% of 11 cm/s); a speed step is a departure, not process noise.
        yaw_accel_psd_rad2_s3: the same for yaw, rad²/s³ (1e-5: 3 mrad/s per √s).
        initial_position_std_m: std of x and y at start, m (the global view's registered centre is a
            median 6 mm from the truth).
        initial_yaw_std_rad: std of yaw at start, rad.
        initial_velocity_std_m_s: std of vx and vy at start, m/s (the belt-speed estimate's error).
        initial_yaw_rate_std_rad_s: std of the yaw rate at start, rad/s.
    """

    position_accel_psd_m2_s3: float = 1e-7
    yaw_accel_psd_rad2_s3: float = 1e-5
    initial_position_std_m: float = 0.005
    initial_yaw_std_rad: float = 0.05
    initial_velocity_std_m_s: float = 0.003
    initial_yaw_rate_std_rad_s: float = 0.02

    def __post_init__(self) -> None:
        for name in ("position_accel_psd_m2_s3", "yaw_accel_psd_rad2_s3"):
            value = getattr(self, name)
            _require(math.isfinite(value) and value >= 0.0, f"TrackerNoise.{name} must be >= 0, got {value}")
        for name in (
            "initial_position_std_m",
            "initial_yaw_std_rad",
            "initial_velocity_std_m_s",
            "initial_yaw_rate_std_rad_s",
        ):
            value = getattr(self, name)
            _require(_positive(value), f"TrackerNoise.{name} must be a finite std > 0, got {value}")


@dataclass(frozen=True)
class MeasurementStd:
    """Standard deviations of one kind of planar pose observation.

    Attributes:
        position_m: std of x and of y (independent), m.
        yaw_rad: std of yaw, rad.
    """

    position_m: float
    yaw_rad: float

    def __post_init__(self) -> None:
        _require(_positive(self.position_m), f"MeasurementStd.position_m must be > 0, got {self.position_m}")
        _require(_positive(self.yaw_rad), f"MeasurementStd.yaw_rad must be > 0, got {self.yaw_rad}")


@dataclass(frozen=True)
class DeparturePolicy:
    """When a measurement departs from the prediction, and how the track explains it.

    A departure opens a window of ``window_updates`` updates over which three hypotheses run side by
    side from the prediction at the departure: "push" (each measured component's prior variance grows
    by its squared innovation, so a component that jumped takes the measurement and one that agreed
    keeps the filter's estimate; the velocity is kept: a pushed object rides the belt again),
    "motion_change" (the same, with the velocity std along the jump raised to
    ``motion_change_velocity_std_m_s``: a belt-speed step, an object dragged along) and "outlier" (the
    measurement is dropped: a registration on a neighbour, a noise tail). Each later measurement adds
    its log-likelihood ``-(d² + log det S) / 2`` under each hypothesis; the track follows another
    hypothesis once it leads the followed one by ``switch_margin_nats``. A measurement that departs
    from every hypothesis closes the window and opens a new one. When the window ends, the followed
    hypothesis stays.

    Attributes:
        gate_probability: an innovation whose squared Mahalanobis distance exceeds the chi-square
            quantile of this probability (dimension: the measurement's) is a departure; at 0.99 a
            consistent filter flags 1% of ordinary measurements.
        response: "relocate" (default): follow "push" from the departure on (a pushed object is
            tracked at its new place at once). "reject": follow "outlier" until the evidence says
            otherwise. "accept": no hypotheses, a plain Kalman update (the departure only flagged).
        window_updates: updates after a departure over which the hypotheses compete.
        switch_margin_nats: log-likelihood lead another hypothesis needs to be followed, nats.
        motion_change_velocity_std_m_s: velocity std along the jump under "motion_change", m/s.
    """

    gate_probability: float = 0.99
    response: Literal["relocate", "reject", "accept"] = "relocate"
    window_updates: int = 8
    switch_margin_nats: float = 2.0
    motion_change_velocity_std_m_s: float = 0.03

    def __post_init__(self) -> None:
        _require(
            0.0 < self.gate_probability < 1.0,
            f"DeparturePolicy.gate_probability must be in (0, 1), got {self.gate_probability}",
        )
        _require(
            self.response in ("relocate", "reject", "accept"),
            f"DeparturePolicy.response must be 'relocate', 'reject' or 'accept', got {self.response!r}",
        )
        _require(
            self.window_updates >= 1,
            f"DeparturePolicy.window_updates must be >= 1, got {self.window_updates}",
        )
        _require(
            math.isfinite(self.switch_margin_nats) and self.switch_margin_nats >= 0.0,
            f"DeparturePolicy.switch_margin_nats must be >= 0, got {self.switch_margin_nats}",
        )
        _require(
            _positive(self.motion_change_velocity_std_m_s),
            "DeparturePolicy.motion_change_velocity_std_m_s must be > 0, got "
            f"{self.motion_change_velocity_std_m_s}",
        )


@dataclass(frozen=True)
class ObjectTrackerConfig:
    """Settings of the per-object trackers.

    Attributes:
        noise: process noise and initial uncertainty.
        global_view: std of a registration in the global view (5 mm, 0.05 rad).
        pregrasp: std of a re-registration from a pregrasp pose, closer and top-down (3 mm, 0.03 rad).
        leading_edge_x_std_m: std of the clutter's leading-edge x from the local view, m.
        departure: the gate and the explanation of departures.
    """

    noise: TrackerNoise = field(default_factory=TrackerNoise)
    global_view: MeasurementStd = field(default_factory=lambda: MeasurementStd(0.005, 0.05))
    pregrasp: MeasurementStd = field(default_factory=lambda: MeasurementStd(0.003, 0.03))
    leading_edge_x_std_m: float = 0.002
    departure: DeparturePolicy = field(default_factory=DeparturePolicy)

    def __post_init__(self) -> None:
        _require(
            _positive(self.leading_edge_x_std_m),
            f"ObjectTrackerConfig.leading_edge_x_std_m must be > 0, got {self.leading_edge_x_std_m}",
        )
