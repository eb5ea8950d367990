"""Tests for the key times, the paper's eq. 2 and our least-squares speed on synthetic sequences."""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from belt_scene import BeltScene, intrinsics, scene_for
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrasp.errors import InputDataError
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.speed import estimate_speed
from beltgrasp.perception.speed_eq2 import speed_eq2
from beltgrasp.perception.speed_fit import speed_least_squares
from beltgrasp.perception.speed_plot import plot_speed_trials
from beltgrasp.perception.speed_types import ClutterNotObservedError, SpeedConfig, SpeedEstimate
from beltgrasp.perception.tracking import TrackerConfig, TrackObservation

FPS_HZ = 30.0
PERIOD_S = 1.0 / FPS_HZ
MIN_HEIGHT_M = 0.01
# A front face is detected once it stands clear of the threshold by the depth noise (σ = 0.46 mm at 0.34 m):
# the true entry time is that of the face at this height crossing the image's edge ray.
ENTRY_HEIGHT_M = MIN_HEIGHT_M + 3 * 0.001 * (0.34 / 0.5) ** 2
SMALL = SpeedConfig(tracker=TrackerConfig(min_height_m=MIN_HEIGHT_M, min_blob_area_px=15))


def _run(
    scene: BeltScene, rng: np.random.Generator, config: SpeedConfig
) -> tuple[SpeedEstimate, SpeedEstimate]:
    return estimate_speed(scene.stream(0.0, scene.t_centre_s() + 0.5, FPS_HZ, rng), config)


def test_eq2_against_a_value_computed_by_hand() -> None:
    # d = (0.34 + 0.30) / 2 = 0.32 m; angle = (0.5 + (2 - 3) / 480) * 42° = 0.4979167 * 0.7330383 rad
    # = 0.3649920 rad; tan = 0.3821129; distance = 0.32 * 0.3821129 = 0.1222761 m; / (3.4 - 1.0) s.
    v = speed_eq2(0.34, 0.30, 3.0, 2.0, 480, math.radians(42.0), 1.0, 3.4)
    assert v == pytest.approx(0.0509484, abs=1e-7)


@settings(max_examples=50, deadline=None)
@given(
    d_m=st.floats(0.1, 1.0),
    dh_px=st.floats(0.0, 20.0),
    alpha_deg=st.floats(20.0, 90.0),
    dt_s=st.floats(0.1, 10.0),
)
def test_eq2_is_the_pinhole_edge_to_centre_distance_when_overshoots_cancel(
    d_m: float, dh_px: float, alpha_deg: float, dt_s: float
) -> None:
    alpha = math.radians(alpha_deg)
    v = speed_eq2(d_m, d_m, dh_px, dh_px, 480, alpha, 2.0, 2.0 + dt_s)
    assert v == pytest.approx(d_m * math.tan(alpha / 2.0) / dt_s, rel=1e-12)
    # The overshoot correction is weighted alpha / sin(alpha) times the pinhole's (docstring claim).
    eps = 1e-3
    slope_eq2 = (
        speed_eq2(d_m, d_m, 0.0, eps, 480, alpha, 0.0, 1.0)
        - speed_eq2(d_m, d_m, 0.0, 0.0, 480, alpha, 0.0, 1.0)
    ) / eps
    slope_pinhole = d_m * math.tan(alpha / 2.0) * 2.0 / 480
    assert slope_eq2 / slope_pinhole == pytest.approx(alpha / math.sin(alpha), rel=1e-4)


def test_eq2_rejects_t2_not_after_t1() -> None:
    with pytest.raises(InputDataError, match="t_2 > t_1"):
        speed_eq2(0.3, 0.3, 1.0, 1.0, 480, 0.7, 2.0, 2.0)


@pytest.mark.parametrize("speed_m_s", [0.055, 0.11, 0.20, 0.30])
def test_key_times_speed_and_p2_on_a_synthetic_sequence(speed_m_s: float) -> None:
    rng = np.random.default_rng(int(speed_m_s * 1000))
    scene = scene_for(speed_m_s, rng, 320, 240, n_boxes=3, top_height_m=0.05)
    eq2, ours = _run(scene, rng, SMALL)
    assert 0.0 <= eq2.t_1_s - scene.t_entry_s(ENTRY_HEIGHT_M) <= PERIOD_S
    assert abs(eq2.t_2_s - scene.t_centre_s()) <= PERIOD_S
    assert eq2.dh_1_px >= 1 and eq2.dh_2_px >= 0
    assert ours.speed_m_s == pytest.approx(speed_m_s, rel=0.005)
    assert ours.std_m_s < 0.002 * speed_m_s
    front_x_m = scene.front_x_m(ours.t_2_s)
    assert abs(ours.p_2_world[0] - front_x_m) < 0.005
    assert abs(eq2.p_2_world[0] - front_x_m) < 0.005
    # Eq. 2 is biased as its docstring says: depth averaging shortens a box's travel by (d1-d2)/(2 d1).
    assert eq2.d_1_m > eq2.d_2_m
    predicted_m_s = speed_m_s * (eq2.d_1_m + eq2.d_2_m) / (2.0 * eq2.d_1_m)
    assert eq2.speed_m_s == pytest.approx(predicted_m_s, rel=0.02)
    assert ours.frames_used >= int(0.8 * (eq2.t_2_s - eq2.t_1_s) * FPS_HZ)


def test_full_resolution_d435_sequence() -> None:
    rng = np.random.default_rng(640)
    scene = scene_for(0.30, rng, 640, 480, n_boxes=2, top_height_m=0.04)
    eq2, ours = _run(scene, rng, SpeedConfig())
    assert 0.0 <= eq2.t_1_s - scene.t_entry_s(ENTRY_HEIGHT_M) <= PERIOD_S
    assert abs(eq2.t_2_s - scene.t_centre_s()) <= PERIOD_S
    assert ours.speed_m_s == pytest.approx(0.30, rel=0.005)
    assert abs(ours.p_2_world[0] - scene.front_x_m(ours.t_2_s)) < 0.005


def test_flat_clutter_makes_eq2_accurate() -> None:
    rng = np.random.default_rng(5)
    scene = scene_for(0.11, rng, 320, 240, n_boxes=1, top_height_m=0.015)
    eq2, _ = _run(scene, rng, SMALL)
    assert eq2.speed_m_s == pytest.approx(0.11, rel=0.02)


def test_dropped_and_zero_depth_frames_are_reported(caplog: pytest.LogCaptureFixture) -> None:
    rng = np.random.default_rng(6)
    scene = scene_for(0.11, rng, 320, 240, n_boxes=2)
    t_mid_s = 0.5 * (scene.t_entry_s(ENTRY_HEIGHT_M) + scene.t_centre_s())

    def damaged() -> Iterator[RGBDFrame]:
        for k, frame in enumerate(scene.stream(0.0, scene.t_centre_s() + 0.5, FPS_HZ, rng)):
            if k == 3:
                continue  # dropped before entry
            if abs(frame.stamp_s - t_mid_s) < PERIOD_S / 2:
                continue  # dropped while tracking
            if abs(frame.stamp_s - t_mid_s - 2 * PERIOD_S) < PERIOD_S / 2:
                frame = dataclasses.replace(frame, depth_m=np.zeros_like(frame.depth_m))
            yield frame

    with caplog.at_level(logging.WARNING, logger="beltgrasp.perception"):
        eq2, ours = estimate_speed(damaged(), SMALL)
    assert eq2.dropped_frames == ours.dropped_frames == 2
    assert eq2.zero_depth_frames == ours.zero_depth_frames == 1
    assert "dropped" in caplog.text and "valid depth" in caplog.text
    assert ours.speed_m_s == pytest.approx(0.11, rel=0.005)


def test_clutter_that_never_enters_or_never_reaches_the_centre_raises() -> None:
    rng = np.random.default_rng(7)
    K = intrinsics(160, 120)
    config = SpeedConfig(tracker=TrackerConfig(min_blob_area_px=10))
    empty = BeltScene(0.11, (), K)
    with pytest.raises(ClutterNotObservedError, match="never entered"):
        estimate_speed(empty.stream(0.0, 0.3, FPS_HZ, rng), config)
    scene = scene_for(0.11, rng, 160, 120, n_boxes=1)
    with pytest.raises(ClutterNotObservedError, match="never reached"):
        estimate_speed(
            scene.stream(0.0, 0.5 * (scene.t_entry_s(0.01) + scene.t_centre_s()), FPS_HZ, rng), config
        )
    with pytest.raises(ClutterNotObservedError, match="already in view"):
        t0 = scene.t_entry_s(0.01) + 0.2
        strict = dataclasses.replace(config, fit_without_entry=False)
        estimate_speed(scene.stream(t0, scene.t_centre_s() + 0.2, FPS_HZ, rng), strict)
    with pytest.raises(ClutterNotObservedError, match="empty"):
        estimate_speed(iter(()), config)


def test_a_clutter_already_in_view_is_fitted_from_the_first_frame_without_eq2() -> None:
    # The stages before local detection took longer than the clutter needed to reach the view (as at
    # 22 cm/s and faster): our fit starts at the first frame; eq. 2, which needs the entry, has no value.
    rng = np.random.default_rng(11)
    scene = scene_for(0.22, rng, n_boxes=2)
    t0 = scene.t_entry_s(ENTRY_HEIGHT_M) + 0.15
    eq2, ours = estimate_speed(scene.stream(t0, scene.t_centre_s() + 0.3, FPS_HZ, rng), SMALL)
    assert not ours.entry_seen and not eq2.entry_seen
    assert ours.t_1_s == pytest.approx(t0, abs=PERIOD_S)
    assert ours.speed_m_s == pytest.approx(0.22, rel=0.01)
    assert ours.t_2_s == pytest.approx(scene.t_centre_s(), abs=2 * PERIOD_S)
    assert math.isnan(eq2.speed_m_s) and eq2.to_dict()["speed_m_s"] is None
    # Too few frames left before the centreline: the stream must start earlier.
    late = scene.t_centre_s() - 2 * PERIOD_S
    with pytest.raises(ClutterNotObservedError, match="fewer than 4 frames") as info:
        estimate_speed(scene.stream(late, scene.t_centre_s() + 0.3, FPS_HZ, rng), SMALL)
    assert info.value.reason == "already_in_view"


def test_least_squares_rejects_outlier_frames() -> None:
    rng = np.random.default_rng(8)
    K = intrinsics(320, 240)
    T = BeltScene(0.0, (), K).T_world_camera
    speed_m_s, depth_m = 0.11, 0.34
    t = np.arange(40) / FPS_HZ
    x_m = -0.12 + speed_m_s * t + rng.normal(0.0, 2e-4, t.size)
    x_m[[5, 17, 30]] += [0.03, -0.02, 0.05]  # a spurious blob, a jump, a glitch
    observations = [
        TrackObservation(
            stamp_s=float(ti),
            status="ok",
            bbox_px=(0, 0, 1, 1),
            lead_row_px=0,
            lead_u_px=K.cx_px,
            lead_v_px=float(K.cy_px + K.fy_px * xi / depth_m),
            lead_depth_m=depth_m,
            progress_px=1.0,
            entry_edge="top",
            height_px=K.height_px,
            clutter_area_px=1,
            valid_depth_fraction=1.0,
            T_world_camera=T,
        )
        for ti, xi in zip(t, x_m, strict=True)
    ]
    fit = speed_least_squares(observations, K, T, t_2_s=float(t[-1]))
    assert fit.outlier_frames == 3 and fit.frames_used == 37
    assert fit.speed_m_s == pytest.approx(speed_m_s, rel=0.01)
    assert fit.std_m_s < 1e-3
    assert fit.p_2_world[0] == pytest.approx(-0.12 + speed_m_s * t[-1], abs=5e-4)


def test_plot_speed_trials_writes_a_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    trials = [(5.5 + rng.normal(0, 0.2), 5.5 + rng.normal(0, 0.05)) for _ in range(10)]
    out = plot_speed_trials(trials, 5.5, tmp_path / "sub" / "speed.png")
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_least_squares_follows_a_switch_of_the_frontmost_object() -> None:
    # The leading point moves from a low object's front to a taller one's, 5 mm further ahead: the
    # track jumps by a constant offset, which must not tilt the fitted slope.
    K = intrinsics(320, 240)
    T = BeltScene(0.0, (), K).T_world_camera
    speed_m_s = 0.11
    t = np.arange(45) / FPS_HZ
    x_m = -0.12 + speed_m_s * t
    x_m[30:] += 0.005
    depth_m = np.where(np.arange(t.size) < 30, 0.34, 0.28)  # the taller object is nearer the camera
    observations = [
        TrackObservation(
            stamp_s=float(ti),
            status="ok",
            bbox_px=(0, 0, 1, 1),
            lead_row_px=0,
            lead_u_px=K.cx_px,
            lead_v_px=float(K.cy_px + K.fy_px * xi / di),
            lead_depth_m=float(di),
            progress_px=1.0,
            entry_edge="top",
            height_px=K.height_px,
            clutter_area_px=1,
            valid_depth_fraction=1.0,
            T_world_camera=T,
        )
        for ti, xi, di in zip(t, x_m, depth_m, strict=True)
    ]
    fit = speed_least_squares(observations, K, T, t_2_s=float(t[-1]))
    assert fit.speed_m_s == pytest.approx(speed_m_s, rel=1e-3)
    assert fit.p_2_world[0] == pytest.approx(x_m[-1], abs=5e-4)
