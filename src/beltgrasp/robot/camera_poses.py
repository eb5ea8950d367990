"""Where the wrist camera should be, and the TCP pose that puts it there.

Pure geometry: camera poses are optical frames (x right, y down, z forward) in the world frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.geometry.se3 import invert, look_at, make_transform, translation
from beltgrasp.robot.gripper import Box

D435_HOUSING_HALF_M = (0.0125, 0.045, 0.0125)
"""Half sizes of the D435's body (90 x 25 x 25 mm) along the flange's x, y and z."""
D435_HOUSING_BEHIND_M = 0.014
"""How far the body's centre sits behind the optical centre, along the flange's z (the approach)."""


def camera_housing_box(T_flange_camera: ArrayLike) -> Box:
    """The wrist camera's body as a box (the flange frame): the arm carries it into the clutter too."""
    centre = np.asarray(T_flange_camera, dtype=float)[:3, 3] + np.array([0.0, 0.0, -D435_HOUSING_BEHIND_M])
    return Box("camera_housing", translation(centre), np.array(D435_HOUSING_HALF_M))


def tcp_for_camera(
    T_world_camera: ArrayLike, T_flange_camera: ArrayLike, T_flange_tcp: ArrayLike
) -> NDArray[np.float64]:
    """``T_world_tcp`` (4, 4) that puts a wrist camera (hand-eye ``T_flange_camera``) at ``T_world_camera``.

    Args:
        T_world_camera: desired optical frame pose (4, 4).
        T_flange_camera: hand-eye calibration (4, 4).
        T_flange_tcp: tool offset (4, 4).
    """
    T_world_flange = np.asarray(T_world_camera, dtype=float) @ invert(T_flange_camera)
    return T_world_flange @ np.asarray(T_flange_tcp, dtype=float)


def diagonal_view(eye_world: ArrayLike, target_world: ArrayLike) -> NDArray[np.float64]:
    """Camera pose (4, 4) at ``eye_world`` looking at ``target_world``, image up toward world +z."""
    return look_at(eye_world, target_world, up_hint=(0.0, 0.0, 1.0))


def topdown_view(
    center_world: ArrayLike, motion_dir_world: ArrayLike = (1.0, 0.0, 0.0)
) -> NDArray[np.float64]:
    """Camera pose (4, 4) looking straight down from ``center_world``, image rows along the motion.

    Image ``+v`` (down the rows) points along ``motion_dir_world`` (horizontal), so objects carried by
    the belt enter at the top edge of the image and travel down toward the horizontal centreline.
    """
    y = np.asarray(motion_dir_world, dtype=float).copy()
    y[2] = 0.0
    n = np.linalg.norm(y)
    if n < 1e-9:
        raise ValueError("motion direction must have a horizontal component")
    y /= n
    z = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    return make_transform(np.column_stack([x, y, z]), center_world)
