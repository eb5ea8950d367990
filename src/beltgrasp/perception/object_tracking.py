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
(:class:`~beltgrasp.perception.object_track_types.PoseMeasurement`); the local view's leading edge, the
world x of the clutter's front modelled as ``x + offset_x_m``
(:class:`~beltgrasp.perception.object_track_types.LeadingEdgeMeasurement`).

Yaw (:data:`~beltgrasp.geometry.planar.PlanarSymmetry`): "none" has period 2π; "box" looks the same
turned by π (a box, a cylinder lying on its side): a measurement is taken at its equivalent nearest the
prediction; "cylinder" (upright) and "sphere" have no observable yaw: yaw measurements are ignored, and
the yaw state is kept (its variance growing) but never shrunk by them. Yaw is read from a rotation as
the angle of the z rotation nearest to it (Frobenius norm) relative to the track's reference, so it
stays defined for objects lying on their side.

Time. :meth:`ObjectTrack.predict` never changes the track; :meth:`ObjectTrack.update` moves it forward
(several measurements may share one time). A measurement or prediction before the last update raises
:class:`~beltgrasp.errors.InputDataError`: the filter does not retrodict; feed observations in time order.

Departures (:class:`~beltgrasp.perception.object_track_config.DeparturePolicy`). A measurement whose
innovation lies outside the chi-square gate is a departure. One departure cannot say whether the object
was pushed, the motion changed (a belt-speed step) or the measurement is wrong, but the next few
measurements can: the track then runs three hypotheses side by side ("push": the measured components
take the measurement, the velocity is kept; "motion_change": the same with the velocity free along the
jump; "outlier": the measurement is dropped), scores each on the measurements that follow by their
likelihood, and follows the best once it leads by a margin. The default follows "push" at once, so a
pushed object is tracked at its new place from the departure on.

Step of the method: the tracker closes the loop of dynamic grasping (step 5, Algorithm 1), fed by
the global view's registrations (step 2) and the local view (step 4). This module is the filter on one
object (:class:`ObjectTrack`); its settings are in :mod:`~beltgrasp.perception.object_track_config`,
its value types in :mod:`~beltgrasp.perception.object_track_types`, the predict/update math in
:mod:`~beltgrasp.perception.object_track_filter`, the departure hypotheses in
:mod:`~beltgrasp.perception.object_track_departures`, the planar geometry in
:mod:`beltgrasp.geometry.planar`, and the tracks of one task cycle in
:mod:`~beltgrasp.perception.object_tracks`.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.planar import PlanarSymmetry, as_rigid_transform, wrap_angle, yaw_of_rotation
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.perception.object_track_config import MeasurementStd, ObjectTrackerConfig, _positive
from beltgrasp.perception.object_track_departures import (
    _Hypothesis,
    _relocated,
    _Window,
    _with_velocity_std_along,
)
from beltgrasp.perception.object_track_filter import _chi2_gate, _kalman, _Model, _propagate, _Test
from beltgrasp.perception.object_track_types import (
    _VX,
    _VY,
    _X,
    _Y,
    _YAW,
    Explanation,
    LeadingEdgeMeasurement,
    Measurement,
    PlanarEstimate,
    PoseMeasurement,
    UpdateResult,
    VelocityChange,
    _check_covariance,
    _frozen,
)

FloatArray = NDArray[np.float64]

_SYMMETRIES = ("none", "box", "cylinder", "sphere")
_YAW_PERIOD_RAD: dict[str, float | None] = {
    "none": 2 * math.pi,
    "box": math.pi,
    "cylinder": None,
    "sphere": None,
}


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
        T = np.eye(4) if T_planar_object is None else as_rigid_transform(T_planar_object, "T_planar_object")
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
        T = as_rigid_transform(T_world_object, "T_world_object")
        if not math.isfinite(belt_velocity_m_s):
            raise InputDataError(f"belt_velocity_m_s must be finite, got {belt_velocity_m_s}")
        noise = config.noise
        pos_std = position_std_m if position_std_m is not None else noise.initial_position_std_m
        yaw_std = yaw_std_rad if yaw_std_rad is not None else noise.initial_yaw_std_rad
        vel_std = velocity_std_m_s if velocity_std_m_s is not None else noise.initial_velocity_std_m_s
        if not all(_positive(v) for v in (pos_std, yaw_std, vel_std)):
            raise InputDataError(f"initial stds must be finite and > 0, got {(pos_std, yaw_std, vel_std)}")
        yaw0 = yaw_of_rotation(T[:3, :3])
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

    def follow_belt(
        self, t_s: float, shift_x_m: float, shift_std_m: float, speed_m_s: float, speed_std_m_s: float
    ) -> None:
        """Carry the track to ``t_s`` and move it with a belt whose speed was seen to change.

        Another object on the belt showed it: the clutter rides the belt as one, so this object is
        ``shift_x_m`` further along than its own track says (the travel the old speed missed), and from
        now moves at ``speed_m_s``. Its x variance grows by ``shift_std_m²``; vx takes ``speed_std_m_s²``
        and loses its correlations. An open departure window is closed: its hypotheses predate this.

        Raises:
            InputDataError: ``t_s`` is not finite or is before the last update, or a value is not finite
                or a std is not > 0.
        """
        t = self._checked_time(t_s, "belt change")
        values = (shift_x_m, shift_std_m, speed_m_s, speed_std_m_s)
        if not all(math.isfinite(v) for v in values) or shift_std_m <= 0.0 or speed_std_m_s <= 0.0:
            raise InputDataError(f"a belt change needs finite values and stds > 0, got {values}")
        s, P = _propagate(self._s, self._P, t - self._t_s, self._config.noise)
        s[_X] += shift_x_m
        s[_VX] = speed_m_s
        P[_VX, :] = 0.0
        P[:, _VX] = 0.0
        P[_VX, _VX] = speed_std_m_s**2
        P[_X, _X] += shift_std_m**2
        self._s, self._P, self._t_s = s, 0.5 * (P + P.T), t
        self._window = None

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
