"""Model and observation features for registration (similarity matching, step 2): FPFH, surface samples.

Each model's cloud (sampled evenly from its mesh in the canonical frame), normals and FPFH features
are computed once per mesh and settings and cached in memory and on disk (:func:`model_features`);
the observed cloud's features use the same :func:`compute_fpfh`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from beltgrasp.matching.registration_types import RegistrationConfig
from beltgrasp.objects.model import ObjectModel
from beltgrasp.paths import cache_dir

logger = logging.getLogger(__name__)

_FEATURE_CACHE_VERSION = "fpfh-v1"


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


_MEMORY_FEATURES: dict[tuple[str, float, float, float], ModelFeatures] = {}


def compute_fpfh(pcd: o3d.geometry.PointCloud, voxel_m: float, radius_factor: float) -> NDArray[np.float64]:
    """FPFH descriptors (33, n) of a cloud with normals; radius ``voxel_m · radius_factor`` (m)."""
    param = o3d.geometry.KDTreeSearchParamHybrid(radius=voxel_m * radius_factor, max_nn=100)
    feature = o3d.pipelines.registration.compute_fpfh_feature(pcd, param)  # type: ignore[call-arg]
    return np.array(feature.data, dtype=np.float64)


def main_axis_yaw(points_xy: NDArray[np.float64]) -> float:
    """Yaw (rad) of the main axis (largest variance) of points (n, 2) in the x-y plane."""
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


def _feature_key(model: ObjectModel, config: RegistrationConfig) -> tuple[str, float, float, float]:
    """What a model's features depend on: its mesh, the voxel, the FPFH radius, the sampling density."""
    return (
        model.mesh_hash,
        round(config.voxel_m, 6),
        round(config.fpfh_radius_factor, 6),
        round(config.model_points_per_m2, 3),
    )


def feature_cache_path(model: ObjectModel, config: RegistrationConfig | None = None) -> Path:
    """The disk-cache file of the model's features under these settings (it may not exist yet)."""
    config = config or RegistrationConfig()
    name = (
        f"{model.mesh_hash}_{config.voxel_m * 1000.0:.2f}mm_{config.fpfh_radius_factor:g}"
        f"_{config.model_points_per_m2:g}pm2_{_FEATURE_CACHE_VERSION}"
    )
    return cache_dir("matching_features") / f"{name}.npz"


def features_in_memory(model: ObjectModel, config: RegistrationConfig | None = None) -> bool:
    """Whether this process already holds the model's features under these settings."""
    return _feature_key(model, config or RegistrationConfig()) in _MEMORY_FEATURES


def model_features(model: ObjectModel, config: RegistrationConfig | None = None) -> ModelFeatures:
    """The model's cloud and FPFH features (cached per mesh and settings, in memory and on disk)."""
    config = config or RegistrationConfig()
    key = _feature_key(model, config)
    cached = _MEMORY_FEATURES.get(key)
    if cached is not None:
        return cached
    path = None
    if config.disk_cache:
        path = feature_cache_path(model, config)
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
    fpfh = compute_fpfh(pcd, config.voxel_m, config.fpfh_radius_factor)
    pts = np.asarray(pcd.points, dtype=float).copy()
    feats = ModelFeatures(pts, normals_ds.copy(), fpfh, main_axis_yaw(pts[:, :2]))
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
