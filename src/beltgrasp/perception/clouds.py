"""Per-object point clouds in the world frame, and mesh ray casting into a camera.

A cloud is built from one detection's mask and the aligned depth image: the mask is eroded by a pixel
or two (pixels on an object's border mix foreground and background depth), holes (zero depth) are
skipped, the points are back-projected and moved to the world frame, voxel-downsampled, cleaned of
statistical outliers, and given normals oriented toward the camera.

:func:`raycast_depth` renders the expected depth of a posed mesh into a camera with the shared
caster (:mod:`beltgrasp.perception.raycast`); the simulator segmenter uses it for full silhouettes,
and registration's two-sided score casts through the same caster.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import open3d as o3d
import trimesh
from numpy.typing import NDArray
from scipy import ndimage

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import invert, transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.raycast import MeshRayScene, pixel_directions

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
    """

    erode_px: int = 1
    voxel_m: float = 0.005
    outlier_neighbours: int = 16
    outlier_std_ratio: float = 2.0
    normal_radius_m: float = 0.015
    normal_max_nn: int = 30
    min_points: int = 30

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


# --- ray casting ------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DepthRender:
    """Expected depth of a mesh seen by a camera, inside a pixel window.

    Attributes:
        window: (u0, v0, u1, v1) pixel window rendered (u1, v1 exclusive).
        depth_m: depth along the optical axis (v1 - v0, u1 - u0), 0 where the ray misses.
        normals_camera: surface normals (v1 - v0, u1 - u0, 3) in the camera frame at the hits.
    """

    window: tuple[int, int, int, int]
    depth_m: NDArray[np.float64]
    normals_camera: NDArray[np.float64]

    @property
    def hit(self) -> NDArray[np.bool_]:
        """Pixels (window-sized) whose ray met the mesh."""
        return self.depth_m > 0.0

    def full_image(self, shape: tuple[int, int]) -> NDArray[np.float64]:
        """The depth pasted into a zero image of ``shape`` (h, w)."""
        out = np.zeros(shape)
        u0, v0, u1, v1 = self.window
        out[v0:v1, u0:u1] = self.depth_m
        return out


def projected_window(
    vertices_world: NDArray[np.float64],
    intrinsics: PinholeIntrinsics,
    T_world_camera: NDArray[np.float64],
    margin_px: int = 2,
) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, v0, u1, v1) covering points (n, 3) in front of the camera, or None if none is."""
    p = transform_points(invert(T_world_camera), vertices_world)
    p = p[p[:, 2] > 1e-3]
    if len(p) == 0:
        return None
    uv = intrinsics.project(p)
    u0 = int(np.clip(np.floor(uv[:, 0].min()) - margin_px, 0, intrinsics.width_px))
    v0 = int(np.clip(np.floor(uv[:, 1].min()) - margin_px, 0, intrinsics.height_px))
    u1 = int(np.clip(np.ceil(uv[:, 0].max()) + margin_px + 1, 0, intrinsics.width_px))
    v1 = int(np.clip(np.ceil(uv[:, 1].max()) + margin_px + 1, 0, intrinsics.height_px))
    if u1 <= u0 or v1 <= v0:
        return None
    return (u0, v0, u1, v1)


def raycast_depth(
    mesh: trimesh.Trimesh,
    T_world_mesh: NDArray[np.float64],
    intrinsics: PinholeIntrinsics,
    T_world_camera: NDArray[np.float64],
    window: tuple[int, int, int, int] | None = None,
) -> DepthRender | None:
    """Render a posed mesh's depth into a pinhole camera by casting one ray per pixel.

    Args:
        mesh: triangle mesh in its own frame.
        T_world_mesh: pose (4, 4) of the mesh frame in the world.
        intrinsics: camera intrinsics.
        T_world_camera: optical frame pose (4, 4) (x right, y down, z forward).
        window: pixel window to render; default: the mesh's projected bounding box.

    Returns:
        The depth render, or None when the mesh is entirely behind the camera or outside the image.
    """
    T_camera_mesh = invert(T_world_camera) @ np.asarray(T_world_mesh, dtype=float)
    vertices_camera = transform_points(T_camera_mesh, mesh.vertices)
    if window is None:
        window = projected_window(vertices_camera, intrinsics, np.eye(4))
        if window is None:
            return None
    u0, v0, u1, v1 = window
    dirs = pixel_directions(intrinsics, (u0, v0, u1, v1))
    hits = MeshRayScene(vertices_camera, mesh.faces).cast(np.zeros(3), dirs)
    # The ray direction has unit z, so the ray parameter is the depth along the optical axis.
    depth = np.where(hits.hit, hits.t_hit, 0.0)
    return DepthRender(window=(u0, v0, u1, v1), depth_m=depth, normals_camera=hits.normals)
