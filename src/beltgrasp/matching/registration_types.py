"""Value types of registration (similarity matching, step 2 of the method): settings, observation, result.

:class:`RegistrationConfig` holds the settings of features, RANSAC, ICP and the score;
:class:`Observation` is one object's observed data, prepared once for all its candidates
(:func:`beltgrasp.matching.registration.prepare_observation`); :class:`Registration` is one candidate
registered to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from numpy.typing import NDArray

from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.perception.clouds import ObjectCloud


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
        belt_z_m: height of the belt's top surface the object stands on (the cell's), world.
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
    belt_z_m: float

    def feature(self) -> o3d.pipelines.registration.Feature:
        """The FPFH descriptors as an Open3D feature."""
        f = o3d.pipelines.registration.Feature()
        f.data = self.fpfh
        return f
