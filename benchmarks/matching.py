"""Leave-one-out matching over the YCB scans: offline pre-screen vs none, and the category check.

Each scan in turn is the novel object: it is placed alone on the belt's start, seen by the simulated
wrist camera from the global (diagonal) observation pose, segmented (the detection carries the scan's
category from the YCB table), and matched against the other scans by each method:

- ``offline``: the offline pre-screen as shipped, restricted to the object's or a related category;
- ``offline_penalty_only``: the ranking before issue 15 (every model, an unrelated category only
  penalised), the baseline of the category check;
- ``offline_unknown``: the offline pre-screen told the category is "unknown" (shape alone);
- ``none``: the whole database (the paper's ablation).

Per object and method: time of matching (cloud, features, pre-screen, registration; database features
and extents are precomputed, as in use), the pre-screen's first candidate and the reference chosen,
each with its category and whether that is the object's (same or related per the table), and the
quality of what the match is for: of the reference's top 10 planned grasps transferred by
``T_world_model`` (at the match's scale), the share still valid on the novel object's true mesh at its
true pose (the jaw opening fits the stroke, both contacts within 5 mm of its surface, its surface
normals there within the friction cone of the jaw axis, no gripper collision box penetrating it at the
pre-grasp opening).

    python benchmarks/matching.py --ycb-root ../shared/ycb --out matching.json \
        [--methods offline,offline_penalty_only,offline_unknown,none] [--limit N] [--no-rescale]

Writes ``category_check`` (per method, over the objects whose category the table knows: the share
whose chosen reference, and whose first pre-screen candidate, has the object's category, an object
left unmatched counting as a miss; the same share among the matched ones; the objects that missed;
``passed``: the offline share is at least 90%), ``speedup_offline_vs_none`` (mean time
with none / mean time with offline), ``transfer_valid_<method>`` (means over objects) and per-object
records.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
import open3d as o3d

from beltgrasp.geometry.se3 import invert, make_transform, rot_z
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.transfer import transfer_grasps
from beltgrasp.matching.features import model_features
from beltgrasp.matching.matcher import MatchConfig, match_objects
from beltgrasp.matching.prescreen_categories import IN_CATEGORY, UNKNOWN_CATEGORY, category_relation
from beltgrasp.matching.prescreen_interface import NoPreScreener, PreScreener
from beltgrasp.matching.prescreen_offline import OfflineConfig, OfflinePreScreener, model_view_extents
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.novel import leave_one_out
from beltgrasp.objects.ycb import YcbDatabase
from beltgrasp.perception.clouds import CloudConfig
from beltgrasp.perception.segmentation import ObjectTruth, SimSegmenter
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.world.sim_frame import instance_ids_of

log = logging.getLogger("bench.matching")

TOP_GRASPS = 10
CONTACT_TOL_M = 0.005
CATEGORY_SHARE_TARGET = 0.9
"""Issue 15: the offline pre-screen's reference has the object's category for at least 90% of them."""
METHODS = ("offline", "offline_penalty_only", "offline_unknown", "none")


def prescreener_of(method: str, database: ObjectDatabase) -> PreScreener:
    """The pre-screener a method name stands for (see the module docstring)."""
    if method == "none":
        return NoPreScreener(database)
    restrict = method != "offline_penalty_only"
    return OfflinePreScreener(database, OfflineConfig(restrict_to_category=restrict), belt_z_m=0.0)


def category_fields(category: str, model_id: str | None, database: ObjectDatabase, key: str) -> dict:
    """``<key>``, its category, its relation to the object's and whether that counts as in category."""
    if model_id is None:
        return {key: None, f"{key}_category": None, f"{key}_relation": None, f"{key}_in_category": False}
    relation = category_relation(category, database.category_of(model_id))
    return {
        key: model_id,
        f"{key}_category": database.category_of(model_id),
        f"{key}_relation": relation,
        f"{key}_in_category": relation in IN_CATEGORY,
    }


def grasps_of(model: ObjectModel) -> GraspSet:
    """The model's planned grasps (grasping.cache when present, else planned here and cached)."""
    from beltgrasp.grasping.cache import load_or_plan

    return load_or_plan(model, ROBOTIQ_2F140).grasps


def valid_share(grasps_world: GraspSet, novel: ObjectModel, T_world_true: np.ndarray) -> float:
    """Share of grasps valid on the novel object's true mesh (see the module docstring)."""
    from beltgrasp.grasping.antipodal_types import AntipodalConfig
    from beltgrasp.grasping.gripper_mesh import GripperMeshChecker
    from beltgrasp.grasping.ray_casting import MeshRayCaster

    n = len(grasps_world)
    if n == 0:
        return 0.0
    cfg = AntipodalConfig()
    cone = cfg.friction_cone_rad
    T_true_world = invert(T_world_true)
    g = grasps_world.transformed(T_true_world, "object")  # into the true object's frame
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor.from_numpy(np.asarray(novel.mesh.vertices, dtype=np.float32)),
        o3d.core.Tensor.from_numpy(np.asarray(novel.mesh.faces, dtype=np.uint32)),
    )
    q = scene.compute_closest_points(o3d.core.Tensor.from_numpy(g.contacts.reshape(-1, 3).astype(np.float32)))
    closest = q["points"].numpy().reshape(n, 2, 3)
    normals = q["primitive_normals"].numpy().reshape(n, 2, 3)
    dist = np.linalg.norm(closest - g.contacts, axis=2)
    on_surface = np.all(dist < CONTACT_TOL_M, axis=1)
    jaw = g.jaw_axes
    cos0 = np.einsum("ij,ij->i", normals[:, 0], jaw)  # finger 0 on +y: outward normal along +y
    cos1 = np.einsum("ij,ij->i", normals[:, 1], -jaw)
    in_cone = (cos0 >= math.cos(cone)) & (cos1 >= math.cos(cone))
    in_cone &= g.width_m + cfg.min_open_clearance_m <= ROBOTIQ_2F140.stroke_m  # a scaled grasp may not fit
    checker = GripperMeshChecker(novel.mesh, ROBOTIQ_2F140, MeshRayCaster(novel.mesh))
    free = np.zeros(n, dtype=bool)
    for i in range(n):
        if on_surface[i] and in_cone[i]:
            width = min(float(g.width_m[i]) + cfg.open_clearance_m, ROBOTIQ_2F140.stroke_m)
            free[i] = bool(checker.free_poses(g.T_frame_grasp[i : i + 1], width)[0])
    return float(np.mean(on_surface & in_cone & free))


def observe(model: ObjectModel, rng: np.random.Generator):
    """One global-view frame of the model alone on the belt start, its detection and true pose."""
    from beltgrasp.objects.model import PlacedObject
    from beltgrasp.pipeline import PipelineConfig, move_camera_to
    from beltgrasp.robot.camera_poses import diagonal_view
    from beltgrasp.world.config import WorkcellConfig
    from beltgrasp.world.sim import SimWorld

    yaw = float(rng.uniform(-math.pi, math.pi))
    T_place = make_transform(rot_z(yaw), [-1.22, 0.50, 0.003])
    poses = PipelineConfig()
    with SimWorld(WorkcellConfig(), [PlacedObject(model, T_place, "novel")]) as world:
        world.settle(0.5)
        move_camera_to(world, diagonal_view(poses.global_eye_m, poses.global_target_m), "motion")
        frame = world.camera.capture()
        T_true = world.object_pose(0)
    dets = SimSegmenter(lambda: [ObjectTruth(model.category, model.mesh, T_true)], instance_ids_of).segment(
        frame
    )
    return frame, dets, T_true


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ycb-root", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--limit", type=int, default=None, help="only the first N objects (spread over the set)")
    p.add_argument("--k", type=int, default=MatchConfig().k, help="offline candidates per object")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-rescale", action="store_true", help="register every model at its own size only")
    p.add_argument(
        "--methods",
        default=",".join(METHODS),
        help=f"comma-separated methods to run, of {', '.join(METHODS)} (default all)",
    )
    args = p.parse_args(argv)
    args.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = sorted(set(args.methods) - set(METHODS))
    if unknown or not args.methods:
        p.error(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if not args.ycb_root.is_dir():
        log.error("no YCB folder at %s", args.ycb_root)
        return 2
    full = YcbDatabase(args.ycb_root)
    ids = list(full.ids())
    if args.limit is not None and args.limit < len(ids):
        ids = [ids[i] for i in np.linspace(0, len(ids) - 1, args.limit).round().astype(int)]
    config = MatchConfig(k=args.k, cloud=CloudConfig(), rescale=not args.no_rescale)
    t0 = time.perf_counter()
    models = [m for m in full]  # loads every scan; broken ones are skipped with a warning
    for m in models:  # offline precomputation (as in use): registration features and view extents
        model_features(m, config.registration)
        model_view_extents(m)
    log.info("precomputed features of %d models in %.1f s", len(models), time.perf_counter() - t0)
    rng = np.random.default_rng(args.seed)
    records = []
    for model_id in ids:
        novel, rest = leave_one_out(full, model_id)
        frame, dets, T_true = observe(novel, rng)
        rec: dict[str, object] = {"object": model_id, "category": novel.category, "symmetry": novel.symmetry}
        if not dets:
            rec["error"] = "not detected"
            records.append(rec)
            log.warning("%s not detected", model_id)
            continue
        for name in args.methods:
            pre = prescreener_of(name, rest)
            used = [dataclasses.replace(d, category=UNKNOWN_CATEGORY) for d in dets[:1]]
            t = time.perf_counter()
            (r,) = match_objects(
                frame, used if name == "offline_unknown" else dets[:1], rest, pre, config, belt_z_m=0.0
            )
            seconds = time.perf_counter() - t
            valid = 0.0
            if r.reference is not None and r.T_world_model is not None:
                grasps = grasps_of(rest.get(r.reference)).sorted_by_quality()
                top = grasps.subset(np.arange(min(TOP_GRASPS, len(grasps))))
                valid = valid_share(transfer_grasps(top, r.T_world_model, r.scale), novel, T_true)
            first = r.candidates[0] if r.candidates else None
            rec[name] = {
                "seconds": round(seconds, 4),
                "steps": {k: round(v, 4) for k, v in r.seconds.items()},
                "n_candidates": len(r.candidates),
                "candidates": list(r.candidates),
                **category_fields(novel.category, r.reference, rest, "reference"),
                **category_fields(novel.category, first, rest, "prescreen_top"),
                "category_fallback": r.category_fallback,
                "scale": round(r.scale, 4),
                "S_f": round(r.fitness, 4),
                "score": round(r.score, 4),
                "near_tie": r.near_tie,
                "transfer_valid": round(valid, 4),
                "error": r.error,
            }
            log.info(
                "%-26s %-20s %6.2f s  -> %-26s (%s, %s) x%.2f score %.3f S_f %.3f valid %.2f",
                model_id,
                name,
                seconds,
                r.reference,
                rec[name]["reference_category"],
                rec[name]["reference_relation"],
                r.scale,
                r.score,
                r.fitness,
                valid,
            )
        records.append(rec)
        _write(args.out, records, args)
    _write(args.out, records, args)
    return 0


def _category_check(records: list[dict], methods: list[str]) -> dict[str, object]:
    """Per method: the share of objects of a known category whose reference (and whose first
    pre-screen candidate) has that category, same or related per the table."""
    out: dict[str, object] = {"target_share": CATEGORY_SHARE_TARGET}
    for method in methods:
        done = [r for r in records if method in r and r["category"] != UNKNOWN_CATEGORY]
        if not done:
            continue
        hits = [bool(r[method]["reference_in_category"]) for r in done]
        top = [bool(r[method]["prescreen_top_in_category"]) for r in done]
        matched = [r for r in done if r[method]["reference"] is not None]
        out[method] = {
            "n_objects": len(done),
            "reference_in_category_share": round(float(np.mean(hits)), 4),
            "matched_share": round(len(matched) / len(done), 4),
            "reference_in_category_share_of_matched": round(
                float(np.mean([bool(r[method]["reference_in_category"]) for r in matched])), 4
            )
            if matched
            else None,
            "prescreen_top_in_category_share": round(float(np.mean(top)), 4),
            "fallbacks": sum(1 for r in done if r[method]["category_fallback"]),
            "missed": [
                {
                    "object": r["object"],
                    "category": r["category"],
                    "reference": r[method]["reference"],
                    "reference_category": r[method]["reference_category"],
                }
                for r in done
                if not r[method]["reference_in_category"]
            ],
        }
    offline = out.get("offline")
    if isinstance(offline, dict):
        out["passed"] = offline["reference_in_category_share"] >= CATEGORY_SHARE_TARGET
    return out


def _write(path: Path, records: list[dict[str, object]], args: argparse.Namespace) -> None:
    def mean(method: str, key: str) -> float | None:
        vals = [float(r[method][key]) for r in records if method in r]  # type: ignore[index]
        return round(float(np.mean(vals)), 4) if vals else None

    both = [r for r in records if "offline" in r and "none" in r]
    t_off, t_none = mean("offline", "seconds"), mean("none", "seconds")
    same = [r["offline"]["reference"] == r["none"]["reference"] for r in both]  # type: ignore[index]
    out: dict[str, object] = {
        "n_objects": sum(1 for r in records if any(m in r for m in args.methods)),
        "methods": args.methods,
        "k_offline": args.k,
        "rescale": not args.no_rescale,
        "category_check": _category_check(records, args.methods),  # type: ignore[arg-type]
    }
    for method in args.methods:
        out[f"seconds_per_object_{method}"] = mean(method, "seconds")
        out[f"transfer_valid_{method}"] = mean(method, "transfer_valid")
    out["speedup_offline_vs_none"] = round(t_none / t_off, 3) if t_off and t_none else None
    out["same_reference_share_offline_none"] = round(float(np.mean(same)), 4) if same else None
    out["objects"] = records
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    sys.exit(main())
