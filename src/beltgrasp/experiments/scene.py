"""``beltgrasp scene``: build the workcell, look at the clutter from both observation poses, run the belt.

The first main job: it shows the twin works end to end (arm, hand, belt, camera, clock) before any
perception or planning exists. Writes the wrist camera's global (diagonal) frame as RGB, coloured depth
and instance ids, a top-down frame, an overview picture, a short video of the belt carrying the
objects, and ``scene.json`` with the objects' world positions before and after.
"""

from __future__ import annotations

import json
import logging
import math
import time
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import InputDataError
from beltgrasp.experiments.images import colorize_depth, colorize_ids, write_video
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.perception.segmentation import (
    Detection,
    ObjectTruth,
    SimSegmenter,
    filter_belt_roi,
    filter_contained,
)
from beltgrasp.pipeline import PipelineConfig, move_camera_to
from beltgrasp.robot.camera_poses import diagonal_view, topdown_view
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld
from beltgrasp.world.sim_frame import instance_ids_of

log = logging.getLogger(__name__)

TOPDOWN_HEIGHT_M = 0.45
"""Height of the scene's top-down look above the belt (it shows the belt, not the clutter's top)."""

DEMO_MODELS = ("005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle", "010_potted_meat_can")


def demo_clutter(models: list[ObjectModel], belt: BeltConfig, rng: np.random.Generator) -> list[PlacedObject]:
    """A simple dense row of objects near the belt's start (scenarios arrange them properly)."""
    placed = []
    x = belt.clutter_start_x_m - 0.15
    for i, m in enumerate(models):
        yaw = float(rng.uniform(-math.pi, math.pi)) if m.symmetry == "none" else 0.0
        R = rot_z(yaw)
        corners = m.mesh.bounds
        pts = np.array([[a, b, 0.0] for a in corners[:, 0] for b in corners[:, 1]]) @ R.T
        half_x = (pts[:, 0].max() - pts[:, 0].min()) / 2.0
        y = belt.center_y_m + (0.05 if i % 2 else -0.05)
        x += half_x
        placed.append(PlacedObject(m, make_transform(R, [x, y, belt.top_z_m + 0.002]), name=f"obj{i}"))
        x += half_x + 0.004
    return placed


def run_scene(
    out_dir: Path,
    database: ObjectDatabase,
    speed_m_s: float = 0.11,
    seconds: float = 3.0,
    seed: int = 0,
    config: WorkcellConfig | None = None,
    placed: list[PlacedObject] | None = None,
    pipeline: PipelineConfig | None = None,
) -> dict:
    """Run the scene demo and write its files to ``out_dir``; returns the scene.json content.

    The views are the pipeline's: its global (diagonal) observation pose, and a top-down look from
    its preferred local observation x, ``TOPDOWN_HEIGHT_M`` above the belt.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config = config or WorkcellConfig()
    pipeline = pipeline or PipelineConfig()
    rng = np.random.default_rng(seed)
    if placed is None:
        missing = [m for m in DEMO_MODELS if m not in database]
        if missing:
            raise InputDataError(f"database {database.name} lacks the demo models {missing}; pass --scenario")
        placed = demo_clutter([database.get(m) for m in DEMO_MODELS], config.belt, rng)
    log.info("building the workcell with %d objects", len(placed))
    with SimWorld(config, placed) as world:
        world.settle(1.0)
        log.info("moving to the global observation pose")
        T_cam = diagonal_view(pipeline.global_eye_m, pipeline.global_target_m)
        move_camera_to(world, T_cam, "motion:to_global_view")
        frame = world.camera.capture()
        iio.imwrite(out_dir / "global_rgb.png", frame.rgb)
        iio.imwrite(out_dir / "global_depth.png", colorize_depth(frame.depth_m))
        ids = instance_ids_of(frame)
        assert ids is not None  # the twin's capture renders them by default
        iio.imwrite(out_dir / "global_ids.png", colorize_ids(ids))
        visible = sorted({int(i) for i in np.unique(ids) if i >= 0})
        log.info("moving to the top-down observation pose")
        x = pipeline.observation.preferred_x_m
        T_cam = topdown_view([x, config.belt.center_y_m, config.belt.top_z_m + TOPDOWN_HEIGHT_M])
        move_camera_to(world, T_cam, "motion:to_local_view")
        start = world.object_positions()
        t_start = world.clock.now_s()
        log.info("running the belt at %.3f m/s for %.1f s of simulated time", speed_m_s, seconds)
        world.start_video()
        world.belt.set_speed(speed_m_s)
        world.clock.wait(seconds, "belt_running")
        frames = world.stop_video()
        end = world.object_positions()
        iio.imwrite(out_dir / "topdown_rgb.png", world.camera.capture().rgb)
        iio.imwrite(out_dir / "overview.png", world.render_view(size_px=(960, 720)))
        write_video(frames, out_dir / "belt.gif", world.config.sim.video_fps)
        belt = config.belt
        objects = []
        for i, p in enumerate(world.placed_objects):
            on_belt = bool(
                belt.upstream_x_m <= end[i, 0] <= belt.downstream_x_m
                and abs(end[i, 1] - belt.center_y_m) <= belt.width_m / 2.0
                and end[i, 2] > belt.top_z_m - 0.01
            )
            objects.append(
                {
                    "name": world.object_names[i],
                    "model": p.model.model_id,
                    "category": p.model.category,
                    "start_xyz_m": [round(float(v), 5) for v in start[i]],
                    "end_xyz_m": [round(float(v), 5) for v in end[i]],
                    "displacement_m": [round(float(v), 5) for v in end[i] - start[i]],
                    "on_belt": on_belt,
                    "visible_in_global_view": i in visible,
                }
            )
        result = {
            "belt_speed_m_s": speed_m_s,
            "belt_seconds": seconds,
            "sim_seconds": round(float(world.clock.now_s()), 4),
            "belt_start_s": round(t_start, 4),
            "seed": seed,
            "objects": objects,
            "timeline": [
                {
                    "stage": e.stage,
                    "start_s": round(e.start_s, 4),
                    "duration_s": round(e.duration_s, 4),
                    "kind": e.kind,
                }
                for e in world.clock.timeline
            ],
            "T_world_camera_global": frame.T_world_camera.round(6).tolist(),
        }
    (out_dir / "scene.json").write_text(json.dumps(result, indent=2))
    return result


def observe_global_view(
    world: SimWorld, pipeline: PipelineConfig | None = None
) -> tuple[RGBDFrame, list[Detection], float]:
    """Settle the cell, take the global (diagonal) view and segment it from the simulator's truth.

    Detections outside the belt's region of interest and those inside another's box are dropped,
    as in the pipeline's global detection.

    Returns:
        The frame, the detections, and the seconds segmentation and filtering took.
    """
    pipeline = pipeline or PipelineConfig()
    world.settle(1.0)
    move_camera_to(
        world, diagonal_view(pipeline.global_eye_m, pipeline.global_target_m), "motion:to_global_view"
    )
    frame = world.camera.capture()
    truths = [
        ObjectTruth(p.model.category, p.model.mesh, world.object_pose(i))
        for i, p in enumerate(world.placed_objects)
    ]
    t0 = time.perf_counter()
    detections = SimSegmenter(lambda: truths, instance_ids_of).segment(frame)
    roi_lo, roi_hi = world.cell.belt_roi()
    detections = filter_contained(filter_belt_roi(frame, detections, roi_lo, roi_hi))
    return frame, detections, time.perf_counter() - t0
