"""One object standing on the belt plane, seen by the wrist camera with D435-like depth, ray-cast.

What the shape classifier gets from a real frame: the object's pixels (its mask, eroded by a pixel as
the geometric segmenter erodes it) back-projected with a depth that has the D435's z² noise, its flying
pixels at the silhouette, its occlusion shadows and its 1 mm steps (:mod:`beltgrasp.world.depth_model`).
The object's depth is ray-cast from its mesh (Open3D), the belt's is the plane z = ``belt_z_m``.
"""

from __future__ import annotations

import cv2
import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.geometry.camera import D435_COLOR_640x480, PinholeIntrinsics
from beltgrasp.geometry.se3 import make_transform, rot_z, transform_points
from beltgrasp.perception.raycast import pixel_directions, projected_window, raycast_depth
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.robot.camera_poses import diagonal_view, topdown_view
from beltgrasp.world.depth_model import D435EdgeConfig, apply_d435_edges

DEPTH_NOISE_PER_M = 0.0037
"""The twin's D435 depth noise, sigma = 0.0037 · z² (``CameraConfig.depth_noise_per_m``)."""


def global_view() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The pipeline's global view: camera pose (4, 4) and the belt point (3,) it looks at."""
    cfg = PipelineConfig()
    target = np.array(cfg.global_target_m, dtype=float)
    target[2] = 0.0
    return diagonal_view(cfg.global_eye_m, cfg.global_target_m), target


def topdown_at(center_world: NDArray[np.float64], height_m: float = 0.45) -> NDArray[np.float64]:
    """A camera straight above ``center_world`` at ``height_m``."""
    return topdown_view(np.asarray(center_world, dtype=float) + np.array([0.0, 0.0, height_m]))


def object_points(
    mesh: trimesh.Trimesh,
    xy_m: NDArray[np.float64],
    yaw_rad: float,
    T_world_camera: NDArray[np.float64],
    rng: np.random.Generator,
    intrinsics: PinholeIntrinsics = D435_COLOR_640x480,
    belt_z_m: float = 0.0,
    margin_px: int = 30,
) -> NDArray[np.float64]:
    """World points (n, 3) of ``mesh`` (resting on z = 0 in its frame) placed at ``xy_m``, turned by
    ``yaw_rad``, as the camera sees them: its eroded mask, back-projected with noisy D435 depth."""
    T_world_object = make_transform(rot_z(yaw_rad), [xy_m[0], xy_m[1], belt_z_m])
    corners = transform_points(T_world_object, np.asarray(mesh.bounding_box.vertices))
    window = projected_window(corners, intrinsics, T_world_camera, margin_px)
    assert window is not None, "the object is outside the view"
    render = raycast_depth(mesh, T_world_object, intrinsics, T_world_camera, window)
    assert render is not None
    rays_camera = pixel_directions(intrinsics, window)
    R, eye = T_world_camera[:3, :3], T_world_camera[:3, 3]
    rays_world = rays_camera @ R.T
    with np.errstate(divide="ignore", invalid="ignore"):
        belt = (belt_z_m - eye[2]) / rays_world[..., 2]
    belt = np.where(np.isfinite(belt) & (belt > 0.0), belt, 0.0)
    on_object = render.hit & ((render.depth_m < belt) | (belt <= 0.0))
    depth = np.where(on_object, render.depth_m, belt)
    depth = depth + rng.standard_normal(depth.shape) * DEPTH_NOISE_PER_M * depth * depth
    depth = np.where(depth > 0.0, depth, 0.0).astype(np.float32)
    depth = apply_d435_edges(depth, intrinsics.fx_px, rng, D435EdgeConfig())
    mask = cv2.erode(on_object.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & (depth > 0.0)
    points_camera = rays_camera[mask] * depth[mask][:, None]
    return transform_points(T_world_camera, points_camera)
