"""Latency from the global frame to the first motion command over the P3 scenarios (issue 8).

For each P3 scenario (five objects), the simulated cell is built with the clutter at the belt's start
and the belt running; the pipeline's own stage functions are then called as in ``run_task_cycle``:

- ``global_detection`` (timed: segmentation + clouds, read from the world clock's timeline; the motion
  to the global view and the frame capture are not compute);
- ``similarity_matching`` (offline pre-screen; from the timeline);
- ``planning_objects`` (grasp lookup in memory + transfer; timed here, since the pipeline does
  not wrap it in a clock stage). The database is prepared *before* timing, as every episode does
  before its belt starts (``pipeline.prepare.prepare_database``: grasps, features, descriptors), so
  offline work is not counted;
- ``static_planning`` (local observation pose + static plan; from the timeline).

Their sum is the time from the frame to the plan. The arm does not wait for it: with
``move_while_matching`` (the default) it leaves for the local view once the clouds give the local
observation pose, so the first motion command comes after segmentation, clouds and that pose
(``first_motion``), and matching and static planning run while it moves. The world clock charges
compute at ``compute_time_scale`` 1.0 (wall time), so this is what the belt sees.

Baseline, in the same run and on the same global observation: the matching settings before the
speed-up (``LEGACY_MATCH``: k = 8, 5 mm voxels, 10k RANSAC iterations, four upright ICP starts on every
candidate, the two best hypotheses refined). The two variants take turns first per scenario so load
drift hits both alike. Besides the times, each variant's match quality is recorded on the scenario's
ground truth: per matched object, the share of the reference's top 10 transferred grasps that are
valid on the true mesh at its true pose at capture (as ``benchmarks/matching.py``).

    python benchmarks/bench_cycle_latency.py --out /tmp/cycle.json [--limit N] [--no-baseline]
        [--time-measure process]

``--time-measure process`` charges CPU seconds of this process instead of wall seconds (steadier on a
loaded machine; the target is stated for wall time on a quiet one).

Writes per stage and in total the median, p90 and max seconds, the 2 s target, and the baseline's
medians with the ratio ``baseline / ours``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any, Literal

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np

from beltgrasp.experiments.scenarios import load_scenario
from beltgrasp.grasping.cache import load_or_plan
from beltgrasp.grasping.transfer import transfer_grasps
from beltgrasp.matching.matcher import MatchConfig, MatchResult
from beltgrasp.matching.registration_types import RegistrationConfig
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.scenarios import scenario_ids
from beltgrasp.perception.segmentation import ObjectTruth, SimSegmenter, SimSegmenterConfig
from beltgrasp.pipeline import (
    PipelineConfig,
    global_detection,
    planning_objects,
    similarity_matching,
    static_planning,
)
from beltgrasp.pipeline.prepare import prepare_database
from beltgrasp.pipeline.stages import observation_pose
from beltgrasp.robot.gripper import gripper_preset
from beltgrasp.world.clock import ClockConfig
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld
from beltgrasp.world.sim_frame import instance_ids_of

log = logging.getLogger("bench.cycle_latency")

TARGET_S = 1.0  # issue 15 (issue 8 asked for 2 s)
STAGES = ("segmentation_clouds", "matching", "planning_objects", "static_planning")
TOP_GRASPS = 10

LEGACY_MATCH = MatchConfig(
    k=8,
    registration=RegistrationConfig(
        voxel_m=0.005,
        ransac_max_iterations=10_000,
        ransac_confidence=0.999,
        icp_coarse_iterations=15,
        icp_max_iterations=30,
        refine_top=2,
        coarse_score_stride_px=1,
        ransac_skip_score=2.0,  # never skip: every candidate got RANSAC and the four upright starts
        coarse_voxel_m=None,
    ),
)
"""The matching settings before the speed-up (Dec 2026: 7 s for five objects)."""


def _valid_share_fn() -> Any:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from matching import valid_share  # benchmarks/matching.py

    return valid_share


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    if len(a) == 0:
        return {"median": float("nan"), "p90": float("nan"), "max": float("nan")}
    return {
        "median": round(float(np.median(a)), 4),
        "p90": round(float(np.percentile(a, 90)), 4),
        "max": round(float(a.max()), 4),
    }


def _quality(
    matches: list[MatchResult],
    database: ObjectDatabase,
    truth_models: list[ObjectModel],
    truth_poses: list[np.ndarray],
    valid_share: Any,
) -> list[float]:
    """Per object: share of the reference's top grasps valid on the true mesh (0 when unmatched)."""
    out = []
    for m in matches:
        if m.instance_index is None:
            continue
        if m.reference is None or m.T_world_model is None:
            out.append(0.0)
            continue
        grasps = load_or_plan(database.get(m.reference)).grasps.sorted_by_quality()
        top = grasps.subset(np.arange(min(TOP_GRASPS, len(grasps))))
        i = m.instance_index
        out.append(float(valid_share(transfer_grasps(top, m.T_world_model), truth_models[i], truth_poses[i])))
    return out


def run_scenario(
    scenario_id: str,
    database: ObjectDatabase,
    variants: dict[str, PipelineConfig],
    order: list[str],
    speed_cm_s: float,
    valid_share: Any,
    time_measure: str = "wall",
) -> dict[str, Any]:
    """One scenario: global detection once, then each variant's matching and planning on it."""
    measure: Literal["wall", "process"] = "process" if time_measure == "process" else "wall"
    clock = ClockConfig(compute_time_scale=1.0, time_measure=measure)
    wcfg = dataclasses.replace(WorkcellConfig(), clock=clock)
    scenario = load_scenario(scenario_id, wcfg)
    db = database.without(scenario.excluded_model_ids) if scenario.excluded_model_ids else database
    rec: dict[str, Any] = {"scenario": scenario_id}
    with SimWorld(wcfg, scenario.placed()) as world:
        poses_at_segmentation: list[np.ndarray] = []

        def truth() -> list[ObjectTruth]:
            poses = [world.object_pose(i) for i in range(len(world.placed_objects))]
            poses_at_segmentation[:] = poses
            return [
                ObjectTruth(p.model.category, p.model.mesh, T)
                for p, T in zip(world.placed_objects, poses, strict=True)
            ]

        segmenter = SimSegmenter(truth, instance_ids_of, SimSegmenterConfig(seed=0))
        world.belt.set_speed(speed_cm_s / 100.0)
        first = next(iter(variants.values()))
        n0 = len(world.clock.timeline)
        obs = global_detection(world, segmenter, first)
        det = {e.stage: e.duration_s for e in world.clock.timeline[n0:] if e.kind == "compute"}
        t_seg = det.get("segmentation", 0.0) + det.get("clouds", 0.0)
        # With move_while_matching the arm leaves for the local view once this pose is known.
        n0 = len(world.clock.timeline)
        observation_pose(world, obs.clouds, first)
        t_pose = sum(e.duration_s for e in world.clock.timeline[n0:] if e.kind == "compute")
        rec["n_objects"] = len(obs.clouds)
        truth_models = [p.model for p in world.placed_objects]
        truth_poses = list(poses_at_segmentation)
        for name in order:
            cfg = variants[name]
            n0 = len(world.clock.timeline)
            matches = similarity_matching(world, obs, db, cfg)
            timer = time.process_time if time_measure == "process" else time.perf_counter
            t0 = timer()
            objects = planning_objects(obs, matches, db, world, cfg)
            t_objects = timer() - t0
            t_static = float("nan")
            if objects:
                static_planning(world, objects, cfg)
            charged = {e.stage: e.duration_s for e in world.clock.timeline[n0:] if e.kind == "compute"}
            t_match = charged.get("matching", 0.0)
            t_static = charged.get("static_planning", 0.0) if objects else 0.0
            quality = _quality(matches, db, truth_models, truth_poses, valid_share)
            stages = {
                "segmentation_clouds": t_seg,
                "matching": t_match,
                "planning_objects": t_objects,
                "static_planning": t_static,
            }
            total = sum(stages.values())
            rec[name] = {
                "seconds": {k: round(v, 4) for k, v in stages.items()},
                "total_s": round(total, 4),
                "first_motion_s": round(t_seg + t_pose if cfg.move_while_matching else total, 4),
                "n_matched": sum(1 for m in matches if m.ok),
                "references": [m.reference for m in matches],
                "scores": [round(m.score, 4) for m in matches],
                "transfer_valid": [round(q, 4) for q in quality],
                "matching_steps_s": {
                    k: round(float(sum(m.seconds.get(k, 0.0) for m in matches)), 4)
                    for k in ("features", "prescreen", "ransac", "icp", "score", "registration")
                },
            }
            log.info(
                "%s %-8s total %.2f s (seg+clouds %.2f, matching %.2f, objects %.2f, static %.2f) valid %.2f",
                scenario_id,
                name,
                rec[name]["total_s"],
                t_seg,
                t_match,
                t_objects,
                t_static,
                float(np.mean(quality)) if quality else 0.0,
            )
    return rec


def summarise(records: list[dict[str, Any]], names: list[str], args: argparse.Namespace) -> dict[str, Any]:
    """Medians, p90 and max per stage and in total, per variant, and the baseline ratio."""
    out: dict[str, Any] = {
        "benchmark": "cycle_latency",
        "what": "global frame to the plan (total: segmentation+clouds, matching, planning_objects, "
        "static_planning) and to the first motion command (first_motion: segmentation+clouds and the "
        "local view's pose when the arm moves while matching, else total); world-clock charges at "
        "compute_time_scale 1.0, offline pre-screen",
        "n_scenarios": len(records),
        "time_measure": args.time_measure,
        "target_s": TARGET_S,
        "belt_speed_cm_s": args.speed_cm_s,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "load_avg": os.getloadavg()},
    }
    for name in names:
        recs = [r[name] for r in records if name in r]
        out[name] = {
            "stages": {s: _stats([r["seconds"][s] for r in recs]) for s in STAGES},
            "total": _stats([r["total_s"] for r in recs]),
            "first_motion": _stats([r["first_motion_s"] for r in recs]),
            "transfer_valid_mean": round(float(np.mean([q for r in recs for q in r["transfer_valid"]])), 4)
            if recs
            else None,
            "matched_share": round(
                float(sum(r["n_matched"] for r in recs) / max(sum(len(r["references"]) for r in recs), 1)), 4
            ),
        }
    ours = out["ours"]
    # The first motion command leaves once the local view's pose is known (move_while_matching);
    # the plan is ready at "total", while the arm moves. Both are held to the target.
    ours["meets_target"] = bool(ours["first_motion"]["median"] <= TARGET_S)
    ours["plan_ready_meets_target"] = bool(ours["total"]["median"] <= TARGET_S)
    if "baseline" in out:
        base = out["baseline"]
        out["ratio_baseline_vs_ours"] = {
            "total_median": round(base["total"]["median"] / ours["total"]["median"], 3),
            "matching_median": round(
                base["stages"]["matching"]["median"] / ours["stages"]["matching"]["median"], 3
            ),
        }
        same = [
            a == b
            for r in records
            if "baseline" in r
            for a, b in zip(r["ours"]["references"], r["baseline"]["references"], strict=True)
        ]
        out["same_reference_share"] = round(float(np.mean(same)), 4) if same else None
    out["scenarios"] = records
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--limit", type=int, default=None, help="only N of the 50 P3 scenarios (spread)")
    p.add_argument("--speed-cm-s", type=float, default=11.0)
    p.add_argument("--no-baseline", action="store_true", help="skip the legacy-settings baseline")
    p.add_argument(
        "--time-measure", choices=("wall", "process"), default="wall", help="what the clock charges"
    )
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("beltgrasp").setLevel(logging.ERROR)
    ids = [s for s in scenario_ids() if s.startswith("P3-")]
    if args.limit is not None and args.limit < len(ids):
        ids = [ids[i] for i in np.linspace(0, len(ids) - 1, args.limit).round().astype(int)]
    database = open_database("builtin")
    ours = PipelineConfig()
    variants = {"ours": ours}
    if not args.no_baseline:
        variants["baseline"] = dataclasses.replace(ours, match=LEGACY_MATCH)
    # Offline preparation, as every episode does before its belt starts (pipeline.prepare).
    t0 = time.perf_counter()
    for cfg in variants.values():
        prepare_database(database, cfg, gripper_preset("robotiq_2f140"))
    log.info("prepared the database in %.1f s", time.perf_counter() - t0)
    valid_share = _valid_share_fn()
    names = list(variants)
    records = []
    for j, sid in enumerate(ids):
        order = names if j % 2 == 0 else names[::-1]
        records.append(
            run_scenario(sid, database, variants, order, args.speed_cm_s, valid_share, args.time_measure)
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summarise(records, names, args), indent=2))
    summary = summarise(records, names, args)
    args.out.write_text(json.dumps(summary, indent=2))
    log.info(
        "ours: first motion median %.2f s, plan ready median %.2f s (target %.1f s)",
        summary["ours"]["first_motion"]["median"],
        summary["ours"]["total"]["median"],
        TARGET_S,
    )
    if "ratio_baseline_vs_ours" in summary:
        log.info("baseline/ours: %s", summary["ratio_baseline_vs_ours"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
