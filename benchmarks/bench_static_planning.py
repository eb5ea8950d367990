"""Latency of static planning: one feasibility check per grasp against IK alone, and a P3 clutter.

The clutter is hand-built from five built-in database models standing in a dense row at the belt's
start (no simulator): each object's "observed" cloud is its mesh surface sampled and kept where it
faces the global camera, and its grasps are the model's antipodal grasps transferred to it. Timed:

- ``check``: transfer (object → world) + all checks of :func:`check_grasps` (areas, fingers, closing
  region, belt, neighbours, IK with the arm's belt check) over one object's grasps, per grasp;
- ``ik_only`` (the baseline): ``UR5eKinematics.ik_all`` on the same poses, per grasp;
- ``geometry_only``: the checks with IK skipped, per grasp (the vectorised part);
- ``check_worst_case``: transfer + every test + IK (all branches, the arm's belt check) on every
  grasp, as if all passed the cheap tests (``check`` stops testing a grasp at its first failure);
- ``plan_static``: the whole static plan of the clutter (five rounds, sequence).

Medians over repeats, taking turns so load changes hit all alike. The result that carries across
machines is the ratio ``check / ik_only``.

Usage:
    python benchmarks/bench_static_planning.py --out /tmp/static.json
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import trimesh

from beltgrasp.cell import Cell
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.grasping.antipodal import plan_antipodal_grasps
from beltgrasp.grasping.feasibility import (
    check_prepared,
    geometric_reasons,
    hand_boxes,
    lift_off_belt,
    scene_for,
)
from beltgrasp.grasping.reachability import solve_ik
from beltgrasp.grasping.static_planner import clutter_offset, plan_static
from beltgrasp.grasping.static_types import PlanningObject, StaticPlannerConfig
from beltgrasp.grasping.transfer import transfer_grasps
from beltgrasp.objects import open_database
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics

MODELS = ("005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle", "010_potted_meat_can", "025_mug")
CAMERA = np.array([-0.55, 0.22, 0.62])  # the global observation's camera centre
CELL = Cell()


def build_clutter(rng: np.random.Generator) -> tuple[list[PlanningObject], list[tuple]]:
    """Five objects in a dense row at x ≈ -1.25 and what is needed to re-transfer their grasps."""
    db = open_database("builtin")
    objects, sources = [], []
    x = -1.45
    for i, mid in enumerate(m for m in MODELS if m in db):
        model = db.get(mid)
        yaw = float(rng.uniform(-np.pi, np.pi))
        half = float(np.max(model.extents_m[:2])) / 2.0
        x += half
        T = make_transform(rot_z(yaw), [x, 0.5 + (0.04 if i % 2 else -0.04), 0.0])
        x += half + 0.01
        pts, face = trimesh.sample.sample_surface(model.mesh, 4000, seed=i)
        pts = pts @ T[:3, :3].T + T[:3, 3]
        normals = model.mesh.face_normals[face] @ T[:3, :3].T
        seen = np.sum(normals * (CAMERA - pts), axis=1) > 0.0
        g_obj = plan_antipodal_grasps(model).grasps
        objects.append(PlanningObject(mid, pts[seen], transfer_grasps(g_obj, T), 0.9, 0.9))
        sources.append((g_obj, T))
    return objects, sources


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="timing repeats (default 9)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the clutter's yaws")
    parser.add_argument("--out", type=str, default=None, help="JSON output file (default: stdout)")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    objects, sources = build_clutter(rng)
    kin = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
    cfg = StaticPlannerConfig()
    q_ref = np.asarray(cfg.q_ref_rad)
    offset = clutter_offset(objects, CELL.p0_x_m)
    at_p0 = [o.translated(offset) for o in objects]
    at_p0 = [
        replace(o, grasps_world=lift_off_belt(o.grasps_world, ROBOTIQ_2F140, CELL.belt, cfg)) for o in at_p0
    ]
    hand = hand_boxes(ROBOTIQ_2F140)
    T_offset = make_transform(None, offset)
    scenes = [scene_for(o, [p for p in at_p0 if p is not o], cfg, CELL.belt) for o in at_p0]
    geo_cfg = replace(cfg)

    per = {"check": [], "ik_only": [], "geometry_only": [], "check_worst_case": []}
    n_feasible = []
    for _ in range(args.repeats):
        for k, o in enumerate(at_p0):
            g_obj, T = sources[k]
            n = len(g_obj)
            t0 = time.perf_counter()
            g = transfer_grasps(g_obj, T_offset @ T)
            chk = check_prepared(g, scenes[k], hand, ROBOTIQ_2F140, kin, q_ref, cfg)
            per["check"].append((time.perf_counter() - t0) / n)
            n_feasible.append(int(chk.feasible.sum()))
            poses = o.grasps_world.T_frame_grasp
            t0 = time.perf_counter()
            for i in range(n):
                kin.ik_all(poses[i])
            per["ik_only"].append((time.perf_counter() - t0) / n)
            t0 = time.perf_counter()
            geometric_reasons(o.grasps_world, scenes[k], hand, ROBOTIQ_2F140, geo_cfg)
            per["geometry_only"].append((time.perf_counter() - t0) / n)
            # Worst case: every grasp through every test and the IK (as if all passed geometry).
            t0 = time.perf_counter()
            g = transfer_grasps(g_obj, T_offset @ T)
            geometric_reasons(g, scenes[k], hand, ROBOTIQ_2F140, geo_cfg)
            solve_ik(g.T_frame_grasp, kin, q_ref, cfg, belt=CELL.belt)
            per["check_worst_case"].append((time.perf_counter() - t0) / n)
    plan_s = []
    plan = None
    for _ in range(max(3, args.repeats // 3)):
        t0 = time.perf_counter()
        plan = plan_static(objects, kin, ROBOTIQ_2F140, cfg, cell=CELL)
        plan_s.append(time.perf_counter() - t0)
    assert plan is not None
    med = {k: float(np.median(v)) * 1e3 for k, v in per.items()}
    result = {
        "benchmark": "static_planning",
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "objects": [o.name for o in objects],
        "grasps_per_object": [len(s[0]) for s in sources],
        "points_per_object": [len(o.points_world) for o in objects],
        "median_ms_per_grasp": {k: round(v, 5) for k, v in med.items()},
        "target_ms_per_grasp": 0.3,
        "meets_target": med["check"] <= 0.3,
        "worst_case_meets_target": med["check_worst_case"] <= 0.3,
        "ratio_check_over_ik_only": round(med["check"] / med["ik_only"], 3),
        "feasible_per_object_in_check": n_feasible[: len(objects)],
        "plan_static_s": {"median": round(float(np.median(plan_s)), 4), "all": [round(t, 4) for t in plan_s]},
        "plan_sequence": [
            {"object": e.name, "P": round(e.P, 3), "G_p": e.G_p, "G_u": e.G_u, "kept": len(e.grasps)}
            for e in plan.sequence
        ],
    }
    text = json.dumps(result, indent=2)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
