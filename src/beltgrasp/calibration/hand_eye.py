"""Hand-eye calibration of the wrist camera: ``T_flange_camera`` from views of a fixed ChArUco board.

The arm visits N poses around the board; at each, the flange pose comes from the arm's joints and the
board's pose from the frame (:func:`~beltgrasp.calibration.charuco.board_view`). The board does not
move, so ``T_world_flange_i · X · T_camera_board_i`` is the same for every view: OpenCV's
``calibrateHandEye`` solves for ``X = T_flange_camera``. The residuals are how far the views' board poses
then spread around their mean, in position and in angle: the calibration's own consistency check.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from beltgrasp.calibration.charuco import CharucoBoardConfig, board_view
from beltgrasp.calibration.views import move_camera
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import look_at
from beltgrasp.interfaces import World
from beltgrasp.robot.kinematics import UR5eKinematics

log = logging.getLogger(__name__)

_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}


@dataclass(frozen=True)
class HandEyeConfig:
    """How the views are taken and solved.

    Attributes:
        views: how many arm poses to visit (at least 3; 10-20 is usual).
        distance_m: camera distance from the board's centre.
        tilt_deg: largest tilt of the view from straight above the board.
        method: OpenCV's solver ("park", "tsai", "horaud", "andreff", "daniilidis").
        speed_fraction: share of the arm's speed limits for the moves between views.
        settle_s: pause at each view before the frame (a real arm rings a little after a stop).
        seed: the views' random spread.
    """

    views: int = 12
    distance_m: float = 0.40
    tilt_deg: float = 25.0
    method: str = "park"
    speed_fraction: float = 0.3
    settle_s: float = 0.3
    seed: int = 0

    def __post_init__(self) -> None:
        if self.views < 3:
            raise ConfigError(f"HandEyeConfig.views must be at least 3, got {self.views}")
        if self.method not in _METHODS:
            raise ConfigError(f"HandEyeConfig.method must be one of {sorted(_METHODS)}, got {self.method!r}")
        if not (0.1 <= self.distance_m <= 1.5 and 0.0 < self.tilt_deg < 60.0):
            raise ConfigError("HandEyeConfig: distance_m in [0.1, 1.5] and tilt_deg in (0, 60) please")


@dataclass(frozen=True)
class HandEyeResult:
    """The calibration and how well the views agree with it.

    Attributes:
        T_flange_camera: the camera's optical frame in the flange frame.
        views_used: views whose board pose was found.
        residual_position_m: RMS spread of the views' board positions around their mean.
        residual_angle_deg: RMS angle of the views' board orientations from their mean.
        reprojection_px: mean RMS reprojection error of the board corners over the views.
    """

    T_flange_camera: NDArray[np.float64]
    views_used: int
    residual_position_m: float
    residual_angle_deg: float
    reprojection_px: float


def solve_hand_eye(
    T_world_flange: Sequence[NDArray[np.float64]],
    T_camera_board: Sequence[NDArray[np.float64]],
    method: str = "park",
) -> tuple[NDArray[np.float64], float, float]:
    """``T_flange_camera`` and the residual spread (position in m, angle in degrees) of the board's pose.

    Raises:
        InputDataError: fewer than 3 view pairs, or pairs of different lengths.
    """
    if len(T_world_flange) != len(T_camera_board) or len(T_world_flange) < 3:
        raise InputDataError(
            f"hand-eye needs 3 or more pairs of (flange, board) poses, got {len(T_world_flange)} "
            f"and {len(T_camera_board)}"
        )
    R_f = [np.asarray(T)[:3, :3] for T in T_world_flange]
    t_f = [np.asarray(T)[:3, 3] for T in T_world_flange]
    R_b = [np.asarray(T)[:3, :3] for T in T_camera_board]
    t_b = [np.asarray(T)[:3, 3] for T in T_camera_board]
    R, t = cv2.calibrateHandEye(R_f, t_f, R_b, t_b, method=_METHODS[method])
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = t.ravel()
    boards = [np.asarray(F) @ X @ np.asarray(B) for F, B in zip(T_world_flange, T_camera_board, strict=True)]
    positions = np.array([b[:3, 3] for b in boards])
    spread = float(np.sqrt(np.mean(np.sum((positions - positions.mean(axis=0)) ** 2, axis=1))))
    rotations = Rotation.from_matrix(np.array([b[:3, :3] for b in boards]))
    mean = rotations.mean()
    angles = (mean.inv() * rotations).magnitude()
    return X, spread, float(np.degrees(np.sqrt(np.mean(angles**2))))


def view_poses(board_center_world: NDArray[np.float64], config: HandEyeConfig) -> list[NDArray[np.float64]]:
    """``T_world_camera`` of the views: on a cap above the board, each looking at a point near its centre,
    turned about the optical axis (rotations between views are what make hand-eye solvable)."""
    rng = np.random.default_rng(config.seed)
    poses = []
    for i in range(config.views):
        tilt = math.radians(config.tilt_deg) * math.sqrt((i + 0.5) / config.views)
        azimuth = 2.0 * math.pi * i * 0.618034 + rng.uniform(-0.2, 0.2)
        eye = board_center_world + config.distance_m * np.array(
            [math.sin(tilt) * math.cos(azimuth), math.sin(tilt) * math.sin(azimuth), math.cos(tilt)]
        )
        target = board_center_world + np.append(rng.uniform(-0.02, 0.02, 2), 0.0)
        up = np.array(
            [math.cos(azimuth + rng.uniform(-0.6, 0.6)), math.sin(azimuth + rng.uniform(-0.6, 0.6)), 0.0]
        )
        poses.append(look_at(eye, target, up_hint=up))
    return poses


def calibrate_hand_eye(
    world: World,
    kinematics: UR5eKinematics,
    board: CharucoBoardConfig,
    board_center_world: NDArray[np.float64],
    config: HandEyeConfig | None = None,
) -> HandEyeResult:
    """Visit the views with ``world``'s arm, find the board in each frame, and solve.

    The camera's current ``T_flange_camera`` is used only to aim the views (a rough mount is enough).

    Raises:
        InputDataError: fewer than 3 views saw the board (move it, light it, or check the camera).
    """
    cfg = config or HandEyeConfig()
    arm, camera = world.arm, world.camera
    flanges, boards, reprojection = [], [], []
    for i, T_world_camera in enumerate(view_poses(np.asarray(board_center_world, dtype=float), cfg)):
        if not move_camera(world, kinematics, T_world_camera, cfg.speed_fraction, f"calibration:view{i}"):
            log.warning("hand-eye view %d is out of reach; skipped", i)
            continue
        world.clock.wait(cfg.settle_s, "calibration:settle")
        frame = camera.capture()
        view = board_view(frame, board)
        if view is None:
            log.warning("hand-eye view %d: the board is not seen; skipped", i)
            continue
        flanges.append(kinematics.flange_pose(arm.joint_positions()))
        boards.append(view.T_camera_board)
        reprojection.append(view.reprojection_px)
    if len(flanges) < 3:
        raise InputDataError(
            f"only {len(flanges)} of {cfg.views} views saw the board: check its position "
            "(--board-at), the light, and that it is in the camera's view"
        )
    X, spread, angle = solve_hand_eye(flanges, boards, cfg.method)
    return HandEyeResult(X, len(flanges), spread, angle, float(np.mean(reprojection)))
