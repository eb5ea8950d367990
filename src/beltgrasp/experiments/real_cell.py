"""The task cycle on the real cell (``beltgrasp run --world real``), and its dry run.

The same :func:`~beltgrasp.pipeline.plan_cycle` and :func:`~beltgrasp.pipeline.run_task_cycle` the twin's
episodes run, on a :class:`~beltgrasp.hardware.cell_world.RealWorld` built from the same settings:
``[cell]`` is the layout, ``[arm]`` the motion limits and home, ``[real]`` the devices. There is no
simulator truth here, so frames are segmented from RGB-D (``geometric``) or by a model the user brings.

A dry run connects only the camera (or plays a recording), runs the cycle's front (global detection,
matching, static planning), checks every motion it would send against the safety envelope, and writes
pictures of what it saw and planned. Nothing is sent to the arm or the gripper.
"""

from __future__ import annotations

import importlib
import json
import logging
from pathlib import Path
from typing import Any

from beltgrasp.errors import ConfigError
from beltgrasp.experiments.match_overlay import write_overlay
from beltgrasp.experiments.records import plan_record, timeline_record
from beltgrasp.experiments.settings import Settings
from beltgrasp.grasping.plan_figure import write_plan_figure
from beltgrasp.hardware.cell_world import DryRunArm, RealWorld
from beltgrasp.hardware.ur_arm import Connector
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.geometric_segmenter import GeometricSegmenter
from beltgrasp.perception.segmentation import ModelSegmenter, Segmenter
from beltgrasp.pipeline import plan_cycle, run_task_cycle
from beltgrasp.pipeline.cycle import CycleResult
from beltgrasp.pipeline.prepare import prepare_database
from beltgrasp.robot.gripper import gripper_preset

log = logging.getLogger(__name__)

SEGMENTERS_ON_A_REAL_FRAME = ("geometric", "model:<module>:<function>")


def real_segmenter(spec: str, settings: Settings) -> Segmenter:
    """The segmenter named by ``spec``: "geometric", or "model:<module>:<function>" (an instance predictor).

    Raises:
        ConfigError: "sim" (a real frame has no simulator ids), an unknown name, or a model that
            will not load.
    """
    if spec == "geometric":
        return GeometricSegmenter(settings.cell.belt)
    if spec.startswith("model:"):
        parts = spec.split(":")
        if len(parts) != 3 or not all(parts[1:]):
            raise ConfigError(
                f"--segmenter {spec!r}: write model:<module>:<function>, e.g. model:my_detic:predict"
            )
        try:
            predict = getattr(importlib.import_module(parts[1]), parts[2])
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"--segmenter {spec!r}: cannot load {parts[1]}.{parts[2]} ({exc})") from exc
        return ModelSegmenter(predict)
    if spec == "sim":
        raise ConfigError(
            "--segmenter sim needs the simulator's object ids; on the real cell use geometric or a model"
        )
    raise ConfigError(f"--segmenter {spec!r}: use one of {', '.join(SEGMENTERS_ON_A_REAL_FRAME)}")


def open_real_world(settings: Settings, dry_run: bool, ur_connector: Connector | None = None) -> RealWorld:
    """The real cell from ``settings`` (not yet connected: ``with`` it)."""
    return RealWorld(
        settings.cell,
        settings.real,
        settings.arm.joint_limits(),
        settings.arm.home_q_rad,
        dry_run=dry_run,
        ur_connector=ur_connector,
    )


def _write_front(out_dir: Path, cycle: CycleResult, database: ObjectDatabase, title: str) -> list[str]:
    """Pictures of the cycle's front: the frame with detections and matches, and the static plan."""
    written = []
    if cycle.observation is not None:
        obs = cycle.observation
        write_overlay(out_dir / "global_view.png", obs.frame, obs.detections, cycle.matches, database)
        written.append("global_view.png")
    if cycle.plan is not None:
        write_plan_figure(out_dir / "plan.png", cycle.plan, title=title)
        written.append("plan.png")
    return written


def run_on_cell(
    settings: Settings,
    database: ObjectDatabase,
    out_dir: Path,
    segmenter_spec: str = "geometric",
    targets: int = 2,
    dry_run: bool = False,
    ur_connector: Connector | None = None,
) -> dict[str, Any]:
    """Run the task cycle (or, with ``dry_run``, its front) on the real cell; writes ``cycle.json`` and
    pictures into ``out_dir`` and returns the record.

    Raises:
        ConfigError: a bad segmenter or device config.
        ServiceUnavailableError: a device does not answer (whatever was connected is closed again).
    """
    segmenter = real_segmenter(segmenter_spec, settings)
    out_dir.mkdir(parents=True, exist_ok=True)
    preparation = None
    if settings.episode.prepare_database:
        # Before any device connects or the belt runs: the real belt does not wait for offline work.
        preparation = prepare_database(database, settings.pipeline, gripper_preset(settings.cell.gripper))
    with open_real_world(settings, dry_run, ur_connector) as world:
        if dry_run:
            cycle = plan_cycle(world, segmenter, database, settings.pipeline)
        else:
            world.belt.set_speed(settings.real.belt.speed_m_s)
            cycle = run_task_cycle(world, segmenter, database, targets, settings.pipeline)
        record: dict[str, Any] = {
            "world": "real",
            "dry_run": dry_run,
            "segmenter": segmenter_spec,
            "database": database.name,
            "database_prep": None if preparation is None else preparation.summary(),
            "error": cycle.error,
            "n_detected": 0 if cycle.observation is None else len(cycle.observation.detections),
            "matches": [m.to_json() for m in cycle.matches],
            "plan": None if cycle.plan is None else plan_record(cycle.plan, cycle.static_local),
            "attempts": list(cycle.attempts),
            "timeline": timeline_record(world.clock.timeline),
        }
        arm = world.arm
        if isinstance(arm, DryRunArm):
            record["motions_not_sent"] = [
                {
                    "stage": stage,
                    "duration_s": round(t.duration_s, 4),
                    "end_q_rad": [round(float(v), 5) for v in t.end],
                }
                for stage, t in arm.sent
            ]
    title = f"{'dry run' if dry_run else 'real cell'}: static plan at p_0"
    record["pictures"] = _write_front(out_dir, cycle, database, title)
    (out_dir / "cycle.json").write_text(json.dumps(record, indent=2, default=str))
    return record
