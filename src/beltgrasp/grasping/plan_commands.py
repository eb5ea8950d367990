"""``beltgrasp plan``: global detection, matching and static planning of one scenario.

Builds the simulated cell with the scenario's objects, takes the global (diagonal) observation,
segments, builds the object clouds, matches each to the database (pre-screen, RANSAC + ICP), plans
(or reuses, within the process) the reference models' antipodal grasps, transfers them, and runs the
static planner at ``p_0`` with the adaptive local observation pose. Writes ``DIR/plan.json`` (key
``sequence``: per object in grasp order ``object``, ``P``, ``G_p``, ``G_u``, ``S_c``, ``S_f`` and up to
20 ``grasps`` as 4x4 ``T_world_grasp`` at ``p_0`` with their widths; ``local_observation_pose`` as a
4x4 ``T_world_camera``; ``seconds`` per step) and ``DIR/plan.png`` (the Fig. 3-like picture).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.observation import ObservationConfig, local_observation_pose
from beltgrasp.grasping.static_planner import plan_static
from beltgrasp.grasping.static_types import PlanningObject, StaticPlannerConfig
from beltgrasp.objects.database import ObjectDatabase

log = logging.getLogger(__name__)

MAX_GRASPS_IN_JSON = 20
_GRASP_CACHE: dict[tuple[str, str], GraspSet] = {}


def add_plan_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``plan`` on an ``argparse`` sub-parser collection; its ``func`` runs it."""
    from beltgrasp.matching.prescreen import PRESCREEN_KINDS

    sp = subparsers.add_parser("plan", help="global detection, matching and static grasp planning")
    sp.add_argument("--scenario", required=True, help="scenario id (P3-C1-A1 ...) or scenario file")
    sp.add_argument("--out", required=True, help="output directory")
    sp.add_argument(
        "--prescreen", choices=PRESCREEN_KINDS, default="offline", help="pre-screener (default offline)"
    )
    sp.add_argument("--database", default="builtin", help="object database: 'builtin' or a YCB folder")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sp.set_defaults(func=cmd_plan)
    return sp


def cmd_plan(args: argparse.Namespace) -> int:
    """The ``plan`` command's function (returns the exit code)."""
    from beltgrasp.objects.database import open_database

    out = run_plan(
        Path(args.out), args.scenario, open_database(args.database), args.prescreen, seed=args.seed
    )
    for e in out["sequence"]:
        log.info(
            "%d. %-22s P %.3f |G_p| %d |G_u| %d S_c %.2f S_f %.2f%s",
            e["rank"] + 1,
            e["object"],
            e["P"],
            e["G_p"],
            e["G_u"],
            e["S_c"],
            e["S_f"],
            "" if e["reason"] is None else f"  ({e['reason']})",
        )
    for u in out["unplanned"]:
        log.info("not planned: %s (%s)", u["object"], u["reason"])
    log.info(
        "static planning %.3f s; wrote %s/plan.json and plan.png", out["seconds"]["static_planning"], args.out
    )
    return 0


def reference_grasps(database: ObjectDatabase, model_id: str) -> GraspSet:
    """The model's antipodal grasps in its frame, planned once per process (keyed by mesh hash)."""
    from beltgrasp.grasping.antipodal import plan_antipodal_grasps

    model = database.get(model_id)
    key = (model_id, model.mesh_hash)
    if key not in _GRASP_CACHE:
        _GRASP_CACHE[key] = plan_antipodal_grasps(model).grasps
    return _GRASP_CACHE[key]


def run_plan(
    out_dir: Path,
    scenario: str,
    database: ObjectDatabase,
    prescreen: str = "offline",
    config: StaticPlannerConfig | None = None,
    seed: int = 0,
    model_points: int = 400,
) -> dict[str, Any]:
    """Observe, match and plan one scenario; write ``plan.json`` and ``plan.png``; returns the JSON.

    Raises:
        InputDataError: unknown scenario, or the matching module is missing.
    """
    try:
        from beltgrasp.matching.matcher import (
            MatchConfig,
            match_objects,
            posed_reference_points,
            transfer_match_grasps,
        )
        from beltgrasp.matching.prescreen import make_prescreener
    except ImportError as exc:  # the matching stage is another issue's
        raise InputDataError(f"'plan' needs the matching stage (beltgrasp.matching): {exc}") from exc
    from beltgrasp.experiments.scene import ObservationPoses, observe_global_view
    from beltgrasp.grasping.plan_figure import write_plan_figure
    from beltgrasp.objects.scenarios import load_scenario
    from beltgrasp.perception.clouds import object_cloud
    from beltgrasp.world.config import WorkcellConfig
    from beltgrasp.world.sim import SimWorld

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    cell = WorkcellConfig()
    b = cell.belt
    cfg = config or StaticPlannerConfig(
        belt_top_z_m=b.top_z_m, belt_center_y_m=b.center_y_m, belt_width_m=b.width_m
    )
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    placed = load_scenario(scenario).placed()
    seconds["scenario"] = time.perf_counter() - t0
    mcfg = MatchConfig()
    poses = ObservationPoses()
    with SimWorld(cell, placed) as world:
        frame, detections, seconds["segmentation"] = observe_global_view(world, poses)
        t0 = time.perf_counter()
        clouds, kept = [], []
        unplanned: list[dict[str, Any]] = []
        for det in detections:
            try:
                clouds.append(object_cloud(frame, det, mcfg.cloud))
                kept.append(det)
            except InputDataError as exc:
                unplanned.append(
                    {"object": det.category, "instance_index": det.instance_index, "reason": str(exc)}
                )
        seconds["clouds"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        results = match_objects(frame, clouds, database, make_prescreener(prescreen, database), mcfg)
        seconds["matching"] = time.perf_counter() - t0
        seconds["grasp_preplanning"] = 0.0
        seconds["transfer"] = 0.0
        objects: list[PlanningObject] = []
        info: dict[str, dict[str, Any]] = {}
        stroke = world.gripper.spec.stroke_m
        for det, cloud, r in zip(kept, clouds, results, strict=True):
            idx = det.instance_index
            name = f"{det.category}#{idx}" if idx is not None else det.category
            truth = world.placed_objects[idx].model if idx is not None else None
            fits = None if truth is None else bool(float(np.min(truth.extents_m)) <= stroke)
            rec = {"true_model": None if truth is None else truth.model_id, "fits_stroke": fits}
            if not r.ok or r.T_world_model is None or r.reference is None:
                unplanned.append({"object": name, **rec, "reason": f"matching failed: {r.error}"})
                continue
            t1 = time.perf_counter()
            g_obj = reference_grasps(database, r.reference)
            seconds["grasp_preplanning"] += time.perf_counter() - t1
            t1 = time.perf_counter()
            g_world = transfer_match_grasps(g_obj, r, stroke, AntipodalConfig().min_open_clearance_m)
            seconds["transfer"] += time.perf_counter() - t1
            pts = (
                posed_reference_points(database.get(r.reference), r, model_points, seed)
                if model_points
                else None
            )
            objects.append(
                PlanningObject(
                    name,
                    cloud.points_world,
                    g_world,
                    float(r.confidence),
                    float(r.fitness),
                    normals_world=cloud.normals_world,
                    model_points_world=pts,
                    camera_position_world=cloud.camera_position_world,
                )
            )
            info[name] = {**rec, "reference": r.reference}
        if not objects:
            raise InputDataError(f"scenario {scenario}: no object was matched, nothing to plan")
        t0 = time.perf_counter()
        obs = local_observation_pose(
            [o.points_world for o in objects],
            world.kinematics,
            world.camera.T_flange_camera,
            cell.arm.home_q_rad,
            ObservationConfig(preferred_x_m=poses.local_x_m, p0_x_m=cfg.p0_x_m),
            cfg,
        )
        seconds["observation_pose"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        plan = plan_static(objects, world.kinematics, world.gripper.spec, cfg, local_observation=obs)
        seconds["static_planning"] = time.perf_counter() - t0
    seconds["planning_total"] = sum(
        seconds[k]
        for k in ("segmentation", "clouds", "matching", "transfer", "observation_pose", "static_planning")
    )
    sequence = []
    for e in plan.sequence:
        k = min(len(e.grasps), MAX_GRASPS_IN_JSON)
        sequence.append(
            {
                "rank": e.rank,
                "object": e.name,
                "P": round(e.P, 5),
                "G_p": e.G_p,
                "G_u": e.G_u,
                "S_c": round(e.S_c, 4),
                "S_f": round(e.S_f, 4),
                "n_stable": e.n_stable,
                "n_potential": e.n_potential,
                "n_candidates": len(e.candidates),
                **info.get(e.name, {}),
                "grasps": [
                    {
                        "T_world_grasp": np.round(e.grasps.T_frame_grasp[i], 6).tolist(),
                        "width_m": round(float(e.grasps.width_m[i]), 5),
                        "label": e.labels[i],
                        "q_rad": np.round(e.q_rad[i], 6).tolist(),
                    }
                    for i in range(k)
                ],
                "rejected": {kk: v for kk, v in e.rejected.items() if v},
                "seconds": round(e.seconds, 5),
                "reason": e.reason,
            }
        )
    out = {
        "scenario": scenario,
        "prescreen": prescreen,
        "database": database.name,
        "n_placed": len(placed),
        "n_detected": len(detections),
        "offset_to_p0_m": np.round(plan.offset_m, 6).tolist(),
        "sequence": sequence,
        "unplanned": unplanned,
        "local_observation_pose": np.round(obs.T_world_camera, 6).tolist(),
        "local_observation_q_rad": np.round(obs.q_rad, 6).tolist(),
        "seconds": {k: round(v, 5) for k, v in seconds.items()},
    }
    (out_dir / "plan.json").write_text(json.dumps(out, indent=2))
    write_plan_figure(out_dir / "plan.png", plan, title=f"{scenario}: static plan at p_0")
    return out
