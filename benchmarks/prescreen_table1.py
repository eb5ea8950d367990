"""The category restriction on the built-in Table 1: which objects' candidates and references it changes.

For each of the paper's scenarios (``--limit N``: the first N) the twin is built with the built-in
database, and the pipeline's own global detection (``pipeline.global_detection``: diagonal view, the
simulator's segmentation with its categories, clouds) gives each object's cloud. Each cloud is
pre-screened twice in the same run: by the offline pre-screen as shipped (restricted to the object's
or a related category) and by the ranking before issue 15 (every model, an unrelated category only
penalised, ``OfflineConfig(restrict_to_category=False)``). Where the two candidate lists differ, the
object is matched with each (``matching.matcher.match_cloud``, the pipeline's settings), so the
references, their categories and their scores can be compared.

    python benchmarks/prescreen_table1.py --out prescreen_table1.json [--limit N]

Writes the share of objects with the same candidates, the share whose old candidates held a model of
another category, the share with the same reference, the references of another category under each
ranking, and per-object records.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
# One thread, as sweep workers run: Open3D's RANSAC repeats bit for bit only then, so a reference that
# differs between the two rankings differs because of them.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import open3d as o3d

from beltgrasp.experiments.episode import episode_world
from beltgrasp.experiments.settings import Settings
from beltgrasp.matching.matcher import match_cloud
from beltgrasp.matching.prescreen_categories import IN_CATEGORY, category_relation
from beltgrasp.matching.prescreen_offline import OfflineConfig, OfflinePreScreener
from beltgrasp.objects import open_database
from beltgrasp.objects.scenarios import scenario_ids
from beltgrasp.pipeline import global_detection


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--limit", type=int, default=None, help="only the first N scenarios")
    args = p.parse_args(argv)
    o3d.utility.set_max_threads(1)
    settings = Settings().with_overrides({"clock": {"compute_time_scale": 0.0}})
    pipeline = settings.pipeline
    k = pipeline.match.k
    database = open_database("builtin")
    records: list[dict[str, Any]] = []
    t_start = time.perf_counter()
    ids = scenario_ids()[: args.limit]
    for n, scenario in enumerate(ids):
        with episode_world(scenario, 5.5, database, settings) as scene:
            world, db = scene.world, scene.database
            observation = global_detection(world, scene.segmenter, pipeline)
            belt_z_m = world.cell.belt.top_z_m
            new = OfflinePreScreener(db, pipeline.prescreen.offline, belt_z_m=belt_z_m)
            old_config = OfflineConfig(**{**vars(pipeline.prescreen.offline), "restrict_to_category": False})
            old = OfflinePreScreener(db, old_config, belt_z_m=belt_z_m)
            for cloud in observation.clouds:
                det = cloud.detection
                truth = None
                if det.instance_index is not None:
                    truth = world.placed_objects[det.instance_index].model.model_id
                ids_new = new.candidates(det.category, k, cloud)
                ids_old = old.candidates(det.category, k, cloud)
                rec: dict[str, Any] = {
                    "scenario": scenario,
                    "object": truth,
                    "category": det.category,
                    "candidates": ids_new,
                    "candidates_penalty_only": ids_old,
                    "same_candidates": ids_new == ids_old,
                    "penalty_only_had_other_category": any(
                        category_relation(det.category, db.category_of(i)) not in IN_CATEGORY for i in ids_old
                    ),
                }
                if ids_new != ids_old:
                    for key, pre in (("restricted", new), ("penalty_only", old)):
                        r = match_cloud(observation.frame, cloud, db, pre, pipeline.match, belt_z_m=belt_z_m)
                        rec[key] = {
                            "reference": r.reference,
                            "reference_category": r.reference_category,
                            "in_category": r.category_relation in IN_CATEGORY,
                            "score": round(r.score, 4),
                            "S_f": round(r.fitness, 4),
                            "scale": round(r.scale, 4),
                        }
                    rec["same_reference"] = rec["restricted"]["reference"] == rec["penalty_only"]["reference"]
                else:
                    rec["same_reference"] = True
                records.append(rec)
        print(f"{n + 1}/{len(ids)} {scenario} {time.perf_counter() - t_start:.0f} s", flush=True)
        _write(args.out, records, len(ids))
    return 0


def _write(path: Path, records: list[dict[str, Any]], n_scenarios: int) -> None:
    def share(key: str) -> float | None:
        return round(float(np.mean([bool(r[key]) for r in records])), 4) if records else None

    changed = [r for r in records if not r["same_candidates"]]
    out = {
        "n_scenarios": n_scenarios,
        "n_objects": len(records),
        "same_candidates_share": share("same_candidates"),
        "penalty_only_had_other_category_share": share("penalty_only_had_other_category"),
        "same_reference_share": share("same_reference"),
        "changed_candidates": len(changed),
        "changed_reference": sum(1 for r in records if not r["same_reference"]),
        "reference_other_category_restricted": sum(
            1 for r in changed if not r["restricted"]["in_category"] and r["restricted"]["reference"]
        ),
        "reference_other_category_penalty_only": sum(
            1 for r in changed if not r["penalty_only"]["in_category"] and r["penalty_only"]["reference"]
        ),
        "unmatched_restricted": sum(1 for r in changed if r["restricted"]["reference"] is None),
        "unmatched_penalty_only": sum(1 for r in changed if r["penalty_only"]["reference"] is None),
        "mean_score_changed_restricted": _mean([r["restricted"]["score"] for r in changed]),
        "mean_score_changed_penalty_only": _mean([r["penalty_only"]["score"] for r in changed]),
        "objects": records,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))


def _mean(values: list[float]) -> float | None:
    return round(float(np.mean(values)), 4) if values else None


if __name__ == "__main__":
    sys.exit(main())
