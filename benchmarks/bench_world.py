"""Workcell twin costs: render rate of the wrist camera and simulation speed of the full cell.

Writes JSON. Each figure is paired with a baseline measured in the same run (shared machines drift):
render frames/s with simple objects vs textured YCB scans vs RGB alone, and simulation speed with five
touching objects vs the empty cell.

    python benchmarks/bench_world.py --out bench_world.json [--ycb-root DIR] [--frames 20]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from beltgrasp.experiments.scene import demo_clutter
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.ycb import find_ycb_root
from beltgrasp.pipeline import PipelineConfig, move_camera_to
from beltgrasp.robot.camera_poses import diagonal_view
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld

FIVE = (
    "005_tomato_soup_can",
    "004_sugar_box",
    "006_mustard_bottle",
    "010_potted_meat_can",
    "003_cracker_box",
)


def _world(db: ObjectDatabase, ids: tuple[str, ...]) -> SimWorld:
    cfg = WorkcellConfig()
    placed = demo_clutter([db.get(i) for i in ids], cfg.belt, np.random.default_rng(0)) if ids else []
    w = SimWorld(cfg, placed)
    w.settle(1.0)
    p = PipelineConfig()
    move_camera_to(w, diagonal_view(p.global_eye_m, p.global_target_m), "motion:to_global_view")
    return w


def render_rate(world: SimWorld, frames: int) -> dict[str, float]:
    """Frames/s of full RGB + depth + ids captures, of depth alone (the tracking stream), and of RGB
    alone, at the camera's resolution."""
    world.camera.capture()  # creates the renderer and uploads textures
    t = time.perf_counter()
    for _ in range(frames):
        world.camera.capture()
    full = frames / (time.perf_counter() - t)
    t = time.perf_counter()
    for _ in range(frames):
        world.camera.capture(with_ids=False, with_rgb=False)
    depth_only = frames / (time.perf_counter() - t)
    r = world.make_renderer(world.config.camera.height_px, world.config.camera.width_px)
    opt = world.scene_option()
    t = time.perf_counter()
    for _ in range(frames):
        r.update_scene(world.data, camera="wrist_camera", scene_option=opt)
        r.render()
    rgb = frames / (time.perf_counter() - t)
    r.close()
    return {"rgb_depth_ids_fps": full, "depth_only_fps": depth_only, "rgb_only_fps": rgb}


def sim_speed(world: SimWorld, sim_seconds: float) -> float:
    """Simulated seconds per wall second with the belt running (objects in contact)."""
    world.belt.set_speed(0.055)
    t = time.perf_counter()
    world.clock.wait(sim_seconds)
    return sim_seconds / (time.perf_counter() - t)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="JSON output file (default: stdout)")
    ap.add_argument(
        "--ycb-root", type=Path, default=None, help="YCB folder (default: ../shared/ycb if present)"
    )
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--sim-seconds", type=float, default=4.0)
    args = ap.parse_args()

    builtin = open_database("builtin")
    result: dict[str, object] = {"machine": platform.platform(), "cpus": os.cpu_count()}
    with _world(builtin, ()) as empty:
        empty_speed = sim_speed(empty, args.sim_seconds)
    with _world(builtin, FIVE) as five:
        simple = render_rate(five, args.frames)
        five_speed = sim_speed(five, args.sim_seconds)
    result["render_simple"] = simple
    result["sim_realtime_factor_empty_cell"] = empty_speed
    result["sim_realtime_factor_five_touching_builtin"] = five_speed
    result["sim_ratio_five_vs_empty"] = five_speed / empty_speed
    ycb_root = args.ycb_root or find_ycb_root()
    if ycb_root is not None:
        ycb = open_database(str(ycb_root))
        with _world(ycb, FIVE) as scans:
            textured = render_rate(scans, args.frames)
            scans_speed = sim_speed(scans, args.sim_seconds)
        result["render_textured_ycb"] = textured
        result["render_ratio_textured_vs_simple"] = (
            textured["rgb_depth_ids_fps"] / simple["rgb_depth_ids_fps"]
        )
        result["sim_realtime_factor_five_touching_ycb"] = scans_speed
    else:
        result["render_textured_ycb"] = "skipped: no YCB folder (pass --ycb-root)"
    result["targets"] = {"rgb_depth_ids_fps_simple": 15.0, "sim_realtime_factor_five_touching": 5.0}
    text = json.dumps(result, indent=2)
    if args.out:
        args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
