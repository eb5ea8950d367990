"""Registration of a database model to an object's observed cloud (similarity matching, step 2).

Pipeline per (object, candidate model):

1. The observed cloud's FPFH features are computed once per object (:func:`prepare_observation`);
   each model's features once per mesh (:func:`beltgrasp.matching.features.model_features`).
2. RANSAC on FPFH correspondences (capped at ``ransac_max_iterations``: DESIGN.md measured 10k as
   good as 100k and 4x faster), then point-to-plane ICP, coarse then fine. With the belt prior on,
   a few upright hypotheses (the model standing on the belt, yawed to align its footprint's main axis
   with the observed one) are refined by ICP too, and compete with the RANSAC result on the score.
3. Scoring (:mod:`beltgrasp.matching.scoring`): hypotheses and candidates are ranked by a two-sided
   ray-cast score; ``fitness`` is the paper's ``S_f``. Symmetric models get their unobservable
   rotation fixed by convention.
4. Scale. A similar model of another size (a tall can for a short one) may still be the right
   reference. :func:`register` takes a uniform ``scale`` of the model: the observation is shrunk
   by it about a point on the belt (cloud, camera and depth image together, so the ray-cast score
   stays exact), the model is registered to it at its own size, and the result is expressed as
   ``T_world_model`` applied to the model scaled by ``scale`` about its canonical origin. The
   matcher (:mod:`beltgrasp.matching.matcher`) decides which scales to try.

The value types (settings, the prepared observation, the result) are in
:mod:`beltgrasp.matching.registration_types`.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import invert, make_transform, rot_z
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.matching.features import ModelFeatures, compute_fpfh, main_axis_yaw, model_features
from beltgrasp.matching.registration_types import Observation, Registration, RegistrationConfig
from beltgrasp.matching.scoring import PoseScore, canonicalize_symmetry, score_pose
from beltgrasp.objects.model import ObjectModel
from beltgrasp.perception.clouds import ObjectCloud


def _downsample(pcd: o3d.geometry.PointCloud, voxel_m: float) -> o3d.geometry.PointCloud:
    """Voxel-downsampled copy with renormalised normals."""
    out = pcd.voxel_down_sample(voxel_m)
    normals = np.asarray(out.normals, dtype=float)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    out.normals = o3d.utility.Vector3dVector(normals)
    return out


def global_stage_config(config: RegistrationConfig) -> RegistrationConfig:
    """The settings of the global stage's model features (the coarse voxel, when set)."""
    if config.coarse_voxel_m is None or config.coarse_voxel_m == config.voxel_m:
        return config
    return replace(config, voxel_m=config.coarse_voxel_m, coarse_voxel_m=None)


def prepare_observation(
    cloud: ObjectCloud, frame: RGBDFrame, config: RegistrationConfig | None = None, *, belt_z_m: float
) -> Observation:
    """Features of one object's cloud (computed once, shared by all its candidates).

    ``belt_z_m`` is the height of the belt surface the object stands on (the cell's): upright
    hypotheses start on it, the belt prior scores against it and rescaling keeps it fixed.

    Raises:
        InputDataError: the cloud has fewer than ``config.min_points`` points.
    """
    config = config or RegistrationConfig()
    t0 = time.perf_counter()
    if len(cloud) < config.min_points:
        raise InputDataError(
            f"object '{cloud.detection.category}' has {len(cloud)} points; registration needs "
            f"at least {config.min_points}"
        )
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points_world))
    pcd.normals = o3d.utility.Vector3dVector(cloud.normals_world)
    gcfg = global_stage_config(config)
    global_pcd = pcd if gcfg is config else _downsample(pcd, gcfg.voxel_m)
    if len(global_pcd.points) < config.min_points:
        global_pcd = pcd  # a small object keeps its fine cloud for RANSAC
        gcfg = config
    fpfh = compute_fpfh(global_pcd, gcfg.voxel_m, config.fpfh_radius_factor)
    mask = cloud.detection.mask
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    mask_box = (
        (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1) if len(rows) else (0, 0, 0, 0)
    )
    return Observation(
        cloud=cloud,
        pcd=pcd,
        fpfh=fpfh,
        mask=mask,
        depth_m=frame.depth_m,
        intrinsics=frame.intrinsics,
        T_world_camera=np.asarray(frame.T_world_camera, dtype=float),
        main_axis_yaw_rad=main_axis_yaw(cloud.points_world[:, :2]),
        seconds=time.perf_counter() - t0,
        global_pcd=global_pcd,
        mask_box=mask_box,
        global_points_world=np.asarray(global_pcd.points, dtype=float).copy(),
        global_normals_world=np.asarray(global_pcd.normals, dtype=float).copy(),
        belt_z_m=float(belt_z_m),
    )


def scaled_observation(
    observation: Observation, scale: float, config: RegistrationConfig | None = None
) -> Observation:
    """The observation as a model ``scale`` times its size would see it at its own size.

    Everything is shrunk by ``1 / scale`` about the point below the cloud's centre on the belt plane:
    points, camera centre and depth image (the camera's rotation and intrinsics are unchanged, so
    depths scale exactly), and the FPFH features are recomputed on the shrunk cloud. The belt plane
    stays where it is, so the belt prior still holds.
    """
    config = config or RegistrationConfig()
    if not scale > 0.0:
        raise ValueError(f"scale must be positive, got {scale}")
    t0 = time.perf_counter()
    pivot = _shrink_pivot(observation)

    def shrink(p: NDArray[np.float64]) -> NDArray[np.float64]:
        return pivot + (np.asarray(p, dtype=float) - pivot) / scale

    cloud = replace(
        observation.cloud,
        points_world=shrink(observation.cloud.points_world),
        camera_position_world=shrink(observation.cloud.camera_position_world),
    )
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(cloud.points_world))
    pcd.normals = o3d.utility.Vector3dVector(cloud.normals_world)
    global_points = shrink(observation.global_points_world)
    global_pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(global_points))
    global_pcd.normals = o3d.utility.Vector3dVector(observation.global_normals_world)
    gcfg = global_stage_config(config)
    voxel = config.voxel_m if observation.global_pcd is observation.pcd else gcfg.voxel_m
    T_world_camera = observation.T_world_camera.copy()
    T_world_camera[:3, 3] = shrink(T_world_camera[:3, 3])
    return replace(
        observation,
        cloud=cloud,
        pcd=pcd,
        fpfh=compute_fpfh(global_pcd, voxel, config.fpfh_radius_factor),
        depth_m=(observation.depth_m / scale).astype(np.float32),
        T_world_camera=T_world_camera,
        seconds=time.perf_counter() - t0,
        global_pcd=pcd if observation.global_pcd is observation.pcd else global_pcd,
        global_points_world=global_points,
    )


def _shrink_pivot(observation: Observation) -> NDArray[np.float64]:
    """The fixed point of :func:`scaled_observation`: below the cloud's centre on the belt plane."""
    return np.array([*observation.cloud.points_world[:, :2].mean(axis=0), observation.belt_z_m])


def _unshrink_pose(
    T_shrunk_model: NDArray[np.float64], scale: float, pivot: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``T_world_model`` (of the model scaled about its origin) from a pose found in the shrunk space.

    A shrunk point is ``q = pivot + (p - pivot) / scale``, so ``p = pivot + scale (R m + t - pivot)``
    ``= R (scale m) + scale t + (1 - scale) pivot``.
    """
    T = np.asarray(T_shrunk_model, dtype=float).copy()
    T[:3, 3] = scale * T[:3, 3] + (1.0 - scale) * pivot
    return T


# --- registration -----------------------------------------------------------------------------------


def _icp(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    T_init: NDArray[np.float64],
    config: RegistrationConfig,
    fine: bool,
) -> NDArray[np.float64]:
    """Point-to-plane ICP (source observed, target model): the coarse stage, or the fine one.

    Correspondence distances are multiples of ``config.voxel_m`` (the fine voxel) at both stages.
    """
    reg = o3d.pipelines.registration
    estimation = reg.TransformationEstimationPointToPlane()
    if fine:
        distance, iterations = config.icp_fine_factor, config.icp_max_iterations
    else:
        distance, iterations = config.icp_coarse_factor, config.icp_coarse_iterations
    criteria = reg.ICPConvergenceCriteria(max_iteration=iterations)
    result = reg.registration_icp(source, target, distance * config.voxel_m, T_init, estimation, criteria)
    return np.asarray(result.transformation, dtype=float)


def _upright_hypotheses(
    observation: Observation, model: ObjectModel, features: ModelFeatures, config: RegistrationConfig
) -> list[NDArray[np.float64]]:
    """Initial ``T_world_model`` guesses with the model standing on the belt, yawed 4 ways."""
    pts = observation.cloud.points_world
    centre = pts[:, :2].mean(axis=0)
    # The visible surface faces the camera: push the guess back by a third of the model's half width.
    view = centre - observation.cloud.camera_position_world[:2]
    view /= max(float(np.linalg.norm(view)), 1e-9)
    half = 0.5 * float(np.mean(model.extents_m[:2]))
    centre = centre + view * half / 3.0
    out = []
    for k in range(4):
        yaw = observation.main_axis_yaw_rad - features.main_axis_yaw_rad + k * np.pi / 2.0
        out.append(make_transform(rot_z(yaw), [centre[0], centre[1], observation.belt_z_m]))
    return out


def register(
    observation: Observation,
    model: ObjectModel,
    config: RegistrationConfig | None = None,
    scale: float = 1.0,
) -> Registration:
    """Register one candidate model to one observed object.

    Args:
        observation: the object's prepared data (:func:`prepare_observation`).
        model: the candidate.
        config: settings.
        scale: register the model scaled by this about its canonical origin (see the module
            docstring); the score is computed in the model's own units.

    Returns:
        The best hypothesis by score. A RANSAC run that finds nothing gives a low score, not an error.
    """
    config = config or RegistrationConfig()
    if scale != 1.0:
        t0 = time.perf_counter()
        shrunk = scaled_observation(observation, scale, config)
        t_shrink = time.perf_counter() - t0
        r = register(shrunk, model, config)
        pivot = np.array([*observation.cloud.points_world[:, :2].mean(axis=0), observation.belt_z_m])
        timing = dict(r.seconds)
        timing["features"] = timing.get("features", 0.0) + t_shrink
        return replace(
            r,
            T_world_model=_unshrink_pose(r.T_world_model, scale, pivot),
            inlier_rmse_m=r.inlier_rmse_m * scale,
            bottom_gap_m=r.bottom_gap_m * scale,
            seconds=timing,
            scale=float(scale),
        )
    reg = o3d.pipelines.registration
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    feats = model_features(model, config)
    # The global stage runs at the coarse voxel, unless the observation kept its fine cloud.
    fine_global = observation.global_pcd is observation.pcd
    gcfg = config if fine_global else global_stage_config(config)
    gfeats = feats if gcfg is config else model_features(model, gcfg)
    seconds["features"] = time.perf_counter() - t0

    # Every hypothesis gets a short coarse ICP and a score; only the best few are refined. Objects
    # mostly stand on the belt, so the upright starts go first and RANSAC runs only when none of
    # them already scores high.
    t_icp = 0.0
    t_score = 0.0
    coarse: list[tuple[float, str, NDArray[np.float64]]] = []

    def coarse_stage(name: str, T_model_world_init: NDArray[np.float64]) -> float:
        nonlocal t_icp, t_score
        t0 = time.perf_counter()
        T_model_world = _icp(observation.pcd, feats.pcd, T_model_world_init, config, fine=False)
        t_icp += time.perf_counter() - t0
        t0 = time.perf_counter()
        s = score_pose(observation, model, feats, invert(T_model_world), config, coarse=True)
        t_score += time.perf_counter() - t0
        coarse.append((s.score, name, T_model_world))
        return s.score

    best_upright = -1.0
    if config.use_belt_prior:
        for k, T_world_model in enumerate(_upright_hypotheses(observation, model, gfeats, config)):
            best_upright = max(best_upright, coarse_stage(f"upright{k}", invert(T_world_model)))
    seconds["ransac"] = 0.0
    if best_upright < config.ransac_skip_score:
        t0 = time.perf_counter()
        o3d.utility.random.seed(config.seed)
        dist = config.ransac_distance_factor * gcfg.voxel_m
        result = reg.registration_ransac_based_on_feature_matching(
            observation.global_pcd,
            gfeats.pcd,
            observation.feature(),
            gfeats.feature(),
            False,
            dist,
            reg.TransformationEstimationPointToPoint(False),
            3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)],
            reg.RANSACConvergenceCriteria(config.ransac_max_iterations, config.ransac_confidence),
        )
        seconds["ransac"] = time.perf_counter() - t0
        coarse_stage("ransac", np.asarray(result.transformation))
    coarse.sort(key=lambda c: -c[0])
    best: tuple[PoseScore, str, NDArray[np.float64]] | None = None
    for _, name, T_model_world_coarse in coarse[: config.refine_top]:
        t0 = time.perf_counter()
        T_model_world = _icp(observation.pcd, feats.pcd, T_model_world_coarse, config, fine=True)
        T_world_model = canonicalize_symmetry(model, invert(T_model_world))
        t_icp += time.perf_counter() - t0
        t0 = time.perf_counter()
        s = score_pose(observation, model, feats, T_world_model, config)
        t_score += time.perf_counter() - t0
        if best is None or s.score > best[0].score:
            best = (s, name, T_world_model)
    seconds["icp"] = t_icp
    seconds["score"] = t_score
    assert best is not None
    s, name, T_world_model = best
    return Registration(
        model_id=model.model_id,
        T_world_model=T_world_model,
        fitness=s.fitness,
        inlier_rmse_m=s.inlier_rmse_m,
        score=s.score,
        precision=s.precision,
        recall=s.recall,
        bottom_gap_m=s.bottom_gap_m,
        hypothesis=name,
        seconds=seconds,
    )
