"""The geometric segmenter on the global views of the paper's 150 scenarios, against the simulator's masks.

For each scenario the twin is built, the arm takes the global view, and one frame is captured. The truth
is the simulator's segmentation of that frame (its instance ids), filtered to the belt ROI as the
pipeline filters it. Each segmenter's detections are matched one-to-one to the true masks by IoU
(Hungarian assignment, scipy); a true mask with no partner scores 0.

Measured per segmenter: instance count right (share of views), matched IoU (median, p10), process time
per frame (median, p90). Ours (``GeometricSegmenterConfig()``: the clutter's footprint on the belt, split at
necks and steps) runs beside two baselines measured in the same run on the same frames: the image cuts
it replaced (depth jumps and concave seams, ``method = "image"``) and depth jumps alone.

    python benchmarks/segmentation.py --out segmentation.json [--limit N] [--depth-model simple|d435]

The issue's targets (count right in >= 90% of views, median IoU >= 0.85, <= 0.3 s per frame) are
written beside the figures. Category accuracy is not measured: this segmenter's category is "unknown".
``--depth-model d435`` renders the depth with the D435 edge model (shadows, flying pixels, 1 mm units).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
from scipy.optimize import linear_sum_assignment

from beltgrasp.experiments.episode import episode_world
from beltgrasp.experiments.settings import Settings
from beltgrasp.objects import open_database
from beltgrasp.objects.scenarios import scenario_ids
from beltgrasp.perception.geometric_segmenter import GeometricSegmenter, GeometricSegmenterConfig
from beltgrasp.perception.segmentation import filter_belt_roi, filter_contained
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.stages import move_camera_to
from beltgrasp.robot.camera_poses import diagonal_view

VARIANTS = {
    "ours": GeometricSegmenterConfig(),
    "image_cuts": GeometricSegmenterConfig(method="image"),
    "baseline_depth_jumps_only": GeometricSegmenterConfig(method="image", concave_angle_deg=0.0),
}
TARGETS = {"count_right_share": 0.90, "median_iou": 0.85, "seconds_per_frame": 0.3}


def matched_ious(truth: list[np.ndarray], found: list[np.ndarray]) -> list[float]:
    """IoU of each true mask with its one-to-one partner among ``found`` (0 without one)."""
    if not truth:
        return []
    iou = np.zeros((len(truth), max(len(found), 1)))
    for i, t in enumerate(truth):
        for j, f in enumerate(found):
            union = (t | f).sum()
            iou[i, j] = (t & f).sum() / union if union else 0.0
    rows, cols = linear_sum_assignment(-iou)
    out = np.zeros(len(truth))
    out[rows] = iou[rows, cols]
    return out.tolist()


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ious = np.concatenate([r["ious"] for r in rows]) if rows else np.zeros(0)
    times = np.array([r["seconds"] for r in rows])
    return {
        "views": len(rows),
        "count_right_share": float(np.mean([r["count_right"] for r in rows])),
        "under_split_share": float(np.mean([r["found"] < r["truth"] for r in rows])),
        "over_split_share": float(np.mean([r["found"] > r["truth"] for r in rows])),
        "median_iou": float(np.median(ious)),
        "p10_iou": float(np.percentile(ious, 10)),
        "seconds_per_frame_median": float(np.median(times)),
        "seconds_per_frame_p90": float(np.percentile(times, 90)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True, help="JSON file to write")
    ap.add_argument("--limit", type=int, default=None, help="only the first N scenarios")
    ap.add_argument(
        "--depth-model", choices=("simple", "d435"), default="simple", help="the twin's depth model"
    )
    args = ap.parse_args()
    settings = Settings().with_overrides(
        {
            "clock": {"compute_time_scale": 0.0},
            "episode": {"record_video": False},
            "camera": {"depth_model": args.depth_model},
        }
    )
    cfg = PipelineConfig()
    database = open_database("builtin")
    ids = scenario_ids()[: args.limit]
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in VARIANTS}
    for k, scenario in enumerate(ids):
        with episode_world(scenario, 5.5, database, settings) as scene:
            move_camera_to(scene.world, diagonal_view(cfg.global_eye_m, cfg.global_target_m), "view")
            frame = scene.world.camera.capture()
            lo, hi = scene.world.cell.belt_roi()
            truth = [
                d.mask
                for d in filter_contained(filter_belt_roi(frame, scene.segmenter.segment(frame), lo, hi))
            ]
            belt = scene.world.cell.belt
        order = list(VARIANTS) if k % 2 == 0 else list(reversed(VARIANTS))  # load drift hits all alike
        for name in order:
            segmenter = GeometricSegmenter(belt, VARIANTS[name])
            t0 = time.process_time()
            found = segmenter.segment(frame)
            seconds = time.process_time() - t0
            ious = matched_ious(truth, [d.mask for d in found])
            rows[name].append(
                {
                    "scenario": scenario,
                    "truth": len(truth),
                    "found": len(found),
                    "count_right": len(found) == len(truth),
                    "ious": [round(v, 4) for v in ious],
                    "seconds": round(seconds, 4),
                }
            )
        ours = rows["ours"][-1]
        print(
            f"{k + 1}/{len(ids)} {scenario}: truth {ours['truth']} found {ours['found']} IoU {ours['ious']}"
        )
    result = {
        "benchmark": "segmentation",
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
        },
        "depth_model": args.depth_model,
        "targets": TARGETS,
        "summary": {name: summary(r) for name, r in rows.items()},
        "views": rows,
    }
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
