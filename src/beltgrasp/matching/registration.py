"""Registration of a database model to an object's observed cloud: FPFH + RANSAC, then ICP, scored.

Pipeline per (object, candidate model):

1. The observed cloud's FPFH features are computed once per object (:func:`prepare_observation`);
   each model's cloud (sampled evenly from its mesh in the canonical frame), normals and FPFH
   features are computed once per mesh and cached in memory and on disk (:func:`model_features`).
2. RANSAC on FPFH correspondences (capped at ``ransac_max_iterations``: DESIGN.md measured 10k as
   good as 100k and 4x faster), then point-to-plane ICP, coarse then fine. With the belt prior on,
   a few upright hypotheses (the model standing on the belt, yawed to align its footprint's main axis
   with the observed one) are refined by ICP too, and compete with the RANSAC result on the score.
3. Scoring. ``fitness`` is the paper's ``S_f``: the share of observed points within ``tau`` of the
   model. It is one-sided (a partial view fits inside any larger model), so hypotheses and candidates
   are ranked by ``score``, a two-sided F-score: the candidate is ray-cast at its pose into the same
   camera; precision is the share of observed points within ``tau`` of the model surface with normals
   within ``normal_max_deg``; recall is the share of model pixels that should have been seen (hit by a
   camera ray, not hidden behind something nearer) whose observed depth agrees within ``tau`` and
   that belong to the object's mask. With the belt prior on, the score is multiplied by
   ``exp(-(gap / belt_tolerance_m)^2)`` for the part of the model bottom's distance to the belt plane
   beyond the tolerance.
4. Symmetry: for a "cylinder" model, the rotation about its z axis is set by convention (its x axis
   as close as possible to the world x axis); for a "sphere", the rotation is the identity about the
   sphere's centre. So an unobservable angle never carries RANSAC's random choice.

5. Scale. A similar model of another size (a tall can for a short one) may still be the right
   reference. :func:`register` takes a uniform ``scale`` of the model: the observation is shrunk
   by it about a point on the belt (cloud, camera and depth image together, so the ray-cast score
   stays exact), the model is registered to it at its own size, and the result is expressed as
   ``T_world_model`` applied to the model scaled by ``scale`` about its canonical origin. The
   matcher (:mod:`beltgrasp.matching.matcher`) decides which scales to try.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field, replace

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import invert, make_transform, rot_z, transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects.model import ObjectModel
from beltgrasp.paths import cache_dir
from beltgrasp.perception.clouds import ObjectCloud, projected_window

logger = logging.getLogger(__name__)

_FEATURE_CACHE_VERSION = "fpfh-v1"


@dataclass(frozen=True)
class RegistrationConfig:
    """Settings of registration and scoring.

    Attributes:
        voxel_m: voxel size of both clouds.
        fpfh_radius_factor: FPFH radius as a multiple of ``voxel_m``.
        normal_radius_factor: model normal-estimation radius (for the features) × ``voxel_m``.
        ransac_max_iterations: RANSAC iteration cap (at the coarse voxel, with the upright starts
            tried first, 3k chose the same references as 10k on 25 P3 objects at 15% less time).
        ransac_confidence: RANSAC's early-stop confidence.
        ransac_distance_factor: RANSAC inlier distance × ``voxel_m``.
        icp_coarse_factor: first ICP stage's correspondence distance × ``voxel_m``.
        icp_fine_factor: second ICP stage's correspondence distance × ``voxel_m``.
        icp_coarse_iterations: iterations of the coarse ICP stage (run on every hypothesis).
        icp_max_iterations: iterations of the fine ICP stage (run on the best ``refine_top``).
        refine_top: how many hypotheses, best first after the coarse stage, are refined (1: on P3
            scenarios 2 cost 30% more matching time and changed no quality figure measurably).
        tau_m: distance threshold of the fitness and the two-sided score.
        normal_max_deg: largest angle between observed and model normals for a precise point.
        window_margin_px: margin around the object's box and the model's projection scored.
        use_belt_prior: objects rest on the belt: add upright hypotheses and penalise floating poses.
        belt_z_m: height of the belt's top surface in the world frame.
        belt_tolerance_m: bottom-to-belt distance tolerated without penalty.
        model_points_per_m2: surface sampling density of model clouds before voxelisation.
        min_points: fewer observed points than this is an input error.
        disk_cache: keep model features in the on-disk cache.
        seed: seed of RANSAC's random sampling (Open3D's global generator).
        coarse_voxel_m: voxel size of FPFH and RANSAC (clouds downsampled to it; both ICP stages and
            the score use ``voxel_m``: coarse ICP at 8 mm lost two of 15 YCB leave-one-out objects).
            None: one voxel size for everything (the behaviour before December 2026).
        ransac_skip_score: with the belt prior on, the upright hypotheses are tried first and RANSAC
            is skipped when one of them scores at least this after its coarse ICP (above 1: never
            skipped). Measured on P3 scenarios: an upright start won 20 of 24 objects.
        coarse_score_stride_px: pixel stride of the recall in the coarse stage's scores (they only
            rank hypotheses; the final score uses every pixel). 1: every pixel.
    """

    voxel_m: float = 0.005
    fpfh_radius_factor: float = 5.0
    normal_radius_factor: float = 2.5
    ransac_max_iterations: int = 3_000
    ransac_confidence: float = 0.999
    ransac_distance_factor: float = 1.5
    icp_coarse_factor: float = 3.0
    icp_fine_factor: float = 1.2
    icp_coarse_iterations: int = 15
    icp_max_iterations: int = 30
    refine_top: int = 1
    tau_m: float = 0.008
    normal_max_deg: float = 45.0
    window_margin_px: int = 12
    use_belt_prior: bool = True
    belt_z_m: float = 0.0
    belt_tolerance_m: float = 0.01
    model_points_per_m2: float = 200_000.0
    min_points: int = 30
    disk_cache: bool = True
    seed: int = 0
    coarse_voxel_m: float | None = 0.008
    ransac_skip_score: float = 0.85
    coarse_score_stride_px: int = 2

    def __post_init__(self) -> None:
        if self.voxel_m <= 0 or self.tau_m <= 0:
            raise ValueError("voxel_m and tau_m must be positive")
        if self.coarse_voxel_m is not None and self.coarse_voxel_m < self.voxel_m:
            raise ValueError("coarse_voxel_m must be None or at least voxel_m")
        if self.ransac_max_iterations < 1:
            raise ValueError("ransac_max_iterations must be >= 1")


@dataclass(frozen=True)
class Registration:
    """One candidate model registered to one object.

    Attributes:
        model_id: the candidate.
        T_world_model: estimated pose (4, 4) of the model's canonical frame in the world.
        fitness: the paper's ``S_f``: share of observed points within ``tau_m`` of the model.
        inlier_rmse_m: RMS distance of those inliers.
        score: the two-sided F-score (times the belt prior), in [0, 1]; rank by this.
        precision: share of observed points on the model surface (normals agreeing).
        recall: share of the model's expected visible pixels actually seen on the object.
        bottom_gap_m: distance of the posed model's lowest point from the belt plane.
        hypothesis: which hypothesis won ("ransac" or "upright<k>").
        seconds: time per step ("features", "ransac", "icp", "score").
        scale: uniform scale of the model about its canonical origin before ``T_world_model``
            (a world point is ``T_world_model @ (scale * p_model)``); 1 for the model as it is.
    """

    model_id: str
    T_world_model: NDArray[np.float64]
    fitness: float
    inlier_rmse_m: float
    score: float
    precision: float
    recall: float
    bottom_gap_m: float
    hypothesis: str
    seconds: dict[str, float] = field(default_factory=dict)
    scale: float = 1.0


@dataclass(frozen=True, eq=False)
class ModelFeatures:
    """A model's registration data in its canonical frame.

    Attributes:
        points: surface points (n, 3), voxel-downsampled.
        normals: outward unit normals (n, 3).
        fpfh: FPFH descriptors (33, n).
        main_axis_yaw_rad: yaw of the main axis of the points' x-y footprint.
    """

    points: NDArray[np.float64]
    normals: NDArray[np.float64]
    fpfh: NDArray[np.float64]
    main_axis_yaw_rad: float
    _tree: cKDTree | None = field(default=None, init=False, repr=False)
    _pcd: o3d.geometry.PointCloud | None = field(default=None, init=False, repr=False)

    @property
    def tree(self) -> cKDTree:
        """KD-tree of :attr:`points` (built on first use)."""
        tree = self._tree
        if tree is None:
            tree = cKDTree(self.points)
            object.__setattr__(self, "_tree", tree)
        return tree

    @property
    def pcd(self) -> o3d.geometry.PointCloud:
        """Open3D cloud with normals (built on first use)."""
        pcd = self._pcd
        if pcd is None:
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(self.points))
            pcd.normals = o3d.utility.Vector3dVector(self.normals)
            object.__setattr__(self, "_pcd", pcd)
        return pcd

    def feature(self) -> o3d.pipelines.registration.Feature:
        """The FPFH descriptors as an Open3D feature."""
        f = o3d.pipelines.registration.Feature()
        f.data = self.fpfh
        return f


_MEMORY_FEATURES: dict[tuple[str, float], ModelFeatures] = {}
_MEMORY_SCENES: dict[str, o3d.t.geometry.RaycastingScene] = {}


def _fpfh(pcd: o3d.geometry.PointCloud, voxel_m: float, radius_factor: float) -> NDArray[np.float64]:
    param = o3d.geometry.KDTreeSearchParamHybrid(radius=voxel_m * radius_factor, max_nn=100)
    feature = o3d.pipelines.registration.compute_fpfh_feature(pcd, param)  # type: ignore[call-arg]
    return np.array(feature.data, dtype=np.float64)


def _main_axis_yaw(points_xy: NDArray[np.float64]) -> float:
    centred = points_xy - points_xy.mean(axis=0)
    cov = centred.T @ centred / max(len(centred), 1)
    w, v = np.linalg.eigh(cov)
    axis = v[:, int(np.argmax(w))]
    return float(np.arctan2(axis[1], axis[0]))


def sample_surface(
    mesh: trimesh.Trimesh, n: int, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points (n, 3) sampled uniformly by area on a mesh, and their face normals (n, 3)."""
    areas = np.asarray(mesh.area_faces, dtype=float)
    faces = rng.choice(len(areas), size=n, p=areas / areas.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    bary = np.column_stack([1.0 - s, s * (1.0 - r2), s * r2])
    tri = np.asarray(mesh.triangles, dtype=float)[faces]
    points = np.einsum("ni,nij->nj", bary, tri)
    return points, np.asarray(mesh.face_normals, dtype=float)[faces]


def model_features(model: ObjectModel, config: RegistrationConfig | None = None) -> ModelFeatures:
    """The model's cloud and FPFH features (cached per mesh hash and voxel size, in memory and on disk)."""
    config = config or RegistrationConfig()
    key = (model.mesh_hash, round(config.voxel_m, 6))
    cached = _MEMORY_FEATURES.get(key)
    if cached is not None:
        return cached
    path = None
    if config.disk_cache:
        voxel_mm = config.voxel_m * 1000.0
        name = f"{model.mesh_hash}_{voxel_mm:.2f}mm_{config.fpfh_radius_factor:g}_{_FEATURE_CACHE_VERSION}"
        path = cache_dir("matching_features") / f"{name}.npz"
        if path.is_file():
            try:
                with np.load(path) as data:
                    feats = ModelFeatures(
                        data["points"], data["normals"], data["fpfh"], float(data["main_axis_yaw_rad"])
                    )
                _MEMORY_FEATURES[key] = feats
                return feats
            except (OSError, KeyError, ValueError) as exc:
                logger.warning("ignoring unreadable feature cache %s: %s", path, exc)
    rng = np.random.default_rng(0)
    n = int(np.clip(model.mesh.area * config.model_points_per_m2, 2000, 200_000))
    points, normals = sample_surface(model.mesh, n, rng)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.normals = o3d.utility.Vector3dVector(normals)
    pcd = pcd.voxel_down_sample(config.voxel_m)
    normals_ds = np.asarray(pcd.normals, dtype=float)
    normals_ds /= np.maximum(np.linalg.norm(normals_ds, axis=1, keepdims=True), 1e-12)
    pcd.normals = o3d.utility.Vector3dVector(normals_ds)
    fpfh = _fpfh(pcd, config.voxel_m, config.fpfh_radius_factor)
    pts = np.asarray(pcd.points, dtype=float).copy()
    feats = ModelFeatures(pts, normals_ds.copy(), fpfh, _main_axis_yaw(pts[:, :2]))
    if path is not None:
        try:
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
            np.savez(
                tmp,
                points=feats.points,
                normals=feats.normals,
                fpfh=feats.fpfh,
                main_axis_yaw_rad=feats.main_axis_yaw_rad,
            )
            tmp.replace(path)
        except OSError as exc:
            logger.warning("cannot write feature cache %s: %s", path, exc)
    _MEMORY_FEATURES[key] = feats
    return feats


def _scene_of(model: ObjectModel) -> o3d.t.geometry.RaycastingScene:
    scene = _MEMORY_SCENES.get(model.mesh_hash)
    if scene is None:
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3d.core.Tensor.from_numpy(np.asarray(model.mesh.vertices, dtype=np.float32)),
            o3d.core.Tensor.from_numpy(np.asarray(model.mesh.faces, dtype=np.uint32)),
        )
        _MEMORY_SCENES[model.mesh_hash] = scene
    return scene


@dataclass(frozen=True, eq=False)
class Observation:
    """One object's observed data, prepared once for registering any number of candidates.

    Attributes:
        cloud: the object's cloud.
        pcd: the same points with normals as an Open3D cloud.
        fpfh: FPFH descriptors (33, m) of :attr:`global_pcd`.
        mask: the detection mask (h, w).
        depth_m: the frame's depth image (h, w).
        intrinsics: camera intrinsics.
        T_world_camera: camera pose (4, 4) at capture.
        main_axis_yaw_rad: yaw of the main axis of the observed footprint (x-y).
        seconds: time to compute the features.
        global_pcd: the cloud of the global stage (RANSAC, coarse ICP): :attr:`pcd` downsampled to
            ``coarse_voxel_m``, or :attr:`pcd` itself.
        mask_box: the mask's pixel box (u0, v0, u1, v1), u1 and v1 exclusive.
        global_points_world: the points (m, 3) of :attr:`global_pcd`.
        global_normals_world: their unit normals (m, 3).
    """

    cloud: ObjectCloud
    pcd: o3d.geometry.PointCloud
    fpfh: NDArray[np.float64]
    mask: NDArray[np.bool_]
    depth_m: NDArray[np.float32]
    intrinsics: PinholeIntrinsics
    T_world_camera: NDArray[np.float64]
    main_axis_yaw_rad: float
    seconds: float
    global_pcd: o3d.geometry.PointCloud
    mask_box: tuple[int, int, int, int]
    global_points_world: NDArray[np.float64]
    global_normals_world: NDArray[np.float64]

    def feature(self) -> o3d.pipelines.registration.Feature:
        """The FPFH descriptors as an Open3D feature."""
        f = o3d.pipelines.registration.Feature()
        f.data = self.fpfh
        return f


def _downsample(pcd: o3d.geometry.PointCloud, voxel_m: float) -> o3d.geometry.PointCloud:
    """Voxel-downsampled copy with renormalised normals."""
    out = pcd.voxel_down_sample(voxel_m)
    normals = np.asarray(out.normals, dtype=float)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    out.normals = o3d.utility.Vector3dVector(normals)
    return out


def _global_config(config: RegistrationConfig) -> RegistrationConfig:
    """The settings of the global stage's model features (the coarse voxel, when set)."""
    if config.coarse_voxel_m is None or config.coarse_voxel_m == config.voxel_m:
        return config
    return replace(config, voxel_m=config.coarse_voxel_m, coarse_voxel_m=None)


def prepare_observation(
    cloud: ObjectCloud, frame: RGBDFrame, config: RegistrationConfig | None = None
) -> Observation:
    """Features of one object's cloud (computed once, shared by all its candidates).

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
    gcfg = _global_config(config)
    global_pcd = pcd if gcfg is config else _downsample(pcd, gcfg.voxel_m)
    if len(global_pcd.points) < config.min_points:
        global_pcd = pcd  # a small object keeps its fine cloud for RANSAC
        gcfg = config
    fpfh = _fpfh(global_pcd, gcfg.voxel_m, config.fpfh_radius_factor)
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
        main_axis_yaw_rad=_main_axis_yaw(cloud.points_world[:, :2]),
        seconds=time.perf_counter() - t0,
        global_pcd=global_pcd,
        mask_box=mask_box,
        global_points_world=np.asarray(global_pcd.points, dtype=float).copy(),
        global_normals_world=np.asarray(global_pcd.normals, dtype=float).copy(),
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
    pivot = _shrink_pivot(observation, config)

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
    gcfg = _global_config(config)
    voxel = config.voxel_m if observation.global_pcd is observation.pcd else gcfg.voxel_m
    T_world_camera = observation.T_world_camera.copy()
    T_world_camera[:3, 3] = shrink(T_world_camera[:3, 3])
    return replace(
        observation,
        cloud=cloud,
        pcd=pcd,
        fpfh=_fpfh(global_pcd, voxel, config.fpfh_radius_factor),
        depth_m=(observation.depth_m / scale).astype(np.float32),
        T_world_camera=T_world_camera,
        seconds=time.perf_counter() - t0,
        global_pcd=pcd if observation.global_pcd is observation.pcd else global_pcd,
        global_points_world=global_points,
    )


def _shrink_pivot(observation: Observation, config: RegistrationConfig) -> NDArray[np.float64]:
    """The fixed point of :func:`scaled_observation`: below the cloud's centre on the belt plane."""
    return np.array([*observation.cloud.points_world[:, :2].mean(axis=0), config.belt_z_m])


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


# --- scoring ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Score:
    score: float
    precision: float
    recall: float
    fitness: float
    inlier_rmse_m: float
    bottom_gap_m: float


def score_pose(
    observation: Observation,
    model: ObjectModel,
    features: ModelFeatures,
    T_world_model: NDArray[np.float64],
    config: RegistrationConfig,
    coarse: bool = False,
) -> _Score:
    """Two-sided score, fitness and belt gap of a model at a pose (see the module docstring).

    Args:
        observation: the object's prepared data.
        model: the candidate.
        features: the candidate's features at ``config.voxel_m``.
        T_world_model: the candidate's pose (4, 4).
        config: settings.
        coarse: the cheaper estimate used to rank hypotheses before refinement: recall from every
            ``coarse_score_stride_px``-th pixel.
    """
    T_model_world = invert(T_world_model)
    # The coarse voxel's cloud would be cheaper for the precision, but it changed which yaw won
    # on YCB leave-one-out objects (a sugar box for the mustard bottle): the fine cloud is kept.
    points_world, normals_world = observation.cloud.points_world, observation.cloud.normals_world
    stride = config.coarse_score_stride_px if coarse else 1
    obs_model = transform_points(T_model_world, points_world)
    dist, idx = features.tree.query(obs_model, distance_upper_bound=max(config.tau_m * 4.0, 0.05))
    near = dist < config.tau_m
    fitness = float(near.mean())
    rmse = float(np.sqrt(np.mean(dist[near] ** 2))) if near.any() else 0.0
    normals_model = normals_world @ T_world_model[:3, :3]  # rotate into the model frame
    cos_ok = np.cos(np.radians(config.normal_max_deg))
    agree = np.zeros(len(near), dtype=bool)
    agree[near] = np.einsum("ij,ij->i", normals_model[near], features.normals[idx[near]]) > cos_ok
    precision = float(agree.mean())

    # Recall: ray-cast the posed model into the camera over the object's box and the model's projection.
    recall = 0.0
    K = observation.intrinsics
    corners = transform_points(T_world_model, trimesh.bounds.corners(model.mesh.bounds))
    window_model = projected_window(corners, K, observation.T_world_camera, 0)
    if window_model is not None:
        mu0, mv0, mu1, mv1 = observation.mask_box
        m = config.window_margin_px
        u0 = max(0, min(window_model[0], mu0) - m)
        v0 = max(0, min(window_model[1], mv0) - m)
        u1 = min(K.width_px, max(window_model[2], mu1) + m)
        v1 = min(K.height_px, max(window_model[3], mv1) + m)
        T_model_camera = T_model_world @ observation.T_world_camera
        us = np.arange(u0, u1, stride)
        vs = np.arange(v0, v1, stride)
        uu, vv = np.meshgrid(us.astype(float), vs.astype(float))
        dirs_cam = np.stack([(uu - K.cx_px) / K.fx_px, (vv - K.cy_px) / K.fy_px, np.ones_like(uu)], axis=-1)
        dirs_model = dirs_cam @ T_model_camera[:3, :3].T
        origin = np.broadcast_to(T_model_camera[:3, 3], dirs_model.shape)
        rays = np.concatenate([origin, dirs_model], axis=-1).astype(np.float32)
        ans = _scene_of(model).cast_rays(o3d.core.Tensor.from_numpy(rays))
        t_hit = ans["t_hit"].numpy().astype(float)
        expected = np.where(np.isfinite(t_hit), t_hit, 0.0)  # unit-z directions: t is the depth
        observed = np.asarray(observation.depth_m[v0:v1:stride, u0:u1:stride], dtype=float)
        mask = observation.mask[v0:v1:stride, u0:u1:stride]
        hit = expected > 0.0
        valid = observed > 0.0
        occluded = valid & ~mask & (observed < expected - config.tau_m)
        should_see = hit & valid & ~occluded
        seen = should_see & mask & (np.abs(observed - expected) < config.tau_m)
        n_should = int(should_see.sum())
        recall = float(seen.sum() / n_should) if n_should else 0.0
    f_score = 2.0 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0
    # The lowest point of a posed mesh is a vertex of its convex hull (trimesh caches the hull).
    verts_world = transform_points(T_world_model, model.mesh.convex_hull.vertices)
    gap = float(abs(verts_world[:, 2].min() - config.belt_z_m))
    score = f_score
    if config.use_belt_prior:
        excess = max(0.0, gap - config.belt_tolerance_m)
        score *= float(np.exp(-((excess / config.belt_tolerance_m) ** 2)))
    return _Score(score, precision, recall, fitness, rmse, gap)


# --- symmetry ---------------------------------------------------------------------------------------


def canonicalize_symmetry(model: ObjectModel, T_world_model: NDArray[np.float64]) -> NDArray[np.float64]:
    """Fix the unobservable rotation of a symmetric model by convention (geometry unchanged).

    "cylinder": rotate about the model's z axis so its x axis is closest to world x (world y when the
    axis is nearly parallel to world x). "sphere": identity rotation about the sphere's centre
    (taken as the centre of the mesh's bounding box). Other models are returned as they are.
    """
    T = np.asarray(T_world_model, dtype=float)
    if model.symmetry == "cylinder":
        R = T[:3, :3]
        axis = R[:, 2]
        ref = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        ref_model = R.T @ ref  # reference direction in the model frame
        theta = float(np.arctan2(ref_model[1], ref_model[0]))
        return T @ make_transform(rot_z(theta))
    if model.symmetry == "sphere":
        centre = np.asarray(model.mesh.bounds, dtype=float).mean(axis=0)
        centre_world = transform_points(T, centre)[0]
        return make_transform(np.eye(3), centre_world - centre)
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
        out.append(make_transform(rot_z(yaw), [centre[0], centre[1], config.belt_z_m]))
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
        pivot = np.array([*observation.cloud.points_world[:, :2].mean(axis=0), config.belt_z_m])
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
    gcfg = config if fine_global else _global_config(config)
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
    best: tuple[_Score, str, NDArray[np.float64]] | None = None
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
