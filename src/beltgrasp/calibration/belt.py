"""Belt calibration: the belt's plane and running direction, which define the cell's world frame.

Every stage works in the belt's frame: x along the motion, z up from the belt's top. On a real cell the
robot base sits in that frame at a pose only measurement gives. With the camera looking straight down
at the belt:

1. frames of the empty belt give its plane (RANSAC over the depth points, then a least-squares refit
   of the inliers): the normal is world z, the plane's height is ``[cell.belt] top_z_m``;
2. a ChArUco board laid on the running belt, seen twice some seconds apart, gives the direction of the
   motion (world x, in the plane) and, for free, the belt's speed.

The result is the base's pose in that frame (``[real.arm] T_world_base``), and the belt's height. The
world's origin stays where the base's was, so only the rotation and the height change.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.calibration.charuco import CharucoBoardConfig, board_view
from beltgrasp.calibration.views import move_camera
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.camera import depth_to_world_points
from beltgrasp.geometry.se3 import invert, look_at
from beltgrasp.interfaces import RGBDFrame, World
from beltgrasp.robot.kinematics import UR5eKinematics

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BeltCalibrationConfig:
    """How the belt is measured.

    Attributes:
        view_x_m: where along the belt the camera looks down (world x of the current cell description).
        view_height_m: the camera's height above the belt's current ``top_z_m``.
        plane_frames: frames of the empty belt whose points are pooled for the plane.
        inlier_m: RANSAC's distance from the plane for a point to count as the belt's.
        marker_wait_s: how long to wait for the board to come into view on the running belt.
        track_s: time between the two views of the board (longer: a better direction).
        speed_fraction: share of the arm's speed limits for the move to the view.
    """

    view_x_m: float = 0.0
    view_height_m: float = 0.45
    plane_frames: int = 3
    inlier_m: float = 0.003
    marker_wait_s: float = 30.0
    track_s: float = 1.5
    speed_fraction: float = 0.3

    def __post_init__(self) -> None:
        if not (0.15 <= self.view_height_m <= 1.2):
            raise ConfigError(
                f"BeltCalibrationConfig.view_height_m must be in [0.15, 1.2], got {self.view_height_m}"
            )
        if self.plane_frames < 1 or self.inlier_m <= 0.0 or self.track_s <= 0.0 or self.marker_wait_s <= 0.0:
            raise ConfigError("BeltCalibrationConfig: frames >= 1 and positive times and distances please")


@dataclass(frozen=True)
class BeltCalibration:
    """What the belt measured.

    Attributes:
        T_world_base: the robot base in the belt's frame.
        top_z_m: the belt's top surface height in that frame.
        speed_m_s: the board's speed along the belt.
        plane_rms_m: RMS distance of the plane's inliers from it (the depth noise plus the belt's flatness).
        tilt_deg: angle between the measured belt normal and the old world z.
        heading_deg: angle of the measured direction from the old world x, in the plane.
        travel_m: how far the board moved between its two views.
    """

    T_world_base: NDArray[np.float64]
    top_z_m: float
    speed_m_s: float
    plane_rms_m: float
    tilt_deg: float
    heading_deg: float
    travel_m: float


def fit_plane(
    points: NDArray[np.float64], inlier_m: float, seed: int = 0
) -> tuple[NDArray[np.float64], float, float]:
    """The dominant plane of ``points`` (n, 3): its unit normal (z-up), its offset ``n·p = d`` and the
    inliers' RMS distance. RANSAC (Open3D's ``segment_plane``), then a least-squares refit of the inliers.

    Raises:
        InputDataError: too few points, or no plane holds a fifth of them.
    """
    import open3d as o3d

    if len(points) < 100:
        raise InputDataError(f"only {len(points)} depth points: is the camera looking at the belt?")
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    o3d.utility.random.seed(seed)
    _, inliers = cloud.segment_plane(distance_threshold=inlier_m, ransac_n=3, num_iterations=500)
    inlier_points = points[np.asarray(inliers)]
    if len(inlier_points) < 0.2 * len(points):
        raise InputDataError("no plane holds a fifth of the depth points: clear the belt under the camera")
    centre = inlier_points.mean(axis=0)
    _, _, vt = np.linalg.svd(inlier_points - centre, full_matrices=False)
    normal = vt[2] if vt[2][2] > 0 else -vt[2]
    distances = (inlier_points - centre) @ normal
    return normal, float(normal @ centre), float(np.sqrt(np.mean(distances**2)))


def belt_frame(normal: NDArray[np.float64], direction: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation (3, 3) whose columns are the belt's x (the motion in the plane), y and z (the normal),
    in the old world's coordinates."""
    z = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    x = np.asarray(direction, dtype=float) - (np.asarray(direction, dtype=float) @ z) * z
    if np.linalg.norm(x) < 1e-6:
        raise InputDataError("the board did not move along the belt between its two views")
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def belt_calibration(
    normal: NDArray[np.float64],
    plane_offset_m: float,
    start_world: NDArray[np.float64],
    end_world: NDArray[np.float64],
    elapsed_s: float,
    T_world_base_old: NDArray[np.float64],
    plane_rms_m: float = 0.0,
) -> BeltCalibration:
    """The calibration from a plane and a board's two positions, all in the old world frame."""
    travel = np.asarray(end_world, dtype=float) - np.asarray(start_world, dtype=float)
    R = belt_frame(normal, travel)  # old world <- new world
    T_old_new = np.eye(4)
    T_old_new[:3, :3] = R
    T_new_base = invert(T_old_new) @ np.asarray(T_world_base_old, dtype=float)
    in_plane = travel - (travel @ R[:, 2]) * R[:, 2]
    heading = math.degrees(math.atan2(R[1, 0], R[0, 0]))
    tilt = math.degrees(math.acos(float(np.clip(R[2, 2], -1.0, 1.0))))
    return BeltCalibration(
        T_world_base=T_new_base,
        top_z_m=float(plane_offset_m),  # the origin is kept, so the plane's offset is its height
        speed_m_s=float(np.linalg.norm(in_plane) / elapsed_s),
        plane_rms_m=plane_rms_m,
        tilt_deg=tilt,
        heading_deg=heading,
        travel_m=float(np.linalg.norm(in_plane)),
    )


def _board_position(frame: RGBDFrame, board: CharucoBoardConfig) -> NDArray[np.float64] | None:
    view = board_view(frame, board)
    if view is None:
        return None
    return (frame.T_world_camera @ view.T_camera_board)[:3, 3]


def calibrate_belt(
    world: World,
    kinematics: UR5eKinematics,
    board: CharucoBoardConfig,
    config: BeltCalibrationConfig | None = None,
    place_board: Callable[[], None] | None = None,
) -> BeltCalibration:
    """Measure the belt with ``world``'s camera looking down at it (the belt must be running).

    Args:
        place_board: called between the plane and the direction phases (on the cell: ask a person to
            lay the board on the belt upstream of the camera).

    Raises:
        InputDataError: the plane or the board was not found (the message says which and why).
    """
    cfg = config or BeltCalibrationConfig()
    belt = world.cell.belt
    eye = np.array([cfg.view_x_m, belt.center_y_m, belt.top_z_m + cfg.view_height_m])
    T_world_camera = look_at(eye, eye - np.array([0.0, 0.0, 1.0]), up_hint=(-1.0, 0.0, 0.0))
    if not move_camera(world, kinematics, T_world_camera, cfg.speed_fraction, "calibration:belt_view"):
        raise InputDataError(f"the view over the belt at x = {cfg.view_x_m} m is out of the arm's reach")
    arm = world.arm
    points = np.concatenate(
        [
            depth_to_world_points(f.depth_m, f.intrinsics, f.T_world_camera)
            for f in (world.camera.capture() for _ in range(cfg.plane_frames))
        ]
    )
    normal, offset, rms = fit_plane(points, cfg.inlier_m)
    log.info("belt plane: normal %s, height %.4f m, RMS %.2f mm", np.round(normal, 4), offset, rms * 1000)
    if place_board is not None:
        place_board()
    deadline = world.clock.now_s() + cfg.marker_wait_s
    start = None
    while start is None:
        frame = world.camera.capture()
        start = _board_position(frame, board)
        if start is None:
            if world.clock.now_s() > deadline:
                raise InputDataError(f"the board did not come into view within {cfg.marker_wait_s} s")
            world.clock.wait(0.1, "calibration:wait_for_board")
    t_start = frame.stamp_s
    world.clock.wait(cfg.track_s, "calibration:track")
    frame = world.camera.capture()
    end = _board_position(frame, board)
    if end is None:
        raise InputDataError(
            f"the board left the view within {cfg.track_s} s: shorten track_s or slow the belt"
        )
    return belt_calibration(normal, offset, start, end, frame.stamp_s - t_start, arm.T_world_base, rms)
