"""Golden plans: the pipeline's front stages on five scenarios, pinned to recorded output.

Each case builds the simulated cell as ``beltgrasp.experiments.episode.run_episode`` does (belt
stopped, ``compute_time_scale = 0``, textures off) and runs the pipeline's own stages
``global_detection`` → ``similarity_matching`` → ``planning_objects`` → ``static_planning``. What is
pinned: the detections' ``S_c``, each match's reference, scale, fitness, score and pose, the grasp
sequence with ``P``, ``|G_p|``, ``|G_u|`` and the rejection counts, the top grasps (``T_world_grasp``,
width, label), the centres of every usable grasp, and the local observation pose. A change to
registration, grasp pre-planning or the static planner that moves any of them fails here, with
the differences listed.

Open3D's RANSAC is not deterministic under a seed with its default thread pool (measured, five
repeats of these scenarios: P3-C1-A1 changed references and the grasp order, P2-C3-A3's bottle pose
moved by up to 2e-2 in a rotation entry; the other three were bit-identical). With Open3D held to
one thread, three repeats of all five were bit-identical, so the cases run on one thread and the
tolerances below only absorb floating-point noise across machines.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from golden_compare import check_golden

from beltgrasp.experiments.scenarios import load_scenario
from beltgrasp.experiments.settings import Settings
from beltgrasp.objects import open_database
from beltgrasp.perception.segmentation import ObjectTruth, SimSegmenter, SimSegmenterConfig
from beltgrasp.pipeline import global_detection, planning_objects, similarity_matching, static_planning
from beltgrasp.world.sim import SimWorld
from beltgrasp.world.sim_frame import instance_ids_of

pytestmark = pytest.mark.usefixtures("one_open3d_thread")  # see the module docstring

SCENARIOS = ("P1-C1-A1", "P2-C3-A3", "P3-C1-A1", "P2-C1-A3", "P1-C3-A6")
SEED = 0
TOP_GRASPS = 5

TOLERANCES = {
    "S_c": 1e-6,
    "S_f": 1e-6,
    "fitness": 1e-6,
    "score": 1e-6,
    "scale": 1e-6,  # 1e-7 apart between two x86-64 CPUs (P2-C1-A3)
    "P": 1e-6,
    "T_world_model": 1e-6,  # rotation entries and metres
    "T_world_grasp": 1e-6,
    "width_m": 1e-7,
    "centers_world": 1e-6,
    "offset_m": 1e-7,
    "T_world_camera": 1e-6,
}


def _rounded(a: Any, decimals: int = 9) -> Any:
    return np.round(np.asarray(a, dtype=float), decimals).tolist()


def front_stages(scenario_id: str, seed: int = SEED) -> dict[str, Any]:
    """The front stages' output of one scenario as JSON-able values."""
    settings = Settings().with_overrides(
        {"camera": {"seed": seed}, "clock": {"compute_time_scale": 0.0}, "sim": {"textures": False}}
    )
    wcfg, pcfg = settings.workcell, settings.pipeline
    scenario = load_scenario(scenario_id, wcfg)
    database = open_database("builtin")
    if scenario.excluded_model_ids:
        database = database.without(scenario.excluded_model_ids)
    with SimWorld(wcfg, scenario.placed()) as world:

        def truth() -> list[ObjectTruth]:
            return [
                ObjectTruth(p.model.category, p.model.mesh, world.object_pose(i))
                for i, p in enumerate(world.placed_objects)
            ]

        segmenter = SimSegmenter(truth, instance_ids_of, SimSegmenterConfig(seed=seed))
        observation = global_detection(world, segmenter, pcfg)
        matches = similarity_matching(world, observation, database, pcfg)
        objects = planning_objects(observation, matches, database, world, pcfg)
        plan, local = static_planning(world, objects, pcfg)
    return {
        "scenario": scenario_id,
        "seed": seed,
        "detections": [
            {"category": d.category, "S_c": round(float(d.confidence), 9)} for d in observation.detections
        ],
        "matches": [
            {
                "category": m.category,
                "reference": m.reference,
                "scale": round(float(m.scale), 12),
                "fitness": round(float(m.fitness), 9),
                "score": round(float(m.score), 9),
                "T_world_model": None if m.T_world_model is None else _rounded(m.T_world_model),
            }
            for m in matches
        ],
        "offset_m": _rounded(plan.offset_m),
        "sequence": [
            {
                "object": e.name,
                "rank": e.rank,
                "P": round(float(e.P), 9),
                "G_p": e.G_p,
                "G_u": e.G_u,
                "n_stable": e.n_stable,
                "n_potential": e.n_potential,
                "n_candidates": len(e.candidates),
                "n_usable": len(e.grasps),
                "reason": e.reason,
                "rejected": {k: v for k, v in e.rejected.items() if v},
                "top_grasps": [
                    {
                        "T_world_grasp": _rounded(e.grasps.T_frame_grasp[i]),
                        "width_m": round(float(e.grasps.width_m[i]), 9),
                        "label": e.labels[i],
                    }
                    for i in range(min(TOP_GRASPS, len(e.grasps)))
                ],
                "centers_world": _rounded(e.grasps.centers),
            }
            for e in plan.sequence
        ],
        "T_world_camera": _rounded(local.T_world_camera),
    }


@pytest.mark.parametrize("scenario_id", SCENARIOS)
def test_front_stages_match_the_golden_plan(scenario_id: str) -> None:
    check_golden(f"{scenario_id}.json", front_stages(scenario_id), TOLERANCES)
