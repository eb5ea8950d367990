"""The real cell's World on local stand-ins: frames rendered in the twin and recorded, a ur_rtde stand-in,
the Robotiq URCap stand-in and pymodbus's own server as the belt drive. Test helper, not shipped.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from modbus_standin import ModbusDrive
from robotiq_standin import RobotiqStandIn
from ur_rtde_standin import ControllerState, connector

from beltgrasp.experiments.settings import Settings
from beltgrasp.hardware.cell_world import RealWorld
from beltgrasp.interfaces import RGBDFrame


def twin_view_frames(scenario: str, n_frames: int, speed_cm_s: float = 5.5) -> list[RGBDFrame]:
    """``n_frames`` frames at 30 fps from the twin's wrist camera at the global view of ``scenario``."""
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.objects import open_database
    from beltgrasp.pipeline.config import PipelineConfig
    from beltgrasp.pipeline.stages import move_camera_to
    from beltgrasp.robot.camera_poses import diagonal_view

    settings = Settings().with_overrides(
        {"clock": {"compute_time_scale": 0.0}, "episode": {"record_video": False}}
    )
    cfg = PipelineConfig()
    with episode_world(scenario, speed_cm_s, open_database("builtin"), settings) as scene:
        move_camera_to(scene.world, diagonal_view(cfg.global_eye_m, cfg.global_target_m), "view")
        frames = list(scene.world.camera.stream(n_frames / 30.0, 30.0))
    return frames[:n_frames]


def real_settings(recording: Path, gripper_port: int, drive_port: int, **real: dict) -> Settings:
    """Settings whose [real] table points at the stand-ins on 127.0.0.1."""
    tables: dict = {
        "arm": {"host": "127.0.0.1", "frequency_hz": 125.0},
        "gripper": {"host": "127.0.0.1", "port": gripper_port},
        "camera": {"recording": str(recording)},
        "belt": {"kind": "modbus", "host": "127.0.0.1", "port": drive_port},
    }
    for name, table in real.items():
        tables.setdefault(name, {}).update(table)
    return Settings().with_overrides({"real": tables})


@dataclass
class StandInCell:
    """The connected world and the stand-ins behind it, for a test to inspect and to break."""

    world: RealWorld
    controller: ControllerState
    gripper: RobotiqStandIn
    drive: ModbusDrive
    settings: Settings


@contextmanager
def standin_cell(recording: Path, **real: dict) -> Iterator[StandInCell]:
    """A connected :class:`RealWorld` on the stand-ins; the arm starts at ``[arm]``'s home."""
    from beltgrasp.experiments.real_cell import open_real_world

    settings_home = Settings().arm.home_q_rad
    controller = ControllerState(q=np.asarray(settings_home, dtype=float))
    with RobotiqStandIn() as gripper, ModbusDrive() as drive:
        settings = real_settings(recording, gripper.port, drive.port, **real)
        world = open_real_world(settings, dry_run=False, ur_connector=connector(controller))
        with world:
            yield StandInCell(world, controller, gripper, drive, settings)
