"""``beltgrasp match`` and ``beltgrasp plan``: the front of the task cycle on one scenario, as an episode.

Both build the episode's world (:func:`beltgrasp.experiments.episode.episode_world`: the scenario at
the belt's start, the belt running at the given speed from t = 0) and call the pipeline's own stage
functions. So ``plan.json`` shows the references, sequence and grasps an episode of the same
scenario, speed and seed then executes (exactly so with ``--compute-time-scale 0``, where compute
costs no world time; otherwise within what the time spent computing moves the clutter).

- ``match``: global detection and similarity matching. Writes ``match.json`` (per object its
  category, ``S_c``, candidates, reference, scale, ``S_f``, two-sided score, seconds per step, and
  the truth it is judged against) and ``match.png`` (the frame with each reference ray-cast at its
  pose and the detection outlines).
- ``plan``: matching plus static planning and the adaptive local observation pose. Writes
  ``plan.json`` (the static plan at ``p_0`` as :func:`beltgrasp.experiments.records.plan_record`
  writes it for ``episode.json``, plus the matches) and ``plan.png`` (the paper's Fig. 3 picture).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.episode import episode_world
from beltgrasp.experiments.match_overlay import write_overlay
from beltgrasp.experiments.records import match_record, plan_record, timeline_record
from beltgrasp.experiments.settings import Settings
from beltgrasp.grasping.plan_figure import write_plan_figure
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.pipeline import global_detection, plan_cycle, similarity_matching

log = logging.getLogger(__name__)


def run_match(
    out_dir: Path,
    scenario: str,
    database: ObjectDatabase,
    speed_cm_s: float = 5.5,
    settings: Settings | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Global detection and matching on a scenario; writes ``match.json`` and ``match.png``."""
    settings = settings or Settings()
    with episode_world(scenario, speed_cm_s, database, settings, seed) as scene:
        world = scene.world
        observation = global_detection(world, scene.segmenter, settings.pipeline)
        matches = similarity_matching(world, observation, scene.database, settings.pipeline)
        objects = []
        for det, m in zip(observation.detections, matches, strict=True):
            rec = match_record(m, world, scene.database, scene.global_view_poses)
            if det.instance_index is not None:
                rec["true_model"] = world.placed_objects[det.instance_index].model.model_id
                rec["true_position_m"] = np.round(
                    scene.global_view_poses[det.instance_index][:3, 3], 5
                ).tolist()
            objects.append(rec)
        out = {
            "scenario": scenario,
            "speed_cm_s": speed_cm_s,
            "prescreen": settings.pipeline.prescreen.kind,
            "database": scene.database.name,
            "k": settings.pipeline.match.k,
            "n_placed": len(world.placed_objects),
            "n_detected": len(observation.detections),
            "objects": objects,
            "T_world_camera": np.round(observation.frame.T_world_camera, 6).tolist(),
            "timeline": timeline_record(world.clock.timeline),
        }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "match.json").write_text(json.dumps(out, indent=2))
    write_overlay(out_dir / "match.png", observation.frame, observation.detections, matches, scene.database)
    return out


def run_plan(
    out_dir: Path,
    scenario: str,
    database: ObjectDatabase,
    speed_cm_s: float = 5.5,
    settings: Settings | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """The cycle's front (detection, matching, static planning); writes ``plan.json`` and ``plan.png``.

    Raises:
        InputDataError: the front of the cycle failed (the message says at which stage and why).
    """
    settings = settings or Settings()
    with episode_world(scenario, speed_cm_s, database, settings, seed) as scene:
        world = scene.world
        cycle = plan_cycle(world, scene.segmenter, scene.database, settings.pipeline)
        if cycle.plan is None:
            raise InputDataError(f"scenario {scenario}: nothing to plan ({cycle.error})")
        planned = set(cycle.detection_of.values())
        out: dict[str, Any] = {
            "scenario": scenario,
            "speed_cm_s": speed_cm_s,
            "seed": seed,
            "prescreen": settings.pipeline.prescreen.kind,
            "database": scene.database.name,
            "n_placed": len(world.placed_objects),
            "n_detected": 0 if cycle.observation is None else len(cycle.observation.detections),
            "matches": [
                match_record(m, world, scene.database, scene.global_view_poses) for m in cycle.matches
            ],
            "unplanned": [
                {"detection": i, "category": m.category, "reason": m.error or "matching failed"}
                for i, m in enumerate(cycle.matches)
                if i not in planned
            ],
            "plan": plan_record(cycle.plan, cycle.static_local),
            "stage_totals_s": {k: round(v, 4) for k, v in world.clock.totals_s().items()},
        }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "plan.json").write_text(json.dumps(out, indent=2))
    write_plan_figure(out_dir / "plan.png", cycle.plan, title=f"{scenario}: static plan at p_0")
    return out
