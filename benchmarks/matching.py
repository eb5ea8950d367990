"""Leave-one-out matching over the YCB scans: offline pre-screen vs none (the whole database).

Each scan in turn is the novel object: it is placed alone on the belt's start, seen by the simulated
wrist camera from the global (diagonal) observation pose, segmented, and matched against the other
scans with the ``offline`` pre-screener and with ``none``. Per object and method: time of matching
(cloud, features, pre-screen, registration; database features and extents are precomputed, as in
use), the reference chosen, and the quality of what the match is for: of the reference's top 10
planned grasps transferred by ``T_world_model`` (at the match's scale), the share still valid on the
novel object's true mesh at its true pose (the jaw opening fits the stroke, both contacts within 5 mm
of its surface, its surface normals there within the friction cone of the jaw axis, no gripper
collision box penetrating it at the pre-grasp opening).

    python benchmarks/matching.py --ycb-root ../shared/ycb --out matching.json [--limit N] [--no-rescale]

Writes ``speedup_offline_vs_none`` (mean time with none / mean time with offline),
``transfer_valid_offline`` and ``transfer_valid_none`` (means over objects) and per-object records.
"""

from __future__ import annotations

import argparse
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
from beltgrasp.matching.prescreen_interface import NoPreScreener
from beltgrasp.matching.prescreen_offline import OfflinePreScreener, model_view_extents
from beltgrasp.objects.model import ObjectModel
from beltgrasp.objects.novel import leave_one_out
from beltgrasp.objects.ycb import YcbDatabase
from beltgrasp.perception.clouds import CloudConfig
from beltgrasp.perception.segmentation import ObjectTruth, SimSegmenter
from beltgrasp.robot.gripper import ROBOTIQ_2F140

log = logging.getLogger("bench.matching")

TOP_GRASPS = 10
CONTACT_TOL_M = 0.005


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
    dets = SimSegmenter(lambda: [ObjectTruth(model.category, model.mesh, T_true)]).segment(frame)
    return frame, dets, T_true


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--ycb-root", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--limit", type=int, default=None, help="only the first N objects (spread over the set)")
    p.add_argument("--k", type=int, default=MatchConfig().k, help="offline candidates per object")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-rescale", action="store_true", help="register every model at its own size only")
    args = p.parse_args(argv)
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
        for name, pre in (("offline", OfflinePreScreener(rest, belt_z_m=0.0)), ("none", NoPreScreener(rest))):
            t = time.perf_counter()
            (r,) = match_objects(frame, dets[:1], rest, pre, config, belt_z_m=0.0)
            seconds = time.perf_counter() - t
            valid = 0.0
            if r.reference is not None and r.T_world_model is not None:
                grasps = grasps_of(rest.get(r.reference)).sorted_by_quality()
                top = grasps.subset(np.arange(min(TOP_GRASPS, len(grasps))))
                valid = valid_share(transfer_grasps(top, r.T_world_model, r.scale), novel, T_true)
            rec[name] = {
                "seconds": round(seconds, 4),
                "steps": {k: round(v, 4) for k, v in r.seconds.items()},
                "n_candidates": len(r.candidates),
                "reference": r.reference,
                "scale": round(r.scale, 4),
                "S_f": round(r.fitness, 4),
                "score": round(r.score, 4),
                "near_tie": r.near_tie,
                "transfer_valid": round(valid, 4),
                "error": r.error,
            }
            log.info(
                "%-26s %-7s %6.2f s  -> %-26s x%.2f score %.3f S_f %.3f valid %.2f",
                model_id,
                name,
                seconds,
                r.reference,
                r.scale,
                r.score,
                r.fitness,
                valid,
            )
        records.append(rec)
        _write(args.out, records, args)
    _write(args.out, records, args)
    return 0


def _write(path: Path, records: list[dict[str, object]], args: argparse.Namespace) -> None:
    done = [r for r in records if "offline" in r and "none" in r]

    def mean(method: str, key: str) -> float:
        vals = [float(r[method][key]) for r in done]  # type: ignore[index]
        return float(np.mean(vals)) if vals else float("nan")

    t_off, t_none = mean("offline", "seconds"), mean("none", "seconds")
    same = [r["offline"]["reference"] == r["none"]["reference"] for r in done]  # type: ignore[index]
    out = {
        "n_objects": len(done),
        "k_offline": args.k,
        "rescale": not args.no_rescale,
        "seconds_per_object_offline": round(t_off, 4),
        "seconds_per_object_none": round(t_none, 4),
        "speedup_offline_vs_none": round(t_none / t_off, 3) if done else None,
        "transfer_valid_offline": round(mean("offline", "transfer_valid"), 4),
        "transfer_valid_none": round(mean("none", "transfer_valid"), 4),
        "same_reference_share": round(float(np.mean(same)), 4) if same else None,
        "objects": records,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    sys.exit(main())
