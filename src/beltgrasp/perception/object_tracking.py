"""Per-object tracking of the planar pose on the belt: a constant-velocity Kalman filter.

Execution used to be open loop: the global view gives one pose per object, the local view the belt speed
``v`` at ``t_2``, and Algorithm 1 predicts ``p_n = p_2 + v (t_n - t_2)``. A track per object merges the
later observations (re-registration from each pregrasp, the local view's leading edge) and predicts the
pose at any future time with its covariance.

Model. The state is ``(x, y, yaw, vx, vy, vyaw)`` of the object's frame in the world frame (x along the
belt, z up), in m, rad, m/s, rad/s. Each of x, y, yaw is a constant-velocity axis driven by white
acceleration of spectral density ``q``: over ``dt`` its (value, rate) block of ``Q`` is
``q [[dt³/3, dt²/2], [dt²/2, dt]]``. Height, roll and pitch (the object rests on the belt) stay as
registered, in ``T_planar_object``: ``T_world_object(t) = T_world_planar(x, y, yaw) @ T_planar_object``.

Measurements: a planar pose ``(x, y, yaw)`` with its covariance, or a position alone
(:class:`PoseMeasurement`); the local view's leading edge, the world x of the clutter's front modelled
as ``x + offset_x_m`` (:class:`LeadingEdgeMeasurement`).

Yaw (:data:`PlanarSymmetry`): "none" has period 2π; "box" looks the same turned by π (a box, a cylinder
lying on its side): a measurement is taken at its equivalent nearest the prediction; "cylinder"
(upright) and "sphere" have no observable yaw: yaw measurements are ignored, and the yaw state is kept
(its variance growing) but never shrunk by them. Yaw is read from a rotation as the angle of the z
rotation nearest to it (Frobenius norm) relative to the track's reference, so it stays defined for
objects lying on their side.

Time. :meth:`ObjectTrack.predict` never changes the track; :meth:`ObjectTrack.update` moves it forward
(several measurements may share one time). A measurement or prediction before the last update raises
:class:`~beltgrasp.errors.InputDataError`: the filter does not retrodict; feed observations in time order.

Departures (:class:`DeparturePolicy`). A measurement whose innovation lies outside the chi-square gate
is a departure. One departure cannot say whether the object was pushed, the motion changed (a belt-speed
step) or the measurement is wrong, but the next few measurements can: the track then runs three
hypotheses side by side ("push": the measured components take the measurement, the velocity is kept;
"motion_change": the same with the velocity free along the jump; "outlier": the measurement is dropped),
scores each on the measurements that follow by their likelihood, and follows the best once it leads by
a margin. The default follows "push" at once, so a pushed object is tracked at its new place from the
departure on.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import make_transform, rot_z

FloatArray = NDArray[np.float64]

PlanarSymmetry = Literal["none", "box", "cylinder", "sphere"]
"""How the yaw about world z is observed: period 2π ("none"), π ("box"), or not at all."""

Explanation = Literal["push", "motion_change", "outlier"]
"""An explanation of a departure (see :class:`DeparturePolicy`)."""

_X, _Y, _YAW, _VX, _VY, _VYAW = range(6)
_SYMMETRIES = ("none", "box", "cylinder", "sphere")
_YAW_PERIOD_RAD: dict[str, float | None] = {
    "none": 2 * math.pi,
    "box": math.pi,
    "cylinder": None,
    "sphere": None,
}
_RIGID_TOL = 1e-6


# --- config ------------------------------------------------------------------------------------------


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


# --- planar geometry ---------------------------------------------------------------------------------


def wrap_angle(angle_rad: float, period_rad: float = 2.0 * math.pi) -> float:
    """``angle_rad`` wrapped into ``[-period/2, period/2)``, rad."""
    return float(angle_rad - period_rad * math.floor((angle_rad + 0.5 * period_rad) / period_rad))


def _yaw_of_rotation(R: FloatArray) -> float:
    """Angle of the z rotation nearest (Frobenius) to ``R`` (3, 3), rad in [-π, π]."""
    return math.atan2(float(R[1, 0] - R[0, 1]), float(R[0, 0] + R[1, 1]))


def _rigid(T: ArrayLike, name: str) -> FloatArray:
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InputDataError(f"{name} must be a finite (4, 4) transform, got {M.shape} {M.ravel()[:4]}...")
    R = M[:3, :3]
    if (
        not np.allclose(R.T @ R, np.eye(3), atol=_RIGID_TOL)
        or np.linalg.det(R) < 0.0
        or not np.allclose(M[3], (0.0, 0.0, 0.0, 1.0))
    ):
        raise InputDataError(f"{name} is not a rigid transform: its rotation must be orthonormal with det +1")
    return M


def planar_pose(
    T_world_object: ArrayLike, T_planar_object: ArrayLike | None = None
) -> tuple[float, float, float]:
    """The planar pose ``(x_m, y_m, yaw_rad)`` of an object resting on the belt.

    Args:
        T_world_object: (4, 4) the object's pose in the world frame.
        T_planar_object: (4, 4) a track's reference (height, roll, pitch): yaw is read relative to it.
            None: yaw is the angle of the z rotation nearest to the object's rotation.

    Returns:
        x, y of the object's origin in the world frame (m) and yaw (rad, in [-π, π]).
    """
    T = _rigid(T_world_object, "T_world_object")
    R = T[:3, :3]
    if T_planar_object is not None:
        R = R @ _rigid(T_planar_object, "T_planar_object")[:3, :3].T
    return float(T[0, 3]), float(T[1, 3]), _yaw_of_rotation(R)


def planar_symmetry(
    model_symmetry: str, T_world_object: ArrayLike, upright_tol_rad: float = math.radians(30.0)
) -> PlanarSymmetry:
    """The planar symmetry of a database model (``ObjectModel.symmetry``) resting in a pose.

    A "cylinder" model (rotation about its own z unobservable) has no observable yaw when upright and
    a π-periodic one ("box") lying on its side; a "sphere" has none; anything else is "none".

    Args:
        model_symmetry: "none", "cylinder" or "sphere".
        T_world_object: (4, 4) the registered pose of the model in the world frame.
        upright_tol_rad: the model's z axis within this of world ±z counts as upright, rad.
    """
    if model_symmetry == "sphere":
        return "sphere"
    if model_symmetry == "cylinder":
        axis_z = abs(float(_rigid(T_world_object, "T_world_object")[2, 2]))
        return "cylinder" if axis_z >= math.cos(upright_tol_rad) else "box"
    return "none"


# --- value types -------------------------------------------------------------------------------------


def _frozen(a: ArrayLike) -> FloatArray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class PlanarEstimate:
    """The tracked planar state of one object at one time (a prediction or a posterior).

    Attributes:
        t_s: time of the estimate, s (the world clock).
        state: (6,) ``(x, y, yaw, vx, vy, vyaw)`` of the object's frame in the world frame, in m, m, rad,
            m/s, m/s, rad/s; yaw in [-π, π). Read-only.
        covariance: (6, 6) its covariance, same order and units. Read-only.
        T_planar_object: (4, 4) the object's pose in its planar frame (origin ``(x, y, 0)``, turned by yaw
            about world z): the registered height, roll and pitch, fixed per track.
        symmetry: how the yaw is observed ("cylinder", "sphere": the yaw is a convention).
    """

    t_s: float
    state: FloatArray
    covariance: FloatArray
    T_planar_object: FloatArray
    symmetry: PlanarSymmetry

    @property
    def x_m(self) -> float:
        """x of the object's origin in the world frame (along the belt), m."""
        return float(self.state[_X])

    @property
    def y_m(self) -> float:
        """y of the object's origin in the world frame (across the belt), m."""
        return float(self.state[_Y])

    @property
    def yaw_rad(self) -> float:
        """Yaw about world z relative to ``T_planar_object``, rad."""
        return float(self.state[_YAW])

    @property
    def vx_m_s(self) -> float:
        """Velocity along world x, m/s."""
        return float(self.state[_VX])

    @property
    def vy_m_s(self) -> float:
        """Velocity along world y, m/s."""
        return float(self.state[_VY])

    @property
    def vyaw_rad_s(self) -> float:
        """Yaw rate, rad/s."""
        return float(self.state[_VYAW])

    @property
    def position_xy_m(self) -> FloatArray:
        """(2,) ``(x, y)`` in the world frame, m."""
        return np.array(self.state[_X : _Y + 1])

    @property
    def velocity_xy_m_s(self) -> FloatArray:
        """(2,) ``(vx, vy)`` in the world frame, m/s."""
        return np.array(self.state[_VX : _VY + 1])

    @property
    def position_covariance(self) -> FloatArray:
        """(2, 2) covariance of ``(x, y)``, m²."""
        return np.array(self.covariance[_X : _Y + 1, _X : _Y + 1])

    @property
    def std(self) -> FloatArray:
        """(6,) standard deviations of ``state``, in its units."""
        return np.sqrt(np.diag(self.covariance))

    def position_mahalanobis_sq(self, xy_m: ArrayLike) -> float:
        """Squared Mahalanobis distance of a world point ``xy_m`` (2,) from the estimated position.

        At most ``chi2.ppf(0.95, 2) = 5.99`` inside the 95% ellipse, 4 inside the 2-sigma ellipse (which
        holds 86.5% of a 2-D Gaussian).
        """
        d = np.asarray(xy_m, dtype=float).reshape(2) - self.state[_X : _Y + 1]
        return float(d @ np.linalg.solve(self.position_covariance, d))

    def T_world_planar(self) -> FloatArray:
        """(4, 4) the planar frame: origin ``(x, y, 0)``, turned by yaw about world z."""
        return make_transform(rot_z(self.yaw_rad), (self.x_m, self.y_m, 0.0))

    def T_world_object(self) -> FloatArray:
        """(4, 4) the object's pose in the world frame: ``T_world_planar @ T_planar_object``."""
        return self.T_world_planar() @ self.T_planar_object


@dataclass(frozen=True, eq=False)
class PoseMeasurement:
    """An observed planar pose of the object's frame, in the world frame.

    Attributes:
        x_m: x of the object's origin, m.
        y_m: y of the object's origin, m.
        yaw_rad: yaw relative to the track's ``T_planar_object``, rad; None for a position alone.
        covariance: (3, 3) of ``(x, y, yaw)`` (m², m·rad, rad²), or (2, 2) of ``(x, y)`` when ``yaw_rad``
            is None; symmetric positive definite. Read-only.
    """

    x_m: float
    y_m: float
    yaw_rad: float | None
    covariance: FloatArray

    def __post_init__(self) -> None:
        values = [self.x_m, self.y_m] + ([] if self.yaw_rad is None else [self.yaw_rad])
        if not all(math.isfinite(float(v)) for v in values):
            raise InputDataError(f"PoseMeasurement has a non-finite value: (x, y, yaw) = {values}")
        cov = _check_covariance(_frozen(self.covariance), len(values), "PoseMeasurement")
        object.__setattr__(self, "covariance", cov)

    @staticmethod
    def from_std(x_m: float, y_m: float, yaw_rad: float | None, std: MeasurementStd) -> PoseMeasurement:
        """A measurement with independent errors of the given standard deviations."""
        variances = [std.position_m**2] * 2 + ([] if yaw_rad is None else [std.yaw_rad**2])
        return PoseMeasurement(x_m, y_m, yaw_rad, np.diag(variances))

    @staticmethod
    def from_transform(
        T_world_object: ArrayLike,
        std: MeasurementStd,
        T_planar_object: ArrayLike | None = None,
        use_yaw: bool = True,
    ) -> PoseMeasurement:
        """A measurement from a registered pose (4, 4), yaw read relative to ``T_planar_object`` (see
        :func:`planar_pose`) and left out when ``use_yaw`` is False."""
        x_m, y_m, yaw_rad = planar_pose(T_world_object, T_planar_object)
        return PoseMeasurement.from_std(x_m, y_m, yaw_rad if use_yaw else None, std)


@dataclass(frozen=True)
class LeadingEdgeMeasurement:
    """The clutter's leading edge in the local view, a measurement ``x + offset_x_m`` of the object's x.

    Attributes:
        leading_edge_x_m: world x of the leading edge, m.
        offset_x_m: the leading edge's x minus the object's x, m, from the registered geometry (e.g. the
            front of the clutter's AABB at the global view); constant while the clutter rides the belt.
        std_m: std of ``leading_edge_x_m``, m.
    """

    leading_edge_x_m: float
    offset_x_m: float
    std_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.leading_edge_x_m) and math.isfinite(self.offset_x_m)):
            raise InputDataError(
                f"LeadingEdgeMeasurement has a non-finite value: x = {self.leading_edge_x_m} m, "
                f"offset = {self.offset_x_m} m"
            )
        if not _positive(self.std_m):
            raise InputDataError(f"LeadingEdgeMeasurement.std_m must be a finite std > 0, got {self.std_m}")


Measurement: TypeAlias = "PoseMeasurement | LeadingEdgeMeasurement"


@dataclass(frozen=True, eq=False)
class UpdateResult:
    """What one update did.

    Attributes:
        t_s: time of the measurement, s.
        kind: "pose", "position" (no yaw, or yaw ignored by the symmetry) or "leading_edge".
        innovation: (m,) measurement minus the followed prediction, in the measurement's order (x, y, yaw)
            and units; yaw at the symmetry-equivalent nearest the prediction.
        innovation_covariance: (m, m) its covariance ``H P Hᵀ + R``.
        mahalanobis_sq: squared Mahalanobis distance of the innovation.
        gate: the chi-square threshold it was compared with.
        departed: ``mahalanobis_sq > gate``.
        explanation: after this update, the hypothesis the track follows to explain a departure (the
            update that ends the window still reports its verdict), else None.
        motion_changed: the track switched to "motion_change" at this update.
        applied: the measurement entered the followed estimate (False for a departure followed as
            "outlier"; a later switch to another hypothesis applies it after all).
        yaw_used: the measurement's yaw entered the update.
        estimate: the track after the update.
    """

    t_s: float
    kind: Literal["pose", "position", "leading_edge"]
    innovation: FloatArray
    innovation_covariance: FloatArray
    mahalanobis_sq: float
    gate: float
    departed: bool
    explanation: Explanation | None
    motion_changed: bool
    applied: bool
    yaw_used: bool
    estimate: PlanarEstimate


@dataclass(frozen=True, eq=False)
class VelocityChange:
    """The tracked velocity against a reference (the belt velocity a plan assumed).

    Attributes:
        delta_xy_m_s: (2,) tracked minus reference velocity in the world frame, m/s.
        mahalanobis_sq: its squared Mahalanobis distance under the tracked plus the reference covariance.
        gate: the chi-square threshold (2 dof, the policy's ``gate_probability``).
        changed: ``mahalanobis_sq > gate``.
    """

    delta_xy_m_s: FloatArray
    mahalanobis_sq: float
    gate: float
    changed: bool


def _check_covariance(cov: FloatArray, dim: int, what: str) -> FloatArray:
    if cov.shape != (dim, dim):
        raise InputDataError(f"{what} covariance must have shape ({dim}, {dim}), got {cov.shape}")
    if not np.all(np.isfinite(cov)):
        raise InputDataError(f"{what} covariance has a non-finite entry")
    if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-15):
        raise InputDataError(f"{what} covariance is not symmetric")
    try:
        np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise InputDataError(
            f"{what} covariance is not positive definite (diagonal {np.diag(cov).tolist()}): "
            "variances must be > 0"
        ) from None
    return cov


@functools.lru_cache(maxsize=64)
def _chi2_gate(probability: float, dof: int) -> float:
    return float(chi2.ppf(probability, dof))


# --- Kalman filter internals -------------------------------------------------------------------------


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


# --- tracks ------------------------------------------------------------------------------------------


class ObjectTrack:
    """A constant-velocity Kalman filter on one object's planar pose (see the module docstring).

    Args:
        t_s: time of the initial state, s.
        state: (6,) initial ``(x, y, yaw, vx, vy, vyaw)``, world frame, SI units.
        covariance: (6, 6) its covariance, symmetric positive definite.
        symmetry: how the yaw is observed.
        T_planar_object: (4, 4) the object's pose in its planar frame (height, roll, pitch); None: the
            identity (origin on the belt plane, upright).
        config: the tracker's settings; the defaults when None.

    Raises:
        InputDataError: a non-finite time or state, a covariance that is not SPD, an unknown symmetry.
    """

    def __init__(
        self,
        t_s: float,
        state: ArrayLike,
        covariance: ArrayLike,
        symmetry: PlanarSymmetry = "none",
        T_planar_object: ArrayLike | None = None,
        config: ObjectTrackerConfig | None = None,
    ) -> None:
        if not math.isfinite(t_s):
            raise InputDataError(f"track start time must be finite, got {t_s}")
        if symmetry not in _SYMMETRIES:
            raise InputDataError(f"unknown symmetry {symmetry!r}: use one of {_SYMMETRIES}")
        s = np.array(state, dtype=float)
        if s.shape != (6,) or not np.all(np.isfinite(s)):
            raise InputDataError(f"track state must be 6 finite values (x, y, yaw, vx, vy, vyaw), got {s}")
        s[_YAW] = wrap_angle(float(s[_YAW]))
        self._config = config if config is not None else ObjectTrackerConfig()
        self._symmetry: PlanarSymmetry = symmetry
        T = np.eye(4) if T_planar_object is None else _rigid(T_planar_object, "T_planar_object")
        self._T_planar_object = _frozen(T)
        self._t_s = float(t_s)
        self._s = s
        self._P = _check_covariance(np.array(covariance, dtype=float), 6, "track")
        self._window: _Window | None = None
        self._departures = 0
        self._motion_changes = 0

    @classmethod
    def init_from_observation(
        cls,
        t_s: float,
        T_world_object: ArrayLike,
        belt_velocity_m_s: float,
        symmetry: PlanarSymmetry = "none",
        config: ObjectTrackerConfig | None = None,
        position_std_m: float | None = None,
        yaw_std_rad: float | None = None,
        velocity_std_m_s: float | None = None,
    ) -> ObjectTrack:
        """A track started from the global view's registered pose and the belt-speed estimate.

        The object rides the belt: ``vx = belt_velocity_m_s``, ``vy = vyaw = 0``. Its height, roll and
        pitch go into ``T_planar_object``; its yaw starts as the angle of the nearest z rotation.

        Args:
            t_s: time of the observation, s.
            T_world_object: (4, 4) the registered pose (``T_world_model``).
            belt_velocity_m_s: the belt speed along world +x, m/s.
            symmetry: how the yaw is observed (see :func:`planar_symmetry`).
            config: the tracker's settings; the defaults when None.
            position_std_m: std of x and y, m; ``config.noise.initial_position_std_m`` when None.
            yaw_std_rad: std of yaw, rad; ``config.noise.initial_yaw_std_rad`` when None.
            velocity_std_m_s: std of vx and vy (e.g. the speed estimate's), m/s; the config's when None.
        """
        config = config if config is not None else ObjectTrackerConfig()
        T = _rigid(T_world_object, "T_world_object")
        if not math.isfinite(belt_velocity_m_s):
            raise InputDataError(f"belt_velocity_m_s must be finite, got {belt_velocity_m_s}")
        noise = config.noise
        pos_std = position_std_m if position_std_m is not None else noise.initial_position_std_m
        yaw_std = yaw_std_rad if yaw_std_rad is not None else noise.initial_yaw_std_rad
        vel_std = velocity_std_m_s if velocity_std_m_s is not None else noise.initial_velocity_std_m_s
        if not all(_positive(v) for v in (pos_std, yaw_std, vel_std)):
            raise InputDataError(f"initial stds must be finite and > 0, got {(pos_std, yaw_std, vel_std)}")
        yaw0 = _yaw_of_rotation(T[:3, :3])
        T_planar_object = make_transform(rot_z(-yaw0) @ T[:3, :3], (0.0, 0.0, T[2, 3]))
        state = (T[0, 3], T[1, 3], yaw0, belt_velocity_m_s, 0.0, 0.0)
        stds = (pos_std, pos_std, yaw_std, vel_std, vel_std, noise.initial_yaw_rate_std_rad_s)
        return cls(t_s, state, np.diag(np.square(stds)), symmetry, T_planar_object, config)

    @property
    def t_s(self) -> float:
        """Time of the last update (or of the initial state), s."""
        return self._t_s

    @property
    def symmetry(self) -> PlanarSymmetry:
        """How the yaw is observed."""
        return self._symmetry

    @property
    def config(self) -> ObjectTrackerConfig:
        """The tracker's settings."""
        return self._config

    @property
    def T_planar_object(self) -> FloatArray:
        """(4, 4) the object's pose in its planar frame (read-only)."""
        return self._T_planar_object

    @property
    def estimate(self) -> PlanarEstimate:
        """The estimate at the last update's time."""
        return self._estimate(self._t_s, self._s, self._P)

    @property
    def explanation(self) -> Explanation | None:
        """The hypothesis followed while a departure's window is open, else None."""
        return None if self._window is None else self._window.followed

    @property
    def departures(self) -> int:
        """Departed updates so far."""
        return self._departures

    @property
    def motion_changes(self) -> int:
        """Switches to "motion_change" so far."""
        return self._motion_changes

    def predict(self, t_s: float) -> PlanarEstimate:
        """The estimate at ``t_s`` (not before the last update), without changing the track.

        Raises:
            InputDataError: ``t_s`` is not finite or is before the last update.
        """
        t = self._checked_time(t_s, "prediction")
        s, P = _propagate(self._s, self._P, t - self._t_s, self._config.noise)
        return self._estimate(t, s, P)

    def pose_measurement(self, T_world_object: ArrayLike, std: MeasurementStd) -> PoseMeasurement:
        """A measurement from a registered pose (4, 4), yaw read relative to this track's reference."""
        return PoseMeasurement.from_transform(T_world_object, std, self._T_planar_object)

    def velocity_change(
        self, reference_velocity_xy_m_s: ArrayLike, reference_std_m_s: float = 0.0
    ) -> VelocityChange:
        """Whether the tracked velocity differs from a reference (e.g. the belt velocity in the plan).

        Args:
            reference_velocity_xy_m_s: (2,) the reference velocity in the world frame, m/s.
            reference_std_m_s: std of each reference component (e.g. the speed estimate's), m/s.
        """
        ref = np.asarray(reference_velocity_xy_m_s, dtype=float).reshape(2)
        if not np.all(np.isfinite(ref)) or not (
            math.isfinite(reference_std_m_s) and reference_std_m_s >= 0.0
        ):
            raise InputDataError(
                f"reference velocity must be finite, std >= 0; got {ref}, {reference_std_m_s}"
            )
        delta = self._s[_VX : _VY + 1] - ref
        cov = self._P[_VX : _VY + 1, _VX : _VY + 1] + reference_std_m_s**2 * np.eye(2)
        d2 = float(delta @ np.linalg.solve(cov, delta))
        gate = _chi2_gate(self._config.departure.gate_probability, 2)
        return VelocityChange(_frozen(delta), d2, gate, d2 > gate)

    def update(self, t_s: float, measurement: Measurement) -> UpdateResult:
        """Carry the track to ``t_s`` and fold in ``measurement`` (departures: :class:`DeparturePolicy`).

        Args:
            t_s: time of the measurement, s, not before the last update.
            measurement: a :class:`PoseMeasurement` or a :class:`LeadingEdgeMeasurement`.

        Returns:
            The innovation, its gate test, the explanation followed and the estimate after the update.

        Raises:
            InputDataError: ``t_s`` is not finite or is before the last update, or the measurement is of
                an unknown type (the track is unchanged).
        """
        t = self._checked_time(t_s, "observation")
        model = self._model(measurement)
        policy = self._config.departure
        gate = _chi2_gate(policy.gate_probability, len(model.z))
        window = self._window
        before = None if window is None else window.followed
        if window is None:
            test = self._test(self._s, self._P, t, model)
            if test.d2 > gate and policy.response != "accept":
                window = self._open_window(test, model)
            else:
                self._s, self._P = _kalman(test.s, test.P, model, test.innovation)
        else:
            tests = {name: self._test(h.s, h.P, t, model) for name, h in window.hypotheses.items()}
            test = tests[window.followed]
            if all(tt.d2 > gate for tt in tests.values()):
                window = self._open_window(test, model)  # nothing explains it: a new departure
            else:
                for name, h in window.hypotheses.items():
                    h.log_likelihood += tests[name].log_likelihood
                    h.s, h.P = _kalman(tests[name].s, tests[name].P, model, tests[name].innovation)
                best = max(window.hypotheses, key=lambda n: window.hypotheses[n].log_likelihood)
                lead = (
                    window.hypotheses[best].log_likelihood - window.hypotheses[window.followed].log_likelihood
                )
                if lead > policy.switch_margin_nats:
                    window.followed = best
                window.updates += 1
        if window is not None:
            followed = window.hypotheses[window.followed]
            self._s, self._P = followed.s.copy(), followed.P.copy()
            self._window = window if window.updates < policy.window_updates else None
        departed = test.d2 > gate
        motion_changed = (
            window is not None and window.followed == "motion_change" and before != "motion_change"
        )
        self._departures += int(departed)
        self._motion_changes += int(motion_changed)
        self._t_s = t
        return UpdateResult(
            t_s=t,
            kind=model.kind,
            innovation=_frozen(test.innovation),
            innovation_covariance=_frozen(test.S),
            mahalanobis_sq=test.d2,
            gate=gate,
            departed=departed,
            explanation=None if window is None else window.followed,
            motion_changed=motion_changed,
            applied=not (
                departed and window is not None and window.updates == 0 and window.followed == "outlier"
            ),
            yaw_used=model.yaw_row is not None,
            estimate=self.estimate,
        )

    # --- internals --------------------------------------------------------------------------------

    def _checked_time(self, t_s: float, what: str) -> float:
        t = float(t_s)
        if not math.isfinite(t):
            raise InputDataError(f"{what} time must be finite, got {t_s}")
        if t < self._t_s:
            raise InputDataError(
                f"{what} at t = {t:.6f} s is before the track's last update at {self._t_s:.6f} s; the "
                "tracker does not retrodict: feed observations in time order and drop late ones"
            )
        return t

    def _test(self, s: FloatArray, P: FloatArray, t_s: float, model: _Model) -> _Test:
        s, P = _propagate(s, P, t_s - self._t_s, self._config.noise)
        innovation = model.z - (model.H @ s + model.offset)
        if model.yaw_row is not None:
            period = _YAW_PERIOD_RAD[self._symmetry]
            assert period is not None
            innovation[model.yaw_row] = wrap_angle(float(innovation[model.yaw_row]), period)
        S = model.H @ P @ model.H.T + model.R
        S = 0.5 * (S + S.T)
        return _Test(s, P, innovation, S, float(innovation @ np.linalg.solve(S, innovation)))

    def _open_window(self, test: _Test, model: _Model) -> _Window:
        """The hypotheses explaining a departure, each from the prediction ``test.s, test.P``."""
        policy = self._config.departure
        position_xy = model.H[:, _X : _Y + 1].T @ test.innovation
        norm = float(np.linalg.norm(position_xy))
        direction = position_xy / norm if norm > 0.0 else None
        s_push, P_push = _relocated(test, model)
        P_moved = _with_velocity_std_along(P_push, direction, policy.motion_change_velocity_std_m_s)
        hypotheses: dict[Explanation, _Hypothesis] = {
            "push": _Hypothesis(s_push, P_push),
            "motion_change": _Hypothesis(s_push.copy(), P_moved),
            "outlier": _Hypothesis(test.s, test.P),
        }
        return _Window(hypotheses, "push" if policy.response == "relocate" else "outlier")

    def _estimate(self, t_s: float, s: FloatArray, P: FloatArray) -> PlanarEstimate:
        return PlanarEstimate(t_s, _frozen(s), _frozen(P), self._T_planar_object, self._symmetry)

    def _model(self, m: Measurement) -> _Model:
        if isinstance(m, LeadingEdgeMeasurement):
            H = np.zeros((1, 6))
            H[0, _X] = 1.0
            z, R = np.array([m.leading_edge_x_m]), np.array([[m.std_m**2]])
            return _Model("leading_edge", z, H, R, np.array([m.offset_x_m]), None)
        if not isinstance(m, PoseMeasurement):
            raise InputDataError(
                f"unknown measurement type {type(m).__name__}: use PoseMeasurement or LeadingEdgeMeasurement"
            )
        if m.yaw_rad is not None and _YAW_PERIOD_RAD[self._symmetry] is not None:
            z = np.array([m.x_m, m.y_m, m.yaw_rad])
            return _Model("pose", z, np.eye(6)[[_X, _Y, _YAW]], np.array(m.covariance), np.zeros(3), 2)
        R = np.array(m.covariance[:2, :2])
        return _Model("position", np.array([m.x_m, m.y_m]), np.eye(6)[[_X, _Y]], R, np.zeros(2), None)


class ObjectTracks:
    """The tracks of the objects of one task cycle, by name, sharing one config.

    Args:
        config: the tracker's settings; the defaults when None.
    """

    def __init__(self, config: ObjectTrackerConfig | None = None) -> None:
        self._config = config if config is not None else ObjectTrackerConfig()
        self._tracks: dict[str, ObjectTrack] = {}

    @property
    def config(self) -> ObjectTrackerConfig:
        """The shared settings."""
        return self._config

    def create(
        self,
        name: str,
        t_s: float,
        T_world_object: ArrayLike,
        belt_velocity_m_s: float,
        symmetry: PlanarSymmetry = "none",
        velocity_std_m_s: float | None = None,
        replace: bool = False,
    ) -> ObjectTrack:
        """Start the track of ``name`` (see :meth:`ObjectTrack.init_from_observation`).

        Args:
            name: the object's name, unique in the cycle.
            t_s: time of the observation, s.
            T_world_object: (4, 4) its registered pose in the world frame.
            belt_velocity_m_s: belt speed along world +x, m/s.
            symmetry: how its yaw is observed.
            velocity_std_m_s: std of the belt speed estimate, m/s; the config's when None.
            replace: start afresh over an existing track of that name instead of raising.

        Raises:
            InputDataError: the name is taken (and ``replace`` is False), or the observation is bad.
        """
        if name in self._tracks and not replace:
            raise InputDataError(f"a track named {name!r} exists; pass replace=True to start it afresh")
        track = ObjectTrack.init_from_observation(
            t_s, T_world_object, belt_velocity_m_s, symmetry, self._config, velocity_std_m_s=velocity_std_m_s
        )
        self._tracks[name] = track
        return track

    def get(self, name: str) -> ObjectTrack:
        """The track of ``name``; raises :class:`InputDataError` naming the tracked objects if none."""
        if name not in self._tracks:
            raise InputDataError(f"no track named {name!r}; tracked: {sorted(self._tracks)}")
        return self._tracks[name]

    def remove(self, name: str) -> None:
        """Stop tracking ``name`` (grasped, or off the belt)."""
        self.get(name)
        del self._tracks[name]

    def update(self, name: str, t_s: float, measurement: Measurement) -> UpdateResult:
        """Update the track of ``name`` (see :meth:`ObjectTrack.update`)."""
        return self.get(name).update(t_s, measurement)

    def predict_all(self, t_s: float) -> dict[str, PlanarEstimate]:
        """Every track's estimate at ``t_s``, by name; no track changes."""
        return {name: track.predict(t_s) for name, track in self._tracks.items()}

    def __contains__(self, name: object) -> bool:
        return name in self._tracks

    def __len__(self) -> int:
        return len(self._tracks)

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._tracks))
