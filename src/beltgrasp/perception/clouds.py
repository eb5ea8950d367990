"""Per-object point clouds in the world frame.

A cloud is built from one detection's mask and the aligned depth image: the mask is eroded by a pixel
or two (pixels on an object's border mix foreground and background depth), holes (zero depth) are
skipped, the points are back-projected and moved to the world frame, voxel-downsampled, cleaned of
statistical outliers, and given normals oriented toward the camera.

"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import open3d as o3d
from numpy.typing import NDArray
from scipy import ndimage

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.interfaces import RGBDFrame

if TYPE_CHECKING:  # segmentation imports the ray caster from here
    from beltgrasp.perception.segmentation import Detection

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CloudConfig:
    """How object clouds are built.

    Attributes:
        erode_px: mask erosion in pixels before back-projection (mixed border pixels); 0 disables it.
        voxel_m: voxel size of the downsampling.
        outlier_neighbours: neighbours considered by the statistical outlier filter.
        outlier_std_ratio: points farther than mean + ratio·std from their neighbours are dropped.
        normal_radius_m: search radius of the normal estimation.
        normal_max_nn: most neighbours used per normal.
        min_points: fewer points than this after filtering is an error (too little seen).
        max_voxel_fraction: more voxels than this share of the back-projected pixels is an error:
            the depth does not lie on a surface (a specular or transparent object scatters it). A
            surface seen from the global view fills 0.27-0.40 voxels per pixel in the twin, a
            scattered one 0.87-0.91; registering a scattered cloud took 26 s and failed anyway.
    """

    erode_px: int = 1
    voxel_m: float = 0.005
    outlier_neighbours: int = 16
    outlier_std_ratio: float = 2.0
    normal_radius_m: float = 0.015
    normal_max_nn: int = 30
    min_points: int = 30
    max_voxel_fraction: float = 0.7

    def __post_init__(self) -> None:
        if self.voxel_m <= 0.0 or self.normal_radius_m <= 0.0:
            raise ValueError("voxel_m and normal_radius_m must be positive")
        if self.erode_px < 0 or self.min_points < 1:
            raise ValueError("erode_px must be >= 0 and min_points >= 1")


@dataclass(frozen=True, eq=False)
class ObjectCloud:
    """The observed surface of one detected object.

    Attributes:
        points_world: points (n, 3) in the world frame, metres, voxel-downsampled.
        normals_world: unit normals (n, 3), oriented toward the camera.
        detection: the detection the cloud was built from.
        visible_fraction: share of the mask's pixels that gave a point before downsampling
            (1 - holes - erosion); a quality hint, not the object's occlusion.
        camera_position_world: camera centre (3,) at capture, world frame.
        n_raw_points: number of back-projected points before downsampling and filtering.
    """

    points_world: NDArray[np.float64]
    normals_world: NDArray[np.float64]
    detection: Detection
    visible_fraction: float
    camera_position_world: NDArray[np.float64]
    n_raw_points: int

    def __len__(self) -> int:
        return int(self.points_world.shape[0])


def erode_mask(mask: NDArray[np.bool_], pixels: int) -> NDArray[np.bool_]:
    """The mask (h, w) eroded by ``pixels`` with a 3x3 cross, border pixels counted as outside."""
    if pixels <= 0:
        return mask.copy()
    return np.asarray(ndimage.binary_erosion(mask, iterations=pixels, border_value=0), dtype=bool)


def object_cloud(frame: RGBDFrame, detection: Detection, config: CloudConfig | None = None) -> ObjectCloud:
    """Build the world-frame cloud of one detection.

    Args:
        frame: the RGBD frame the detection was found in.
        detection: its mask (h, w) selects the pixels.
        config: cloud settings.

    Raises:
        InputDataError: the mask does not fit the frame, or too few points remain (occluded, out of
            the depth range, or mostly holes).
    """
    config = config or CloudConfig()
    depth = np.asarray(frame.depth_m)
    if detection.mask.shape != depth.shape:
        raise InputDataError(f"detection mask is {detection.mask.shape}, the depth image {depth.shape}")
    mask = erode_mask(detection.mask, config.erode_px)
    if mask.sum() < config.min_points:
        # A thin sliver vanishes under erosion; the raw mask is better than nothing.
        mask = detection.mask
    n_mask = int(detection.mask.sum())
    points = transform_points(frame.T_world_camera, frame.intrinsics.backproject(depth, mask))
    n_raw = len(points)
    if n_raw < config.min_points:
        raise InputDataError(
            f"object '{detection.category}' gave only {n_raw} valid depth points "
            f"(mask of {n_mask} pixels); at least {config.min_points} are needed"
        )
    camera = np.asarray(frame.T_world_camera, dtype=float)[:3, 3]
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd = pcd.voxel_down_sample(config.voxel_m)
    if n_raw >= 4 * config.min_points and len(pcd.points) > config.max_voxel_fraction * n_raw:
        raise InputDataError(
            f"object '{detection.category}': its depth does not lie on a surface ({len(pcd.points)} "
            f"{config.voxel_m * 1000:.0f} mm voxels from {n_raw} pixels); a specular or transparent "
            "object? It is left out"
        )
    if len(pcd.points) > config.outlier_neighbours:
        pcd, _ = pcd.remove_statistical_outlier(config.outlier_neighbours, config.outlier_std_ratio)
    if len(pcd.points) < config.min_points:
        raise InputDataError(
            f"object '{detection.category}' has {len(pcd.points)} points after downsampling to "
            f"{config.voxel_m * 1000:.0f} mm voxels; at least {config.min_points} are needed"
        )
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(config.normal_radius_m, config.normal_max_nn))
    pcd.orient_normals_towards_camera_location(camera)
    return ObjectCloud(
        points_world=np.asarray(pcd.points, dtype=float).copy(),
        normals_world=np.asarray(pcd.normals, dtype=float).copy(),
        detection=detection,
        visible_fraction=float(n_raw / max(n_mask, 1)),
        camera_position_world=camera,
        n_raw_points=n_raw,
    )


def object_clouds(
    frame: RGBDFrame, detections: list[Detection], config: CloudConfig | None = None
) -> list[ObjectCloud | InputDataError]:
    """Clouds of several detections; a detection that fails gives its error in its place."""
    out: list[ObjectCloud | InputDataError] = []
    for det in detections:
        try:
            out.append(object_cloud(frame, det, config))
        except InputDataError as exc:
            logger.warning("no cloud for detection '%s': %s", det.category, exc)
            out.append(exc)
    return out
