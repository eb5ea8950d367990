"""``beltgrasp calibrate hand-eye|belt|ur-kinematics``: run or read a calibration, and write it.

In the twin the truth is known (the camera's mount, the belt's frame), so the result is reported against
it: that is how the calibrations are tested. On the real cell the same procedures run through
:class:`~beltgrasp.hardware.cell_world.RealWorld`; every motion passes the safety envelope first.
Results go into the cell's TOML (``--cell``) and ``calibration.json``, with a picture of a view.
``ur-kinematics`` runs nothing: it reads the arm's factory calibration from its controller's file.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from beltgrasp.calibration.belt import BeltCalibrationConfig, calibrate_belt
from beltgrasp.calibration.cell_toml import write_values
from beltgrasp.calibration.charuco import CharucoBoardConfig, board_view
from beltgrasp.calibration.hand_eye import HandEyeConfig, calibrate_hand_eye
from beltgrasp.errors import ConfigError
from beltgrasp.experiments.real_cell import open_real_world
from beltgrasp.experiments.settings import Settings
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.geometry.se3 import rotation_angle
from beltgrasp.interfaces import World
from beltgrasp.pipeline.stages import kinematics_for
from beltgrasp.robot.ur5e_dh import DHCalibration
from beltgrasp.world.calibration_board import CalibrationBoard
from beltgrasp.world.sim import SimWorld

log = logging.getLogger(__name__)


def default_board_at(settings: Settings) -> NDArray[np.float64]:
    """Where the twin lays the hand-eye board: flat on the belt, in front of the robot."""
    belt = settings.cell.belt
    return np.array([0.05, belt.center_y_m - 0.05, belt.top_z_m + 0.002])


@contextmanager
def _world(
    settings: Settings,
    world_kind: str,
    board: CharucoBoardConfig,
    board_pose: NDArray[np.float64] | None,
    rides: bool,
) -> Iterator[World]:
    if world_kind == "sim":
        image, size = board.image()
        T = np.eye(4) if board_pose is None else board_pose
        with SimWorld(settings.workcell, board=CalibrationBoard(image, size, T, rides_belt=rides)) as world:
            yield world
    elif world_kind == "real":
        with open_real_world(settings, dry_run=False) as world:
            yield world
    else:
        raise ConfigError(f"--world must be sim or real, got {world_kind!r}")


def _picture(path: Path, world: World, board: CharucoBoardConfig) -> None:
    """The last view, with the board's axes drawn where the pose puts them."""
    frame = world.camera.capture()
    image = np.ascontiguousarray(frame.rgb[:, :, ::-1])
    view = board_view(frame, board)
    if view is not None:
        rvec = cv2.Rodrigues(view.T_camera_board[:3, :3])[0]
        cv2.drawFrameAxes(
            image, frame.intrinsics.matrix, np.zeros(5), rvec, view.T_camera_board[:3, 3], 0.08, 3
        )
    cv2.imwrite(str(path), image)


def run_hand_eye(
    settings: Settings,
    world_kind: str,
    out_dir: Path,
    cell_toml: Path | None = None,
    board_at: NDArray[np.float64] | None = None,
    board: CharucoBoardConfig | None = None,
    config: HandEyeConfig | None = None,
) -> dict[str, Any]:
    """Hand-eye calibration; returns the record written to ``calibration.json``."""
    board = board or CharucoBoardConfig()
    config = config or HandEyeConfig()
    if board_at is None:
        if world_kind == "real":
            raise ConfigError("--board-at X,Y,Z is needed on the real cell: where the board's centre lies")
        board_at = default_board_at(settings)
    pose = np.eye(4)
    pose[:3, 3] = board_at
    out_dir.mkdir(parents=True, exist_ok=True)
    with _world(settings, world_kind, board, pose, rides=False) as world:
        if world_kind == "sim":
            world.belt.set_speed(0.0)
        result = calibrate_hand_eye(world, kinematics_for(world), board, board_at, config)
        _picture(out_dir / "hand_eye_view.png", world, board)
        record: dict[str, Any] = {
            "calibration": "hand-eye",
            "world": world_kind,
            "T_flange_camera": PoseConfig.of(result.T_flange_camera).__dict__,
            "views_used": result.views_used,
            "views": config.views,
            "residual_position_mm": round(result.residual_position_m * 1000, 3),
            "residual_angle_deg": round(result.residual_angle_deg, 4),
            "reprojection_px": round(result.reprojection_px, 3),
        }
        if world_kind == "sim":
            truth = world.camera.T_flange_camera
            record["error_vs_twin_mm"] = round(
                float(np.linalg.norm(result.T_flange_camera[:3, 3] - truth[:3, 3])) * 1000, 3
            )
            record["error_vs_twin_deg"] = round(
                float(np.degrees(rotation_angle(result.T_flange_camera[:3, :3], truth[:3, :3]))), 4
            )
    _finish(
        out_dir, record, cell_toml, {"real.camera.T_flange_camera": record["T_flange_camera"]}, "hand-eye"
    )
    return record


def run_belt(
    settings: Settings,
    world_kind: str,
    out_dir: Path,
    cell_toml: Path | None = None,
    board: CharucoBoardConfig | None = None,
    config: BeltCalibrationConfig | None = None,
    place_board: Callable[[], None] | None = None,
) -> dict[str, Any]:
    """Belt calibration; returns the record written to ``calibration.json``."""
    board = board or CharucoBoardConfig()
    config = config or BeltCalibrationConfig()
    belt = settings.cell.belt
    pose = np.eye(4)
    pose[:3, 3] = (config.view_x_m - 0.75, belt.center_y_m, belt.top_z_m + 0.0011)  # upstream of the view
    out_dir.mkdir(parents=True, exist_ok=True)
    with _world(settings, world_kind, board, pose, rides=True) as world:
        world.belt.set_speed(belt.speed_m_s)
        result = calibrate_belt(world, kinematics_for(world), board, config, place_board)
        _picture(out_dir / "belt_view.png", world, board)
    record = {
        "calibration": "belt",
        "world": world_kind,
        "T_world_base": PoseConfig.of(result.T_world_base).__dict__,
        "top_z_m": round(result.top_z_m, 5),
        "measured_speed_m_s": round(result.speed_m_s, 5),
        "commanded_speed_m_s": belt.speed_m_s,
        "plane_rms_mm": round(result.plane_rms_m * 1000, 3),
        "tilt_deg": round(result.tilt_deg, 4),
        "heading_deg": round(result.heading_deg, 4),
        "travel_m": round(result.travel_m, 4),
    }
    values = {"real.arm.T_world_base": record["T_world_base"], "cell.belt.top_z_m": record["top_z_m"]}
    _finish(out_dir, record, cell_toml, values, "belt")
    return record


def run_ur_kinematics(conf_path: Path, out_dir: Path, cell_toml: Path | None = None) -> dict[str, Any]:
    """Read a UR controller's ``calibration.conf`` into ``[real.arm.dh_calibration]``; returns the record.

    The record gives how far the corrections move the flange from the nominal model (over 500 random
    configurations), so a user sees what planning with the nominal model would have cost.
    """
    calibration = DHCalibration.from_calibration_conf(conf_path)
    shift_m = calibration.flange_shift_m(np.random.default_rng(0).uniform(-math.pi, math.pi, (500, 6)))
    out_dir.mkdir(parents=True, exist_ok=True)
    corrections = {
        "delta_theta_rad": list(calibration.delta_theta_rad),
        "delta_a_m": list(calibration.delta_a_m),
        "delta_d_m": list(calibration.delta_d_m),
        "delta_alpha_rad": list(calibration.delta_alpha_rad),
    }
    record = {
        "calibration": "ur-kinematics",
        "world": "real",
        "source": str(conf_path),
        "dh_calibration": corrections,
        "flange_shift_vs_nominal_mm": {
            "median": round(1000 * float(np.median(shift_m)), 3),
            "max": round(1000 * float(shift_m.max()), 3),
        },
    }
    _finish(
        out_dir,
        record,
        cell_toml,
        {f"real.arm.dh_calibration.{k}": v for k, v in corrections.items()},
        "ur-kinematics",
    )
    return record


def _finish(
    out_dir: Path, record: dict[str, Any], cell_toml: Path | None, values: dict[str, Any], what: str
) -> None:
    if cell_toml is not None:
        write_values(cell_toml, values, f"beltgrasp calibrate {what} ({record['world']})")
        record["written_to"] = str(cell_toml)
    (out_dir / "calibration.json").write_text(json.dumps(record, indent=2))
