"""Pregrasp cut-out and re-registration: time per call and centre error, against Open3D's ICP.

The twin's wrist camera looks at a sugar box (a soup can touching it) from the box's pregrasp. For
seeded predictions off by up to 2 cm and 0.2 rad, the target is cut out around the prediction
(:func:`cut_out_target`) and re-registered (:func:`reregister`). Baseline, on the same cut-outs and
taking turns with ours: Open3D's point-to-plane ICP (6-DoF, observed → the model sampled at 4 mm,
3 cm then 6 mm), the usual local refinement. Times are CPU seconds of this process (the machine is
shared; wall times drift with its load).

    python benchmarks/bench_reregistration.py --out /tmp/rereg.json [--n 30]

Writes the median and max CPU milliseconds of each, the ratio ``baseline / ours``, and the median
and worst centre errors.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np
import open3d as o3d

from beltgrasp.geometry.se3 import invert, make_transform, rot_x, rot_z
from beltgrasp.matching.features import sample_surface
from beltgrasp.matching.reregistration import reregister
from beltgrasp.objects import open_database
from beltgrasp.objects.model import PlacedObject
from beltgrasp.perception.pregrasp_view import cut_out_target, predicted_box
from beltgrasp.world.sim import SimWorld


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--n", type=int, default=30, help="perturbed predictions")
    args = parser.parse_args()

    db = open_database("builtin")
    box, can = db.get("004_sugar_box"), db.get("005_tomato_soup_can")
    yaw = 0.3
    R = rot_z(yaw)
    gap = 0.5 * (box.extents_m[1] + can.extents_m[1]) + 0.0015
    objects = [
        PlacedObject(box, make_transform(R, [-0.40, 0.45, 0.001]), "box"),
        PlacedObject(can, make_transform(R, np.array([-0.40, 0.45, 0.001]) + gap * R[:, 1]), "can"),
    ]
    with SimWorld(objects=objects) as world:
        world.settle(0.3)
        T_true = world.object_pose(0)
        T_grasp = make_transform(R @ rot_x(math.pi), [T_true[0, 3], T_true[1, 3], box.extents_m[2] - 0.03])
        T_grasp[2, 3] += 0.08  # the pregrasp: 8 cm back along the (downward) approach
        q = world.kinematics.ik_nearest(T_grasp, world.arm.joint_positions())
        assert q is not None
        world.arm.move_to(q)
        spec = world.gripper.spec
        world.gripper.open(spec.clamp_width(float(box.extents_m[1]) + 0.02))
        frame, T_tcp, width = world.camera.capture(), world.tcp_pose(), world.gripper.width_m()

    points, normals = sample_surface(box.mesh, 3000, np.random.default_rng(0))
    model_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    model_pcd.normals = o3d.utility.Vector3dVector(normals)
    model_pcd = model_pcd.voxel_down_sample(0.004)
    reg = o3d.pipelines.registration

    def baseline(points_world: np.ndarray, T_pred: np.ndarray) -> np.ndarray:
        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_world))
        T = invert(T_pred)
        for distance, iterations in ((0.03, 15), (0.006, 10)):
            T = reg.registration_icp(
                src,
                model_pcd,
                distance,
                T,
                reg.TransformationEstimationPointToPlane(),
                reg.ICPConvergenceCriteria(max_iteration=iterations),
            ).transformation
        return invert(np.asarray(T))

    centre = box.mesh.bounds.mean(axis=0)

    true_centre = T_true[:3, :3] @ centre + T_true[:3, 3]

    def error(T: np.ndarray) -> float:
        return float(np.linalg.norm((T[:3, :3] @ centre + T[:3, 3] - true_centre)[:2]))

    rng = np.random.default_rng(0)
    t_cut, t_ours, t_base, e_ours, e_base, rejected = [], [], [], [], [], 0
    for k in range(args.n):
        dx, dy = rng.uniform(-0.02, 0.02, 2)
        T_pred = make_transform(rot_z(rng.uniform(-0.2, 0.2)) @ T_true[:3, :3], T_true[:3, 3] + [dx, dy, 0.0])
        c0 = time.process_time()
        view = cut_out_target(frame, T_tcp, spec, width, predicted_box(T_pred, box.mesh.bounds), 0.0)
        t_cut.append(time.process_time() - c0)
        for turn in (k % 2, 1 - k % 2):  # take turns first
            c0 = time.process_time()
            if turn == 0:
                r = reregister(box, 1.0, T_pred, view)
                t_ours.append(time.process_time() - c0)
                e_ours.append(error(r.T_world_model))
                rejected += not r.ok
            else:
                T = baseline(view.target_points_world, T_pred)
                t_base.append(time.process_time() - c0)
                e_base.append(error(T))

    def ms(t: list[float]) -> dict[str, float]:
        return {"median": 1000 * float(np.median(t)), "max": 1000 * float(np.max(t))}

    def mm(e: list[float]) -> dict[str, float]:
        return {"median": 1000 * float(np.median(e)), "worst": 1000 * float(np.max(e))}

    out = {
        "n": args.n,
        "cut_out_cpu_ms": ms(t_cut),
        "reregister_cpu_ms": ms(t_ours),
        "baseline_o3d_icp_cpu_ms": ms(t_base),
        "ratio_baseline_over_ours": float(np.median(t_base) / np.median(t_ours)),
        "reregister_centre_error_mm": mm(e_ours),
        "baseline_centre_error_mm": mm(e_base),
        "reregister_rejected": rejected,
        "machine": platform.platform(),
    }
    args.out.write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
