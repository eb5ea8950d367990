"""Planning time of antipodal grasp pre-planning per model, against baselines measured in the same run.

For each model of the built-in database and (when ``../shared/ycb`` exists) a few YCB scans, times:

- ``full``: :func:`beltgrasp.grasping.antipodal.plan_antipodal_grasps` with the default settings;
- ``no_collision``: the same without the gripper-mesh collision check (the baseline: what the exact
  box test costs on top of sampling, ray casting and scoring is ``full / no_collision``);
- ``segmentation``: the facet segmentation alone.

Each configuration runs ``--repeats`` times (best kept), the three taking turns so load changes on
a shared machine hit all alike. Target (issue 4): ``full`` ≤ 10 s per YCB scan on a 2-core machine.

Usage:
    python benchmarks/bench_grasp_planning.py --out /tmp/grasp_planning.json [--ycb N] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from beltgrasp.grasping.antipodal import plan_antipodal_grasps
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.facets import segment_facets
from beltgrasp.objects import open_database
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.ycb import find_ycb_root

YCB_DEFAULT = (
    "005_tomato_soup_can",
    "004_sugar_box",
    "006_mustard_bottle",
    "003_cracker_box",
    "035_power_drill",
    "025_mug",
    "011_banana",
    "048_hammer",
)


def bench_model(model: ObjectModel, repeats: int) -> dict[str, object]:
    """Best-of-``repeats`` times (s) of the full planner, the planner without collision checks and
    the segmentation, with the grasp counts."""
    cfg = AntipodalConfig()
    no_col = replace(cfg, check_collisions=False)
    best = {"full": np.inf, "no_collision": np.inf, "segmentation": np.inf}
    n_full = n_nocol = 0
    stages: dict[str, float] = {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = plan_antipodal_grasps(model, config=cfg)
        t = time.perf_counter() - t0
        if t < best["full"]:
            best["full"], n_full, stages = t, len(r.grasps), dict(r.report.stage_times_s)
        t0 = time.perf_counter()
        r2 = plan_antipodal_grasps(model, config=no_col)
        best["no_collision"] = min(best["no_collision"], time.perf_counter() - t0)
        n_nocol = len(r2.grasps)
        t0 = time.perf_counter()
        segment_facets(model.mesh, cfg.facet_angle_deg)
        best["segmentation"] = min(best["segmentation"], time.perf_counter() - t0)
    return {
        "model_id": model.model_id,
        "n_faces": len(model.mesh.faces),
        "n_grasps": n_full,
        "n_grasps_no_collision": n_nocol,
        "time_s": {k: float(v) for k, v in best.items()},
        "ratio_full_to_no_collision": float(best["full"] / best["no_collision"]),
        "ratio_full_to_segmentation": float(best["full"] / best["segmentation"]),
        "stage_times_s": stages,
    }


def summarise(rows: list[dict[str, object]]) -> dict[str, float]:
    """Median and max of the full time and the median ratios over a set of models."""
    if not rows:
        return {}
    full = np.array([r["time_s"]["full"] for r in rows])  # type: ignore[index]
    ratio = np.array([r["ratio_full_to_no_collision"] for r in rows], dtype=float)
    return {
        "models": len(rows),
        "full_median_s": float(np.median(full)),
        "full_max_s": float(np.max(full)),
        "ratio_full_to_no_collision_median": float(np.median(ratio)),
        "min_grasps": int(min(int(r["n_grasps"]) for r in rows)),  # type: ignore[call-overload]
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write JSON."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output JSON file")
    p.add_argument("--repeats", type=int, default=1, help="runs per configuration (best kept)")
    p.add_argument("--builtin", type=int, default=0, help="only the first N built-in models (0: all)")
    p.add_argument("--ycb", nargs="*", default=None, help="YCB ids (default: a fixed set of 8)")
    args = p.parse_args(argv)

    builtin = open_database("builtin")
    ids = builtin.ids()[: args.builtin] if args.builtin else builtin.ids()
    rows_builtin = []
    for i in ids:
        rows_builtin.append(bench_model(builtin.get(i), args.repeats))
        print(f"builtin {i:28s} {rows_builtin[-1]['time_s']}", file=sys.stderr)
    rows_ycb = []
    root = find_ycb_root()
    skipped = None
    if root is None:
        skipped = "../shared/ycb not found (set BELTGRASP_YCB_ROOT)"
    else:
        ycb = open_database(root)
        for i in args.ycb or YCB_DEFAULT:
            if i not in ycb:
                continue
            rows_ycb.append(bench_model(ycb.get(i), args.repeats))
            print(f"ycb     {i:28s} {rows_ycb[-1]['time_s']}", file=sys.stderr)
    out = {
        "benchmark": "grasp_planning",
        "machine": {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "cpu": platform.processor(),
        },
        "config": {k: str(v) for k, v in vars(AntipodalConfig()).items()},
        "baseline": "no_collision (same planner, gripper-mesh collision test off) and segmentation alone",
        "target": "full <= 10 s per YCB scan",
        "builtin": {"summary": summarise(rows_builtin), "models": rows_builtin},
        "ycb": {"summary": summarise(rows_ycb), "models": rows_ycb, "skipped": skipped},
    }
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps({"builtin": out["builtin"]["summary"], "ycb": out["ycb"]["summary"]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
