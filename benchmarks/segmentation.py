"""The geometric segmenter on the global views of the paper's 150 scenarios, against the simulator's masks.

For each scenario the twin is built, the arm takes the global view, and one frame is captured. The truth
is the simulator's segmentation of that frame (its instance ids), filtered to the belt ROI as the
pipeline filters it. Each segmenter's detections are matched one-to-one to the true masks by IoU
(Hungarian assignment, scipy); a true mask with no partner scores 0.

Measured per segmenter: instance count right (share of views), matched IoU (median, p10), process time
per frame (median, p90), and the category: of the true instances whose one-to-one partner overlaps them
by IoU >= 0.5 (matched), the share whose partner carries their category (the truth is the simulator's
label of the object); and the same share over every true instance (one without a matched partner counts
as wrong). The category's baseline, measured on the same matched instances, is always answering the
most common true category of the run.

Ours (``GeometricSegmenterConfig()``: the clutter's footprint on the belt split at necks and steps, shape
categories) runs beside, on the same frames in the same run:

- ``no_categories``: ours with every piece "unknown" (what the shape classifier costs in time);
- ``no_colour_tops``: ours without the split of two tops of two colours (`perception/colour_tops.py`);
- ``image_cuts``: the image cuts the footprint replaced (depth jumps and concave seams,
  ``method = "image"``), without categories;
- ``baseline_depth_jumps_only``: the image cuts at depth jumps only (``concave_angle_deg = 0``).

    python benchmarks/segmentation.py --out segmentation.json [--limit N] [--depth-model simple|d435]

The issue's targets (count right in >= 90% of views, median IoU >= 0.85, category right for >= 80%
of instances, <= 0.3 s per frame) are written beside the figures. ``--depth-model d435`` renders the
depth with the D435 edge model (shadows, flying pixels, 1 mm units).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import Counter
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
from beltgrasp.perception.footprint_segmentation import FootprintConfig
from beltgrasp.perception.geometric_segmenter import GeometricSegmenter, GeometricSegmenterConfig
from beltgrasp.perception.segmentation import filter_belt_roi, filter_contained
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.stages import move_camera_to
from beltgrasp.robot.camera_poses import diagonal_view

VARIANTS = {
    "ours": GeometricSegmenterConfig(),
    "no_categories": GeometricSegmenterConfig(shape=None),
    "no_colour_tops": GeometricSegmenterConfig(footprint=FootprintConfig(colour_tops=None)),
    "image_cuts": GeometricSegmenterConfig(method="image", shape=None, on_top_share=0.0),
    "baseline_depth_jumps_only": GeometricSegmenterConfig(
        method="image", concave_angle_deg=0.0, shape=None, on_top_share=0.0
    ),
}
TARGETS = {
    "count_right_share": 0.90,
    "median_iou": 0.85,
    "category_right_share_matched": 0.80,
    "seconds_per_frame": 0.3,
}
MATCH_IOU = 0.5
"""A true instance and its one-to-one partner are matched when they overlap by at least this IoU."""


def matched_pairs(truth: list[np.ndarray], found: list[np.ndarray]) -> tuple[list[float], list[int]]:
    """IoU of each true mask with its one-to-one partner among ``found`` (0 without one), and the
    partner's index (-1 without one)."""
    if not truth:
        return [], []
    iou = np.zeros((len(truth), max(len(found), 1)))
    for i, t in enumerate(truth):
        for j, f in enumerate(found):
            union = (t | f).sum()
            iou[i, j] = (t & f).sum() / union if union else 0.0
    rows, cols = linear_sum_assignment(-iou)
    out = np.zeros(len(truth))
    partner = np.full(len(truth), -1)
    out[rows] = iou[rows, cols]
    partner[rows] = np.where(cols < len(found), cols, -1)
    return out.tolist(), partner.tolist()


def summary(rows: list[dict[str, Any]], most_common: str) -> dict[str, Any]:
    ious = np.concatenate([r["ious"] for r in rows]) if rows else np.zeros(0)
    times = np.array([r["seconds"] for r in rows])
    # A true instance without a matched partner (none, or one overlapping it by less than MATCH_IOU)
    # has no category said for it.
    pairs = [
        (true, said if iou >= MATCH_IOU else "none")
        for r in rows
        for true, said, iou in zip(r["truth_categories"], r["categories"], r["ious"], strict=True)
    ]
    matched = [
        (true, said)
        for r in rows
        for true, said, iou in zip(r["truth_categories"], r["categories"], r["ious"], strict=True)
        if iou >= MATCH_IOU
    ]
    per_category: dict[str, dict[str, float | None]] = {}
    for name in sorted({t for t, _ in pairs}):
        mine = [(t, s) for t, s in matched if t == name]
        per_category[name] = {
            "matched": len(mine),
            "right_share": float(np.mean([t == s for t, s in mine])) if mine else None,
        }
    return {
        "views": len(rows),
        "count_right_share": float(np.mean([r["count_right"] for r in rows])),
        "under_split_share": float(np.mean([r["found"] < r["truth"] for r in rows])),
        "over_split_share": float(np.mean([r["found"] > r["truth"] for r in rows])),
        "median_iou": float(np.median(ious)),
        "p10_iou": float(np.percentile(ious, 10)),
        "instances": len(pairs),
        "matched_instances": len(matched),
        "category_right_share_matched": float(np.mean([t == s for t, s in matched])) if matched else 0.0,
        "category_right_share_all": float(np.mean([t == s for t, s in pairs])) if pairs else 0.0,
        "category_baseline_most_common": {
            "category": most_common,
            "right_share_matched": float(np.mean([t == most_common for t, _ in matched])) if matched else 0.0,
        },
        "category_right_share_by_category": per_category,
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
            true_detections = filter_contained(filter_belt_roi(frame, scene.segmenter.segment(frame), lo, hi))
            truth = [d.mask for d in true_detections]
            truth_categories = [d.category for d in true_detections]
            belt = scene.world.cell.belt
        order = list(VARIANTS) if k % 2 == 0 else list(reversed(VARIANTS))  # load drift hits all alike
        for name in order:
            segmenter = GeometricSegmenter(belt, VARIANTS[name])
            t0 = time.process_time()
            found = segmenter.segment(frame)
            seconds = time.process_time() - t0
            ious, partners = matched_pairs(truth, [d.mask for d in found])
            rows[name].append(
                {
                    "scenario": scenario,
                    "truth": len(truth),
                    "found": len(found),
                    "count_right": len(found) == len(truth),
                    "ious": [round(v, 4) for v in ious],
                    "truth_categories": truth_categories,
                    "categories": [found[j].category if j >= 0 else "none" for j in partners],
                    "seconds": round(seconds, 4),
                }
            )
        ours = rows["ours"][-1]
        print(
            f"{k + 1}/{len(ids)} {scenario}: truth {ours['truth']} found {ours['found']} IoU {ours['ious']} "
            f"categories {ours['truth_categories']} -> {ours['categories']}"
        )
    counts = Counter(c for r in rows["ours"] for c in r["truth_categories"])
    most_common = counts.most_common(1)[0][0] if counts else "unknown"
    result = {
        "benchmark": "segmentation",
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpus": os.cpu_count(),
        },
        "depth_model": args.depth_model,
        "targets": TARGETS,
        "summary": {name: summary(r, most_common) for name, r in rows.items()},
        "views": rows,
    }
    args.out.write_text(json.dumps(result, indent=2))
    print(json.dumps(result["summary"], indent=2))


if __name__ == "__main__":
    main()
