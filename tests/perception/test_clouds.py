"""Object clouds: world-frame points from mask + depth, holes tolerated, normals toward the camera."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import look_at, make_transform
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.clouds import CloudConfig, erode_mask, object_cloud
from beltgrasp.perception.raycast import raycast_depth
from beltgrasp.perception.segmentation import Detection
from beltgrasp.world.sim_frame import SimFrame

K = PinholeIntrinsics.from_fov(320, 240, math.radians(69.0), math.radians(42.0))
T_CAM = look_at([0.0, -0.5, 0.5], [0.0, 0.0, 0.05])
BOX = trimesh.creation.box((0.1, 0.1, 0.1))
T_BOX = make_transform(translation=[0.0, 0.0, 0.05])


def _frame(hole_fraction: float = 0.0, seed: int = 0) -> SimFrame:
    r = raycast_depth(BOX, T_BOX, K, T_CAM, window=(0, 0, K.width_px, K.height_px))
    assert r is not None
    depth = r.depth_m.copy()
    ids = np.where(r.hit, 0, -1).astype(np.int32)
    rng = np.random.default_rng(seed)
    depth[rng.random(depth.shape) < hole_fraction] = 0.0
    rgb = np.zeros((*depth.shape, 3), np.uint8)
    return SimFrame(rgb, depth.astype(np.float32), T_CAM, K, 0.0, instance_ids=ids)


def test_raycast_depth_matches_box_face() -> None:
    T_cam_down = look_at([0.0, 0.0, 0.6], [0.0, 0.0, 0.0], up_hint=(0.0, 1.0, 0.0))
    r = raycast_depth(BOX, T_BOX, K, T_cam_down)
    assert r is not None
    u0, v0, u1, v1 = r.window
    centre = r.depth_m[(v1 - v0) // 2, (u1 - u0) // 2]
    assert centre == pytest.approx(0.5, abs=1e-5)  # top face at z = 0.1
    assert raycast_depth(BOX, make_transform(translation=[0, 0, 2.0]), K, T_cam_down) is None  # behind


def test_cloud_on_the_surface_with_outward_normals() -> None:
    frame = _frame()
    det = Detection.from_mask(frame.instance_ids == 0, "box", 0.9, 0)
    cloud = object_cloud(frame, det, CloudConfig(voxel_m=0.005))
    p = cloud.points_world
    assert len(cloud) > 100
    # Every point lies on the box surface (some coordinate on a face), inside the box's bounds.
    local = p - T_BOX[:3, 3]
    assert np.all(np.abs(local) < 0.05 + 1e-3)
    assert np.all(np.max(np.abs(local), axis=1) > 0.05 - 2e-3)
    to_cam = cloud.camera_position_world - p
    assert np.all(np.einsum("ij,ij->i", cloud.normals_world, to_cam) > 0)
    assert 0.5 < cloud.visible_fraction <= 1.0


def test_holes_in_depth_are_tolerated() -> None:
    frame = _frame(hole_fraction=0.3)
    det = Detection.from_mask(frame.instance_ids == 0, "box", 0.9, 0)
    cloud = object_cloud(frame, det)
    assert len(cloud) > 100
    assert cloud.visible_fraction < 0.75
    assert np.all(np.isfinite(cloud.points_world))


def test_too_few_points_is_an_input_error() -> None:
    frame = _frame(hole_fraction=1.0)
    det = Detection.from_mask(frame.instance_ids == 0, "box", 0.9, 0)
    with pytest.raises(InputDataError, match="valid depth points"):
        object_cloud(frame, det)
    wrong = Detection.from_mask(np.ones((4, 4), dtype=bool), "box", 0.9)
    with pytest.raises(InputDataError):
        object_cloud(_frame(), wrong)


def test_erosion_shrinks_the_mask() -> None:
    m = np.zeros((10, 10), dtype=bool)
    m[2:8, 2:8] = True
    assert erode_mask(m, 1).sum() == 16
    assert erode_mask(m, 0).sum() == 36


def test_depth_scattered_off_any_surface_is_refused() -> None:
    # A specular object: its depth all over the place (±12 cm along the rays), not on its surface.
    frame = _frame()
    assert frame.instance_ids is not None
    mask = frame.instance_ids == 0
    rng = np.random.default_rng(1)
    depth = frame.depth_m.copy()
    depth[mask] += rng.uniform(-0.12, 0.12, int(mask.sum())).astype(np.float32)
    scattered = RGBDFrame(frame.rgb, depth, frame.T_world_camera, frame.intrinsics, 0.0)
    det = Detection.from_mask(mask, "box", 0.9, 0)
    with pytest.raises(InputDataError, match="does not lie on a surface"):
        object_cloud(scattered, det)
    assert len(object_cloud(frame, det)) > 100  # the same object with its true depth is kept
