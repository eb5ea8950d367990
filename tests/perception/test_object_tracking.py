"""Tests for the per-object planar tracker: accuracy, consistency, departures, yaw, inputs.

Scenario unless a test says otherwise: an object starts 30 cm upstream at t = 0, registered in the global
view (5 mm, 0.05 rad error) with a belt-speed estimate 2 mm/s off (std); re-registered from pregrasp
poses at 4 Hz (3 mm, 0.03 rad). Statistics are over seeded runs, so every figure here is reproducible.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.planar import PlanarSymmetry, planar_pose, planar_symmetry, wrap_angle
from beltgrasp.geometry.se3 import make_transform, rot_x, rot_z
from beltgrasp.perception.object_track_config import (
    DeparturePolicy,
    MeasurementStd,
    ObjectTrackerConfig,
    TrackerNoise,
)
from beltgrasp.perception.object_track_types import LeadingEdgeMeasurement, PoseMeasurement
from beltgrasp.perception.object_tracking import ObjectTrack

CONFIG = ObjectTrackerConfig()
RATE_HZ = 4.0
X0_M, Y0_M, YAW0_RAD, Z0_M = -0.30, 0.02, 0.4, 0.03
POSE_STD = CONFIG.pregrasp  # 3 mm, 0.03 rad
SPEED_STD_M_S = 0.002
CHI2_2DOF_95 = 5.991


def _start(
    rng: np.random.Generator,
    speed_m_s: float,
    config: ObjectTrackerConfig = CONFIG,
    symmetry: PlanarSymmetry = "none",
) -> ObjectTrack:
    """A track from a noisy global-view pose and a noisy belt-speed estimate."""
    T = make_transform(
        rot_z(YAW0_RAD + rng.normal(0.0, 0.05)),
        (X0_M + rng.normal(0.0, 0.005), Y0_M + rng.normal(0.0, 0.005), Z0_M),
    )
    return ObjectTrack.init_from_observation(
        0.0, T, speed_m_s + rng.normal(0.0, SPEED_STD_M_S), symmetry, config
    )


def _observe(rng: np.random.Generator, x_m: float, y_m: float, yaw_rad: float = YAW0_RAD) -> PoseMeasurement:
    return PoseMeasurement.from_std(
        x_m + rng.normal(0.0, POSE_STD.position_m),
        y_m + rng.normal(0.0, POSE_STD.position_m),
        yaw_rad + rng.normal(0.0, POSE_STD.yaw_rad),
        POSE_STD,
    )


# --- accuracy and consistency --------------------------------------------------------------------


@pytest.mark.parametrize("speed_m_s", [0.055, 0.11])
def test_constant_velocity_prediction_two_seconds_ahead(speed_m_s: float) -> None:
    # 5 s of pregrasp observations at 4 Hz, then the prediction 2 s past the last one.
    runs, duration_s, ahead_s = 200, 5.0, 2.0
    errors_m, speed_errors_m_s, d2 = [], [], []
    for seed in range(runs):
        rng = np.random.default_rng([seed, int(speed_m_s * 1000)])
        track = _start(rng, speed_m_s)
        for k in range(1, int(duration_s * RATE_HZ) + 1):
            t = k / RATE_HZ
            track.update(t, _observe(rng, X0_M + speed_m_s * t, Y0_M))
        t_ahead = duration_s + ahead_s
        estimate = track.predict(t_ahead)
        truth = (X0_M + speed_m_s * t_ahead, Y0_M)
        errors_m.append(np.linalg.norm(estimate.position_xy_m - truth))
        speed_errors_m_s.append(np.linalg.norm(estimate.velocity_xy_m_s - (speed_m_s, 0.0)))
        d2.append(estimate.position_mahalanobis_sq(truth))
    errors = np.array(errors_m)
    # Measured at 5.5 / 11 cm/s: median 2.35 / 2.55 mm, 91.5 / 90.5% within 5 mm, 95th percentile
    # 5.4 / 5.5 mm, worst 8.4 / 9.5 mm (a noise tail at the last observation, taken for a push: see
    # DeparturePolicy). The 3 mm noise itself sets this: 20 observations leave ~1.3 mm per axis at 5 s.
    assert np.median(errors) < 3.0e-3
    assert np.mean(errors <= 5e-3) >= 0.85
    assert np.percentile(errors, 95) < 6.5e-3
    # Measured: 95th percentile 1.1 / 1.3 mm/s.
    assert np.percentile(speed_errors_m_s, 95) < 2e-3
    # A 2-sigma ellipse holds only 86.5% of a consistent 2-D Gaussian, the 95% ellipse (d² <= 5.99) 95%.
    # With q > 0 and a truly constant speed the filter is a little conservative (mean d² 1.5 / 1.7,
    # not 2). Measured: 2-sigma ellipse 91.0 / 91.0%, 95% ellipse 97.0 / 96.0%.
    d2_arr = np.array(d2)
    assert np.mean(d2_arr <= CHI2_2DOF_95) >= 0.90
    assert np.mean(d2_arr <= 4.0) >= 0.85


def test_covariance_is_consistent_when_the_truth_follows_the_model() -> None:
    # Truth driven by white acceleration of the filter's own density: the normalised errors must then
    # be chi-square with 2 dof (mean 2; 86.5% inside 2 sigma), neither over- nor under-confident.
    q = 1e-5
    config = ObjectTrackerConfig(noise=TrackerNoise(position_accel_psd_m2_s3=q))
    dt, n_obs, ahead_s, runs = 1.0 / RATE_HZ, 16, 2.0, 200

    def chol_q(h: float) -> np.ndarray:
        return np.linalg.cholesky(q * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]]))

    F = {h: np.array([[1.0, h], [0.0, 1.0]]) for h in (dt, ahead_s)}
    L = {h: chol_q(h) for h in (dt, ahead_s)}
    d2 = []
    for seed in range(runs):
        rng = np.random.default_rng(seed)
        track = _start(rng, 0.11, config)
        truth = np.array([[X0_M, 0.11], [Y0_M, 0.0]])  # rows x, y; columns (position, velocity)

        def step(truth: np.ndarray, h: float, rng: np.random.Generator = rng) -> np.ndarray:
            return truth @ F[h].T + rng.standard_normal((2, 2)) @ L[h].T

        for k in range(1, n_obs + 1):
            truth = step(truth, dt)
            track.update(k * dt, _observe(rng, truth[0, 0], truth[1, 0]))
        truth = step(truth, ahead_s)
        d2.append(track.predict(n_obs * dt + ahead_s).position_mahalanobis_sq(truth[:, 0]))
    d2_arr = np.array(d2)
    # Measured: mean 2.02, 2-sigma share 0.85, 95% share 0.975 (a share over 200 runs has a std of ~2%).
    assert 1.6 <= d2_arr.mean() <= 2.5
    assert 0.80 <= np.mean(d2_arr <= 4.0) <= 0.93
    assert np.mean(d2_arr <= CHI2_2DOF_95) >= 0.90


# --- departures ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("speed_m_s", "within_obs"), [(0.055, 16), (0.11, 10)])
def test_belt_speed_step_is_flagged_and_the_speed_reconverges(speed_m_s: float, within_obs: int) -> None:
    # +30% at t = 3 s; observations at 4 Hz until 8 s. "Converged after N": from the N-th observation
    # after the step on, the speed estimate stays within 5% of the new speed.
    runs, t_step_s, duration_s, new_speed = 100, 3.0, 8.0, 1.3 * speed_m_s
    converged_after, flagged, motion_changes = [], 0, 0
    for seed in range(runs):
        rng = np.random.default_rng([seed, 7])
        track = _start(rng, speed_m_s)
        within = []
        departed_after_step = False
        for k in range(1, int(duration_s * RATE_HZ) + 1):
            t = k / RATE_HZ
            x = X0_M + speed_m_s * min(t, t_step_s) + new_speed * max(0.0, t - t_step_s)
            result = track.update(t, _observe(rng, x, Y0_M))
            if t > t_step_s:
                departed_after_step |= result.departed
                within.append(abs(result.estimate.vx_m_s - new_speed) <= 0.05 * new_speed)
        flagged += departed_after_step
        motion_changes += track.motion_changes > 0
        last_out = max((i for i, ok in enumerate(within) if not ok), default=-1)
        converged_after.append(last_out + 2)  # 1-based index of the first observation of the good run
        assert track.velocity_change((speed_m_s, 0.0), SPEED_STD_M_S).changed
    # Measured at 5.5 / 11 cm/s: converged after a median 10 / 5 observations (90th percentile 15 / 8,
    # worst 21 / 12; 92 / 98% within 16 / 10); the first departure comes a median 4 / 2 observations
    # after the step and "motion_change" is followed from the 8th / 4th on, in every run.
    assert flagged == runs
    assert motion_changes >= 0.95 * runs
    assert np.mean(np.array(converged_after) <= within_obs) >= 0.85


@pytest.mark.parametrize("response", ["relocate", "accept"])
def test_a_push_across_the_belt_is_tracked_at_its_new_place_at_once(response: str) -> None:
    # A 3 cm push along y between the observations at 2.75 s and 3.0 s.
    config = dataclasses.replace(CONFIG, departure=DeparturePolicy(response=response))  # type: ignore[arg-type]
    speed, push_m, t_push_s, runs = 0.11, 0.03, 3.0, 100
    next_errors_y, stayed_push = [], 0
    for seed in range(runs):
        rng = np.random.default_rng([seed, 11])
        track = _start(rng, speed, config)
        for k in range(1, int(4.0 * RATE_HZ) + 1):
            t = k / RATE_HZ
            y = Y0_M + (push_m if t >= t_push_s else 0.0)
            result = track.update(t, _observe(rng, X0_M + speed * t, y))
            if t == t_push_s:
                assert result.departed
                next_errors_y.append(abs(track.predict(t + 1 / RATE_HZ).y_m - (Y0_M + push_m)))
        stayed_push += track.motion_changes == 0
    errors = np.array(next_errors_y)
    if response == "relocate":
        # The new y is the one measurement's (3 mm std). Measured: RMS 2.95 mm, median 1.9 mm, 90%
        # within 5 mm, worst 6.8 mm; 99% of the runs keep "push" (never "motion_change").
        assert np.sqrt(np.mean(errors**2)) < 3.5e-3
        assert np.mean(errors <= 5e-3) >= 0.85
        assert errors.max() < push_m / 2  # never averaged with the stale prediction
        assert stayed_push >= 0.95 * runs
    else:
        # The textbook filter averages the jump with the stale prediction: measured median 21 mm.
        assert np.median(errors) > push_m / 2


def test_a_wrong_registration_is_dropped_once_the_next_ones_disagree_with_it() -> None:
    rng = np.random.default_rng(5)
    speed = 0.11
    track = _start(rng, speed)
    twin = _start(np.random.default_rng(5), speed)  # sees the same measurements but the wrong one
    for k in range(1, 13):
        t = k / RATE_HZ
        m = _observe(rng, X0_M + speed * t, Y0_M)
        if k == 8:
            wrong = PoseMeasurement.from_std(m.x_m + 0.02, m.y_m - 0.015, m.yaw_rad, POSE_STD)
            result = track.update(t, wrong)
            assert result.departed and result.explanation == "push"
            continue
        result = track.update(t, m)
        twin.update(t, m)
    assert result.explanation == "outlier"
    np.testing.assert_allclose(track.estimate.state, twin.estimate.state, atol=1e-12)
    np.testing.assert_allclose(track.estimate.covariance, twin.estimate.covariance, atol=1e-15)


# --- yaw and symmetry ----------------------------------------------------------------------------


def test_a_box_seen_turned_by_pi_does_not_jump() -> None:
    # The registration picks either face of a box: a track fed every other yaw turned by π must end
    # where a track fed the same measurements unturned does.
    tracks = [_start(np.random.default_rng(2), 0.055, symmetry="box") for _ in range(2)]
    rng = np.random.default_rng(30)
    for k in range(1, 9):
        t = k / RATE_HZ
        m = _observe(rng, X0_M + 0.055 * t, Y0_M)
        assert m.yaw_rad is not None
        flipped = PoseMeasurement(
            m.x_m, m.y_m, wrap_angle(m.yaw_rad + (math.pi if k % 2 else 0.0)), m.covariance
        )
        results = [tracks[0].update(t, m), tracks[1].update(t, flipped)]
        assert results[1].departed == results[0].departed
        assert results[1].innovation[2] == pytest.approx(results[0].innovation[2], abs=1e-9)
    np.testing.assert_allclose(tracks[1].estimate.state, tracks[0].estimate.state, atol=1e-9)
    assert abs(wrap_angle(tracks[1].estimate.yaw_rad - YAW0_RAD, math.pi)) < 0.03


def test_the_same_flip_is_a_departure_without_symmetry() -> None:
    rng = np.random.default_rng(3)
    track = _start(rng, 0.055)
    result = track.update(0.25, _observe(rng, X0_M + 0.055 * 0.25, Y0_M, YAW0_RAD + math.pi))
    assert result.departed and abs(abs(result.innovation[2]) - math.pi) < 0.2


@pytest.mark.parametrize("symmetry", ["cylinder", "sphere"])
def test_yaw_measurements_of_an_upright_cylinder_do_not_shrink_its_yaw_variance(
    symmetry: PlanarSymmetry,
) -> None:
    rng = np.random.default_rng(4)
    track = _start(rng, 0.055, symmetry=symmetry)
    yaw_before = track.estimate.yaw_rad
    for k in range(1, 6):
        t = k / RATE_HZ
        predicted = track.predict(t)
        result = track.update(t, _observe(rng, X0_M + 0.055 * t, Y0_M, YAW0_RAD + 1.0))
        assert result.kind == "position" and not result.yaw_used
        assert result.estimate.covariance[2, 2] == pytest.approx(predicted.covariance[2, 2], rel=1e-12)
        assert result.estimate.std[0] < predicted.std[0]  # while its position is updated
    assert track.estimate.yaw_rad == pytest.approx(yaw_before, abs=1e-12)


def test_yaw_wraps_across_plus_minus_pi() -> None:
    # A slowly turning object (0.2 rad/s) whose yaw crosses +π → -π between the observations.
    rng = np.random.default_rng(6)
    rate_rad_s, yaw_start = 0.2, math.pi - 0.3
    stds = (0.005, 0.005, 0.05, 0.003, 0.003, 0.02)
    state = (X0_M, Y0_M, yaw_start, 0.055, 0.0, rate_rad_s + 0.01)
    track = ObjectTrack(0.0, state, np.diag(np.square(stds)))
    for k in range(1, 25):
        t = k / RATE_HZ
        yaw_true = wrap_angle(yaw_start + rate_rad_s * t)
        result = track.update(t, _observe(rng, X0_M + 0.055 * t, Y0_M, yaw_true))
        assert abs(result.innovation[2]) < 0.15  # never a 2π jump
        assert -math.pi <= result.estimate.yaw_rad < math.pi
    assert abs(wrap_angle(track.estimate.yaw_rad - wrap_angle(yaw_start + rate_rad_s * 6.0))) < 0.03
    assert track.estimate.vyaw_rad_s == pytest.approx(rate_rad_s, abs=0.03)
    assert track.departures == 0


def test_predicted_pose_keeps_height_roll_and_pitch_of_a_lying_object() -> None:
    # A can lying on its side (its axis along world y), yawed by 0.3 rad.
    T_world_can = make_transform(rot_z(0.3) @ rot_x(math.pi / 2), (X0_M, Y0_M, 0.033))
    assert planar_symmetry("cylinder", T_world_can) == "box"
    assert planar_symmetry("cylinder", make_transform(rot_z(0.3), (0, 0, 0.05))) == "cylinder"
    track = ObjectTrack.init_from_observation(1.0, T_world_can, 0.11, "box")
    np.testing.assert_allclose(track.estimate.T_world_object(), T_world_can, atol=1e-12)
    later = track.predict(3.0).T_world_object()
    np.testing.assert_allclose(later[:3, :3], T_world_can[:3, :3], atol=1e-12)
    np.testing.assert_allclose(later[:3, 3], T_world_can[:3, 3] + (0.22, 0.0, 0.0), atol=1e-12)
    # The registration may return the can rolled about its own axis: the yaw read stays the same.
    rolled = T_world_can @ make_transform(rot_z(1.1))
    assert track.estimate.yaw_rad == pytest.approx(0.3, abs=1e-12)
    assert planar_pose(rolled, track.T_planar_object)[2] == pytest.approx(0.3, abs=1e-12)
    turned = make_transform(rot_z(0.2)) @ rolled
    assert planar_pose(turned, track.T_planar_object)[2] == pytest.approx(0.5, abs=1e-12)


# --- leading edge --------------------------------------------------------------------------------


def test_leading_edge_updates_shrink_x_and_leave_y() -> None:
    rng = np.random.default_rng(8)
    track = _start(rng, 0.11)
    offset_m = 0.045  # the clutter's front is 4.5 cm ahead of this object's origin
    for k in range(1, 31):
        t = k / 30.0  # the local view's frame rate
        predicted = track.predict(t)
        x_lead = X0_M + 0.11 * t + offset_m + rng.normal(0.0, CONFIG.leading_edge_x_std_m)
        result = track.update(t, LeadingEdgeMeasurement(x_lead, offset_m, CONFIG.leading_edge_x_std_m))
        assert result.kind == "leading_edge"
        assert result.estimate.std[0] < predicted.std[0]
        assert result.estimate.covariance[1, 1] == pytest.approx(predicted.covariance[1, 1], rel=1e-12)
    # 30 frames of 2 mm: x within 1 mm (measured 0.3 mm, std 0.67 mm); y's std grew from 5 to 5.8 mm.
    assert abs(track.estimate.x_m - (X0_M + 0.11)) < 1e-3
    assert track.estimate.std[0] < 1.5e-3
    assert track.estimate.std[1] > 4.9e-3


def test_measurements_at_one_time_are_all_taken() -> None:
    track = ObjectTrack.init_from_observation(0.0, make_transform(translation=(X0_M, Y0_M, Z0_M)), 0.11)
    track.update(0.5, PoseMeasurement.from_std(X0_M + 0.055, Y0_M, None, POSE_STD))
    result = track.update(0.5, LeadingEdgeMeasurement(X0_M + 0.055 + 0.04, 0.04, 0.002))
    assert result.t_s == 0.5 and result.estimate.std[0] < 2.0e-3


# --- properties ----------------------------------------------------------------------------------

_measurement = st.one_of(
    st.tuples(
        st.just("pose"),
        st.floats(-0.05, 0.05),
        st.floats(-0.05, 0.05),
        st.floats(-math.pi, math.pi),
        st.floats(1e-4, 0.05),
    ),
    st.tuples(
        st.just("position"),
        st.floats(-0.05, 0.05),
        st.floats(-0.05, 0.05),
        st.just(0.0),
        st.floats(1e-4, 0.05),
    ),
    st.tuples(
        st.just("edge"), st.floats(-0.05, 0.05), st.floats(-0.1, 0.1), st.just(0.0), st.floats(1e-4, 0.05)
    ),
)


@settings(max_examples=60, deadline=None)
@given(
    steps=st.lists(st.tuples(st.floats(0.0, 1.5), _measurement), min_size=1, max_size=25),
    symmetry=st.sampled_from(["none", "box", "cylinder", "sphere"]),
    response=st.sampled_from(["relocate", "reject", "accept"]),
    ahead_s=st.floats(0.0, 10.0),
)
def test_predict_never_mutates_and_covariance_stays_spd(
    steps: list[tuple[float, tuple[str, float, float, float, float]]],
    symmetry: PlanarSymmetry,
    response: str,
    ahead_s: float,
) -> None:
    config = dataclasses.replace(CONFIG, departure=DeparturePolicy(response=response))  # type: ignore[arg-type]
    track = ObjectTrack.init_from_observation(
        0.0, make_transform(rot_z(0.5), (0.0, 0.0, 0.02)), 0.08, symmetry, config
    )
    t = 0.0
    for dt, (kind, a, b, yaw, std) in steps:
        t += dt
        before = track.estimate
        state, cov, t_before, explanation = (
            before.state.copy(),
            before.covariance.copy(),
            track.t_s,
            track.explanation,
        )
        prediction = track.predict(t + ahead_s)
        assert not prediction.state.flags.writeable and not prediction.covariance.flags.writeable
        np.testing.assert_array_equal(track.estimate.state, state)
        np.testing.assert_array_equal(track.estimate.covariance, cov)
        assert track.t_s == t_before and track.explanation == explanation
        x_true = 0.08 * t
        if kind == "pose":
            m: PoseMeasurement | LeadingEdgeMeasurement = PoseMeasurement.from_std(
                x_true + a, b, yaw, MeasurementStd(std, 10 * std)
            )
        elif kind == "position":
            m = PoseMeasurement.from_std(x_true + a, b, None, MeasurementStd(std, 1.0))
        else:
            m = LeadingEdgeMeasurement(x_true + a + b, b, std)
        P = track.update(t, m).estimate.covariance
        np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-15)
        assert np.linalg.eigvalsh(P).min() > 0.0
        assert -math.pi <= track.estimate.yaw_rad < math.pi


# --- bad input -----------------------------------------------------------------------------------


def test_bad_measurements_raise_input_data_errors() -> None:
    with pytest.raises(InputDataError, match="non-finite"):
        PoseMeasurement.from_std(float("nan"), 0.0, 0.0, POSE_STD)
    with pytest.raises(InputDataError, match="non-finite"):
        PoseMeasurement.from_std(0.0, 0.0, float("inf"), POSE_STD)
    with pytest.raises(InputDataError, match="positive definite"):
        PoseMeasurement(0.0, 0.0, 0.0, np.diag([1e-6, -1e-6, 1e-4]))
    with pytest.raises(InputDataError, match="symmetric"):
        PoseMeasurement(0.0, 0.0, None, np.array([[1e-6, 1e-7], [0.0, 1e-6]]))
    with pytest.raises(InputDataError, match="shape"):
        PoseMeasurement(0.0, 0.0, None, np.eye(3))
    with pytest.raises(InputDataError, match="std_m"):
        LeadingEdgeMeasurement(0.1, 0.02, -0.002)
    with pytest.raises(InputDataError, match="non-finite"):
        LeadingEdgeMeasurement(float("nan"), 0.02, 0.002)


def test_time_going_backwards_raises_and_leaves_the_track_unchanged() -> None:
    track = ObjectTrack.init_from_observation(0.0, np.eye(4), 0.11)
    track.update(1.0, PoseMeasurement.from_std(0.11, 0.0, 0.0, POSE_STD))
    state = track.estimate.state.copy()
    with pytest.raises(InputDataError, match="before the track's last update"):
        track.update(0.9, PoseMeasurement.from_std(0.1, 0.0, 0.0, POSE_STD))
    with pytest.raises(InputDataError, match="before the track's last update"):
        track.predict(0.5)
    with pytest.raises(InputDataError, match="finite"):
        track.update(float("nan"), PoseMeasurement.from_std(0.1, 0.0, 0.0, POSE_STD))
    with pytest.raises(InputDataError, match="unknown measurement type"):
        track.update(2.0, (0.1, 0.0))  # type: ignore[arg-type]
    assert track.t_s == 1.0
    np.testing.assert_array_equal(track.estimate.state, state)


def test_bad_starts_and_configs_raise() -> None:
    sheared = np.eye(4)
    sheared[0, 1] = 0.3
    with pytest.raises(InputDataError, match="rigid"):
        ObjectTrack.init_from_observation(0.0, sheared, 0.11)
    with pytest.raises(InputDataError, match="finite"):
        ObjectTrack.init_from_observation(0.0, np.eye(4), float("nan"))
    with pytest.raises(InputDataError, match="unknown symmetry"):
        ObjectTrack.init_from_observation(0.0, np.eye(4), 0.11, "cone")  # type: ignore[arg-type]
    with pytest.raises(InputDataError, match="positive definite"):
        ObjectTrack(0.0, np.zeros(6), -np.eye(6))
    with pytest.raises(ConfigError, match="gate_probability"):
        DeparturePolicy(gate_probability=1.0)
    with pytest.raises(ConfigError, match="response"):
        DeparturePolicy(response="ignore")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="position_accel_psd_m2_s3"):
        TrackerNoise(position_accel_psd_m2_s3=-1.0)
    with pytest.raises(ConfigError, match="position_m"):
        MeasurementStd(0.0, 0.03)


def test_following_the_belt_moves_the_track_and_sets_its_speed() -> None:
    track = ObjectTrack.init_from_observation(0.0, make_transform(np.eye(3), (X0_M, Y0_M, Z0_M)), 0.055)
    before = track.predict(2.0)
    # The belt was seen to have run slower: the object is 3 cm behind at t = 2 s, and moves at 4 cm/s.
    track.follow_belt(2.0, -0.03, 0.005, 0.04, 0.002)
    now = track.estimate
    assert now.x_m == pytest.approx(before.x_m - 0.03, abs=1e-9) and now.y_m == pytest.approx(before.y_m)
    assert now.vx_m_s == pytest.approx(0.04) and now.std[3] == pytest.approx(0.002)
    assert track.predict(3.0).x_m == pytest.approx(now.x_m + 0.04, abs=1e-9)
    assert now.std[0] > before.std[0]  # less sure where it is: the shift's own error added
    with pytest.raises(InputDataError, match="before"):
        track.follow_belt(1.0, 0.0, 0.001, 0.05, 0.001)
    with pytest.raises(InputDataError, match="stds > 0"):
        track.follow_belt(3.0, 0.0, 0.0, 0.05, 0.001)
