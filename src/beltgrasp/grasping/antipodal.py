"""Antipodal grasp pre-planning on a database model's full mesh (the paper's offline step).

Contact pairs are sampled on the mesh's facets (:mod:`beltgrasp.grasping.facets`); the gripper is
rotated about each contact axis (both finger orders) and the poses whose collision boxes intersect
the mesh are dropped (:mod:`beltgrasp.grasping.gripper_mesh`). What is left is scored,
deduplicated and returned best first as a :class:`~beltgrasp.grasping.grasps.GraspSet` in the
object frame. Settings and report: :mod:`beltgrasp.grasping.antipodal_types`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from beltgrasp.errors import InputDataError
from beltgrasp.grasping.antipodal_types import REJECTION_REASONS, AntipodalConfig, PlanReport, PlanResult
from beltgrasp.grasping.facets import ContactPairs, sample_contact_pairs, segment_facets
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.gripper_mesh import GripperMeshChecker
from beltgrasp.grasping.ray_casting import MeshRayCaster
from beltgrasp.objects.model import ObjectModel
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


def _unit(v: FloatArray) -> FloatArray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)


def _perpendicular_basis(y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors (n, 3) spanning the plane normal to each unit y (n, 3).

    The first is the object's -z projected onto that plane (so the zero rotation approaches from
    above for an upright object), or -x when y is nearly vertical.
    """
    ref = np.where(np.abs(y[:, 2:3]) < 0.95, np.array([0.0, 0.0, -1.0]), np.array([-1.0, 0.0, 0.0]))
    a = _unit(ref - np.sum(ref * y, axis=1, keepdims=True) * y)
    b = np.cross(y, a)
    return a, b


def _pair_quality(
    pairs: ContactPairs, com: FloatArray, gripper: GripperSpec, cfg: AntipodalConfig
) -> FloatArray:
    """The part of the quality (n,) that depends on the contact pair only (not on the approach)."""
    jaw = pairs.n0
    cos1 = np.sum(pairs.n1 * -jaw, axis=1)
    ang = np.arccos(np.clip(cos1, -1.0, 1.0))
    q_align = np.clip(1.0 - ang / cfg.friction_cone_rad, 0.0, 1.0)
    rel = com - pairs.p1
    d_axis = np.linalg.norm(rel - np.sum(rel * jaw, axis=1, keepdims=True) * jaw, axis=1)
    q_com = np.exp(-d_axis / cfg.com_scale_m)
    q_facet = np.clip(pairs.area / (gripper.finger_width_m * gripper.pad_length_m), 0.0, 1.0)
    return cfg.weight_alignment * q_align + cfg.weight_com * q_com + cfg.weight_facet * q_facet


def _depth_quality(offset_m: float, gripper: GripperSpec, cfg: AntipodalConfig) -> float:
    """The part of the quality for a depth offset: deeper grasps cover more of the pads' length."""
    span = gripper.pad_length_m / 2.0 - cfg.pad_edge_margin_m
    return cfg.weight_depth * float(np.clip(0.5 + 0.5 * offset_m / span, 0.0, 1.0)) if span > 0 else 0.0


def plan_antipodal_grasps(
    model: ObjectModel | trimesh.Trimesh,
    gripper: GripperSpec = ROBOTIQ_2F140,
    config: AntipodalConfig | None = None,
    rng: np.random.Generator | None = None,
) -> PlanResult:
    """Plan antipodal grasps on a model's mesh.

    Contact pairs are collision-checked best first (their quality does not depend on the approach
    beyond the depth term), and checking stops once enough grasps beat every pair left; when fewer
    than ``min_grasps`` survive, more contacts are sampled, up to ``max_sampling_rounds`` times.

    Args:
        model: the database model (or a bare watertight mesh) in its canonical frame.
        gripper: the hand whose stroke and collision boxes bound the grasps.
        config: planner settings.
        rng: sampling generator; default ``numpy.random.default_rng(config.seed)``.

    Returns:
        The grasps in the object frame (TCP poses, widths, contacts with finger 0 first, outward facet
        normals, quality in [0, 1]), best first, and a report with the count per rejection reason.

    Raises:
        InputDataError: the mesh is empty.
    """
    cfg = config or AntipodalConfig()
    rng = rng if rng is not None else np.random.default_rng(cfg.seed)
    if isinstance(model, ObjectModel):
        mesh, model_id = model.mesh, model.model_id
    else:
        mesh, model_id = model, "mesh"
    if len(mesh.faces) == 0:
        raise InputDataError(f"model '{model_id}' has an empty mesh; nothing to grasp")
    t_start = time.perf_counter()
    times = dict.fromkeys(("segmentation", "pairing", "collision", "scoring"), 0.0)
    rejected = dict.fromkeys(REJECTION_REASONS, 0)

    t = time.perf_counter()
    facets = segment_facets(mesh, cfg.facet_angle_deg)
    boundary_tree = cKDTree(facets.boundary_points) if len(facets.boundary_points) else None
    centroid_tree = cKDTree(np.asarray(mesh.triangles_center))
    rays = MeshRayCaster(mesh)
    checker = GripperMeshChecker(mesh, gripper, rays) if cfg.check_collisions else None
    com = np.asarray(mesh.center_mass if mesh.is_volume else mesh.centroid, dtype=float)
    times["segmentation"] = time.perf_counter() - t

    w_sum = cfg.weight_alignment + cfg.weight_com + cfg.weight_facet + cfg.weight_depth
    w_sum = w_sum if w_sum > 0 else 1.0
    n_rot = max(1, round(360.0 / cfg.rotation_step_deg))
    angles = np.arange(n_rot) * math.radians(cfg.rotation_step_deg)
    span = gripper.pad_length_m / 2.0 - cfg.pad_edge_margin_m
    offsets = [d for d in cfg.depth_offsets_m if abs(d) <= span] or [0.0]
    q_offsets = np.array([_depth_quality(d, gripper, cfg) for d in offsets])

    found: list[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = []
    n_pairs = n_checked = n_samples = 0
    grasps = GraspSet.empty()
    for _round in range(cfg.max_sampling_rounds):
        t = time.perf_counter()
        pairs = sample_contact_pairs(
            mesh, facets, boundary_tree, centroid_tree, rays, gripper, cfg, rng, rejected
        )
        n_samples += cfg.n_contact_samples
        n_pairs += len(pairs)
        q_pair = _pair_quality(pairs, com, gripper, cfg)
        order = np.argsort(-q_pair, kind="stable")
        times["pairing"] += time.perf_counter() - t

        t = time.perf_counter()
        qualities_found: list[float] = [q for f in found for q in f[5].tolist()]
        chunk = 8
        for c0 in range(0, len(order), chunk):
            idx = order[c0 : c0 + chunk]
            bound = (float(q_pair[idx[0]]) + float(q_offsets.max())) / w_sum
            # Free poses wanted (each gives two grasps); more each round when duplicates ate them.
            enough = cfg.max_grasps * 2**_round
            if len(qualities_found) >= enough and np.sort(qualities_found)[-enough] >= bound:
                break
            y = pairs.n0[idx]
            a, b = _perpendicular_basis(y)
            T = np.tile(np.eye(4), (len(idx), len(offsets), n_rot, 1, 1))
            z = np.cos(angles)[None, :, None] * a[:, None, :] + np.sin(angles)[None, :, None] * b[:, None, :]
            T[..., :3, 2] = z[:, None]
            T[..., :3, 1] = y[:, None, None, :]
            T[..., :3, 0] = np.cross(y[:, None, None, :], z[:, None])
            mid = 0.5 * (pairs.p0[idx] + pairs.p1[idx])
            T[..., :3, 3] = mid[:, None, None, :] + np.asarray(offsets)[None, :, None, None] * z[:, None]
            T = T.reshape(-1, 4, 4)
            pair_e = np.repeat(idx, len(offsets) * n_rot)
            q_e = (q_pair[pair_e] + np.tile(np.repeat(q_offsets, n_rot), len(idx))) / w_sum
            open_w = np.minimum(pairs.width[pair_e] + cfg.open_clearance_m, gripper.stroke_m)
            if checker is not None:
                group = np.repeat(np.arange(len(idx) * len(offsets)), n_rot)  # one (pair, offset) each
                free = checker.free_poses(T, open_w, group_ids=group)
                n_checked += len(T)
                rejected["gripper_collision"] += int(np.count_nonzero(~free))
                T, pair_e, q_e = T[free], pair_e[free], q_e[free]
            found.append((T, pairs.p0[pair_e], pairs.n0[pair_e], pairs.p1[pair_e], pairs.n1[pair_e], q_e))
            qualities_found.extend(q_e.tolist())
        times["collision"] += time.perf_counter() - t

        t = time.perf_counter()
        grasps, n_dup, n_over = _finish(found, cfg, float(np.min(mesh.extents)))
        times["scoring"] += time.perf_counter() - t
        if len(grasps) >= cfg.min_grasps:
            break
    rejected["duplicate"] = n_dup
    rejected["over_max_grasps"] = n_over

    shortfall = None
    if len(grasps) < cfg.min_grasps:
        shortfall = _explain_shortfall(len(grasps), cfg, gripper, rejected, mesh)
        log.info("model '%s': %s", model_id, shortfall)
    report = PlanReport(
        model_id=model_id,
        n_faces=len(mesh.faces),
        n_facets=len(facets),
        n_samples=n_samples,
        n_pairs=n_pairs,
        n_poses_checked=n_checked,
        n_grasps=len(grasps),
        rejected=rejected,
        time_s=time.perf_counter() - t_start,
        stage_times_s=times,
        shortfall=shortfall,
    )
    log.debug("planned %d grasps for '%s' in %.2f s", len(grasps), model_id, report.time_s)
    return PlanResult(grasps, report)


def _finish(
    found: Sequence[tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]],
    cfg: AntipodalConfig,
    min_extent_m: float,
) -> tuple[GraspSet, int, int]:
    """Grasps from the collision-free poses, with both finger orders, sorted, deduplicated, capped.

    The duplicate distance shrinks to a tenth of the object's smallest extent on small objects.

    Returns:
        The grasps, the number of duplicates dropped and the number dropped by ``max_grasps``.
    """
    if not found or sum(len(f[0]) for f in found) == 0:
        return GraspSet.empty(), 0, 0
    T_a, p0, n0, p1, n1, q = (np.concatenate([f[k] for f in found]) for k in range(6))
    # The other finger order is the same pose turned 180° about the approach: the same boxes.
    T_b = T_a.copy()
    T_b[:, :3, 0] *= -1.0
    T_b[:, :3, 1] *= -1.0
    grasps = GraspSet(
        T_frame_grasp=np.concatenate([T_a, T_b]),
        width_m=np.tile(np.linalg.norm(p0 - p1, axis=1), 2),
        contacts=np.concatenate([np.stack([p0, p1], axis=1), np.stack([p1, p0], axis=1)]),
        normals=np.concatenate([np.stack([n0, n1], axis=1), np.stack([n1, n0], axis=1)]),
        quality=np.tile(q, 2),
        frame="object",
    ).sorted_by_quality()
    keep = _deduplicate(
        grasps, min(cfg.dedup_distance_m, 0.1 * min_extent_m), math.radians(cfg.dedup_angle_deg)
    )
    n_dup = len(grasps) - len(keep)
    n_over = max(0, len(keep) - cfg.max_grasps)
    return grasps.subset(keep[: cfg.max_grasps]), n_dup, n_over


def _deduplicate(grasps: GraspSet, distance_m: float, angle_rad: float) -> NDArray[np.int64]:
    """Indices of the grasps kept by a greedy pass in the given order (best first)."""
    n = len(grasps)
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    pos = grasps.centers
    R = grasps.T_frame_grasp[:, :3, :3]
    cos_limit = 1.0 + 2.0 * math.cos(angle_rad)  # trace(R_a^T R_b) above this: closer than angle_rad
    kept: list[int] = []
    kept_pos = np.zeros((n, 3))
    kept_R = np.zeros((n, 3, 3))
    for i in range(n):
        k = len(kept)
        if k:
            close = np.linalg.norm(kept_pos[:k] - pos[i], axis=1) < distance_m
            if np.any(close):
                tr = np.einsum("kij,ij->k", kept_R[:k][close], R[i])
                if np.any(tr > cos_limit):
                    continue
        kept_pos[k] = pos[i]
        kept_R[k] = R[i]
        kept.append(i)
    return np.asarray(kept, dtype=np.int64)


def _explain_shortfall(
    n: int, cfg: AntipodalConfig, gripper: GripperSpec, rejected: dict[str, int], mesh: trimesh.Trimesh
) -> str:
    # The pair and pose tests say more about the object than the sampling margin does.
    later = ("too_wide", "too_narrow", "outside_friction_cone", "gripper_collision")
    main = max(later, key=lambda k: rejected[k])
    if rejected[main] == 0:
        main = "sample_near_facet_boundary"
    why = {
        "too_wide": f"most contact pairs are wider than the {gripper.stroke_m * 1000:.0f} mm stroke allows",
        "too_narrow": f"most contact pairs are narrower than {cfg.min_width_m * 1000:.0f} mm (too thin)",
        "outside_friction_cone": "few opposed surfaces lie within the friction cone",
        "gripper_collision": "the gripper collides with the object at most contact pairs",
        "sample_near_facet_boundary": "the surface has few facets larger than the boundary margin",
    }[main]
    ext = ", ".join(f"{e * 1000:.0f}" for e in np.asarray(mesh.extents))
    return f"only {n} grasps (< {cfg.min_grasps}): {why} (extents {ext} mm; rejected: {_nonzero(rejected)})"


def _nonzero(counts: dict[str, int]) -> str:
    return ", ".join(f"{k}={v}" for k, v in counts.items() if v) or "none"


def plan_many(
    models: Sequence[ObjectModel], gripper: GripperSpec = ROBOTIQ_2F140, config: AntipodalConfig | None = None
) -> list[PlanResult]:
    """Plan each model in turn (each with the config's seed, so results do not depend on the order)."""
    return [plan_antipodal_grasps(m, gripper, config) for m in models]
