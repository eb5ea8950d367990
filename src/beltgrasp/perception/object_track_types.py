"""Value types of the per-object tracker (closing the loop of dynamic grasping, step 5 of the method).

The state layout ``(x, y, yaw, vx, vy, vyaw)``, the tracked estimate (:class:`PlanarEstimate`), the
measurements a track takes (:class:`PoseMeasurement`, :class:`LeadingEdgeMeasurement`) and what an
update or a velocity check reports (:class:`UpdateResult`, :class:`VelocityChange`). Arrays inside
them are read-only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.planar import PlanarSymmetry, planar_pose
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.perception.object_track_config import MeasurementStd, _positive

FloatArray = NDArray[np.float64]

Explanation = Literal["push", "motion_change", "outlier"]
"""An explanation of a departure (see :class:`~beltgrasp.perception.object_track_config.DeparturePolicy`)."""

_X, _Y, _YAW, _VX, _VY, _VYAW = range(6)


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
