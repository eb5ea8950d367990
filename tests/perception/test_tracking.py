"""Tests for the depth-difference clutter tracker on synthetic belt sequences."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from belt_scene import BeltScene, Box, intrinsics, scene_for

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import rot_z
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.speed_key_times import leading_point_world
from beltgrasp.perception.tracking import (
    ClutterTracker,
    TrackerConfig,
    belt_plane_depth,
    entry_edge_from_pose,
    fit_belt_plane_depth,
)

SMALL = TrackerConfig(min_blob_area_px=15)


def test_moving_textured_belt_alone_is_never_detected() -> None:
    rng = np.random.default_rng(0)
    for width, height, n in ((320, 240, 20), (640, 480, 3)):
        scene = BeltScene(speed_m_s=0.3, boxes=(), intrinsics=intrinsics(width, height), rgb_sigma=8.0)
        tracker = ClutterTracker(SMALL if width == 320 else TrackerConfig())
        frames = list(scene.stream(0.0, (n - 1) / 30.0, 30.0, rng))
        # The texture does move: consecutive colour frames differ almost everywhere.
        diff = np.abs(frames[1].rgb.astype(int) - frames[0].rgb.astype(int)).max(axis=2)
        assert (diff > 30).mean() > 0.5
        observations = [tracker.update(f) for f in frames]
        assert all(o.status == "no_clutter" and o.bbox_px is None for o in observations)


def test_box_is_tracked_with_bbox_and_leading_point_on_its_front_face() -> None:
    rng = np.random.default_rng(1)
    K = intrinsics(320, 240)
    box = Box(front_x_m=-0.02, length_m=0.06, center_y_m=0.01, width_m=0.05, height_m=0.05)
    scene = BeltScene(speed_m_s=0.11, boxes=(box,), intrinsics=K)
    tracker = ClutterTracker(SMALL)
    tracker.update(scene.render(-5.0, rng))  # belt only: the background plane is fitted here
    obs = tracker.update(scene.render(0.0, rng))
    assert obs.status == "ok" and obs.bbox_px is not None and obs.entry_edge == "top"
    u0, v0, u1, v1 = obs.bbox_px
    # Projection of the box top's corners (camera 30 cm above it; u along +y, v along +x).
    fx, fy = K.fx_px, K.fy_px
    assert abs(u0 - (K.cx_px + fx * (0.01 - 0.025) / 0.30)) <= 2
    assert abs(u1 - (K.cx_px + fx * (0.01 + 0.025) / 0.30)) <= 2
    assert abs(v0 - (K.cy_px + fy * (-0.08) / 0.30)) <= 2
    assert abs(v1 - (K.cy_px + fy * (-0.02) / (0.35 - 0.01))) <= 2  # front face at the height threshold
    p = leading_point_world(obs, K, obs.T_world_camera)
    assert abs(p[0] - scene.front_x_m(0.0)) < 0.5e-3
    assert obs.lead_depth_m is not None and 0.30 < obs.lead_depth_m < 0.35 - 0.01 + 1e-3


def test_bottom_entry_is_inferred_from_the_pose() -> None:
    rng = np.random.default_rng(2)
    scene = scene_for(0.11, rng, 320, 240, n_boxes=1, entry="bottom")
    tracker = ClutterTracker(SMALL)
    frames = list(scene.stream(0.0, scene.t_centre_s(), 30.0, rng))
    observations = [tracker.update(f) for f in frames]
    seen = [o for o in observations if o.in_view]
    assert seen and all(o.entry_edge == "bottom" for o in seen)
    rows = [o.lead_row_px for o in seen]
    assert rows == sorted(rows, reverse=True)  # moving up the image
    assert seen[0].lead_row_px is not None and seen[0].lead_row_px > 230


def test_entry_edge_from_pose_rejects_a_camera_with_rows_across_the_motion() -> None:
    scene = BeltScene(speed_m_s=0.1, boxes=(), intrinsics=intrinsics(64, 48))
    T = scene.T_world_camera
    assert entry_edge_from_pose(T) == "top"
    T_turned = T.copy()
    T_turned[:3, :3] = rot_z(math.pi / 2) @ T[:3, :3]
    with pytest.raises(InputDataError, match="rotate the local observation pose"):
        entry_edge_from_pose(T_turned)


def test_zero_depth_frame_is_reported_not_fatal() -> None:
    rng = np.random.default_rng(3)
    scene = scene_for(0.11, rng, 160, 120, n_boxes=1)
    tracker = ClutterTracker(SMALL)
    frame = scene.render(0.0, rng)
    blank = dataclasses.replace(frame, depth_m=np.zeros_like(frame.depth_m))
    obs = tracker.update(blank)  # first frame: no background can be fitted yet either
    assert obs.status == "zero_depth" and obs.bbox_px is None
    assert tracker.update(frame).status == "no_clutter"
    assert tracker.update(blank).status == "zero_depth"


def test_fitted_belt_plane_matches_the_known_plane_despite_objects() -> None:
    rng = np.random.default_rng(4)
    K = intrinsics(160, 120)
    box = Box(front_x_m=0.03, length_m=0.06, center_y_m=0.0, width_m=0.06, height_m=0.05)
    scene = BeltScene(speed_m_s=0.0, boxes=(box,), intrinsics=K)
    frame = scene.render(0.0, rng)
    fitted = fit_belt_plane_depth(frame.depth_m, K)
    known = belt_plane_depth(K, frame.T_world_camera, 0.0)
    np.testing.assert_allclose(fitted, known, atol=2e-4)
    np.testing.assert_allclose(known, 0.35, atol=1e-6)  # top-down camera 35 cm above the belt


def test_tracker_rejects_a_frame_of_the_wrong_size() -> None:
    K = intrinsics(16, 12)
    frame = RGBDFrame(
        rgb=np.zeros((12, 16, 3), np.uint8),
        depth_m=np.zeros((10, 16), np.float32),
        T_world_camera=BeltScene(0.0, (), K).T_world_camera,
        intrinsics=K,
        stamp_s=0.0,
    )
    with pytest.raises(InputDataError):
        ClutterTracker().update(frame)
