"""What one view tells of an object's shape before any fit: its cleaned points and the cues of its top.

The shape classifier (:mod:`beltgrasp.perception.shape_category`) reads an object's category from
these and from primitive fits. The points are cleaned first: the belt and anything above the
clutter's height are dropped, the cloud is thinned on a voxel grid, and flying pixels (the D435's
depths between an edge and what lies behind it, scattered along the rays) go with the cells of a
coarse grid that hold too few points or lie apart from the object's largest clump.

The cues are measured on the object's top band (its points within a few millimetres of its top):

- whether the band is a ring with nothing high inside it (a cup's rim, or any open top) or a filled
  face (a can's, a box's);
- how its outline fills its smallest rectangle (a box's top nearly 1, a disc pi/4) and its smallest
  circle (a disc nearly 1, a square 2/pi);
- how wide the top share of the height is against the whole (a bottle's cap is narrow);
- how much of the object is seen below the band (none from straight above: no side shows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from beltgrasp.perception.shape_category_config import ShapeCategoryConfig

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ShapeCues:
    """The cues of one object's visible shape (see the module's docstring). Lengths in metres.

    Attributes:
        height_m: its top above the belt (98th percentile of its points' heights).
        width_m: its x-y extent along its principal axis (trimmed of 2% either side).
        ring_roughness: the top band's robust radial spread about its best circle, over the radius.
        top_fill: the share of the top band's points inside 0.7 of that circle's radius.
        rim_diameter_m: that circle's diameter.
        top_rectangularity: the top band's hull area over its smallest rectangle's (0 if too few).
        top_circularity: the top band's hull area over its smallest circle's (0 if too few).
        cap_width_fraction: the width of the points in the top ``cap_band_fraction`` of the height,
            over ``width_m``.
        side_share: the share of the points below the top band.
    """

    height_m: float
    width_m: float
    ring_roughness: float
    top_fill: float
    rim_diameter_m: float
    top_rectangularity: float
    top_circularity: float
    cap_width_fraction: float
    side_share: float

    def as_dict(self) -> dict[str, float]:
        """The cues by name (for a result's ``features``)."""
        return {k: float(v) for k, v in self.__dict__.items()}


def clean_points(points_world: ArrayLike, belt_top_z_m: float, config: ShapeCategoryConfig) -> FloatArray:
    """The object's points (m, 3) with z measured from the belt's top, thinned and cleaned.

    Args:
        points_world: the object's points (n, 3) in a frame whose z is up (the world frame).
        belt_top_z_m: height of the belt's top in that frame.
        config: the cleaning's settings.
    """
    c = config
    p = np.asarray(points_world, dtype=float).reshape(-1, 3).copy()
    p = p[np.all(np.isfinite(p), axis=1)]
    p[:, 2] -= belt_top_z_m
    p = p[(p[:, 2] > c.min_height_m) & (p[:, 2] < c.max_height_m)]
    if len(p) == 0:
        return p
    p = voxel_down(p, c.voxel_m)
    # Flying pixels lie scattered along the rays behind an edge: alone in their cell of a coarse grid,
    # or in a clump of cells of their own, apart from the object's.
    cell = np.floor((p - p.min(axis=0)) / c.cluster_cell_m).astype(np.int64)
    shape = tuple(int(v) for v in cell.max(axis=0) + 1)
    flat = np.ravel_multi_index(tuple(cell.T), shape)
    per_cell = np.bincount(flat, minlength=int(np.prod(shape)))
    occupied = (per_cell >= c.cluster_min_cell_points).reshape(shape)
    labels, count = ndimage.label(occupied, structure=np.ones((3, 3, 3), dtype=bool))
    if count == 0:
        return np.zeros((0, 3))
    point_label = labels.ravel()[flat]
    sizes = np.bincount(point_label, minlength=count + 1)
    sizes[0] = 0
    p = p[(point_label > 0) & (sizes[point_label] >= c.cluster_min_share * sizes.max())]
    return thin(p, c.voxel_m, c.max_points)


def voxel_down(points: FloatArray, voxel_m: float) -> FloatArray:
    """One point (the mean) per occupied voxel (Open3D)."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(cloud.voxel_down_sample(voxel_m).points)


def thin(points: FloatArray, voxel_m: float, max_points: int) -> FloatArray:
    """The points on ever larger voxels until at most ``max_points`` remain (a surface's point count
    falls as the voxel's area grows)."""
    while len(points) > max_points:
        voxel_m *= math.sqrt(len(points) / max_points)
        points = voxel_down(points, voxel_m)
    return points


def robust_extent(xy: FloatArray, trim_pct: float = 2.0) -> FloatArray:
    """Extents (2,) of x-y points (n, 2) along their principal axes between the trimmed percentiles."""
    if len(xy) < 3:
        return np.zeros(2)
    x, y = (xy - xy.mean(axis=0)).T
    cov = np.array([[np.mean(x * x), np.mean(x * y)], [np.mean(x * y), np.mean(y * y)]])
    _, vectors = np.linalg.eigh(cov)  # ascending: the minor axis first
    extents = []
    for axis in (vectors[:, 1], vectors[:, 0]):
        lo, hi = np.percentile(x * axis[0] + y * axis[1], [trim_pct, 100.0 - trim_pct])
        extents.append(hi - lo)
    return np.asarray(extents)


def circle_fit(xy: FloatArray) -> tuple[FloatArray, float, float]:
    """Algebraic (Kåsa) circle through x-y points (n, 2): centre (2,), radius, robust radial spread."""
    a = np.column_stack([2.0 * xy, np.ones(len(xy))])
    sol, *_ = np.linalg.lstsq(a, np.sum(xy * xy, axis=1), rcond=None)
    center = sol[:2]
    radius = math.sqrt(max(float(sol[2] + center @ center), 1e-12))
    spread = 1.4826 * float(np.median(np.abs(np.linalg.norm(xy - center, axis=1) - radius)))
    return center, radius, spread


def shape_cues(points: FloatArray, config: ShapeCategoryConfig) -> ShapeCues:
    """The cues of cleaned points (n, 3) (:func:`clean_points`: z from the belt's top), n >= 3."""
    c = config
    height = float(np.percentile(points[:, 2], 98))
    width = float(robust_extent(points[:, :2]).max())
    rim = points[points[:, 2] > height - c.rim_band_m]
    roughness, fill, rim_diameter, rectangularity, circularity = 1.0, 1.0, 0.0, 0.0, 0.0
    if len(rim) >= 8:
        center, radius, spread = circle_fit(rim[:, :2])
        roughness = spread / radius
        fill = float(np.mean(np.linalg.norm(rim[:, :2] - center, axis=1) < 0.7 * radius))
        rim_diameter = 2.0 * radius
        hull = cv2.convexHull(rim[:, :2].astype(np.float32))
        area = float(cv2.contourArea(hull))
        _, (side_a, side_b), _ = cv2.minAreaRect(hull)
        _, enclosing = cv2.minEnclosingCircle(hull)
        rectangularity = area / max(side_a * side_b, 1e-12)
        circularity = area / max(math.pi * enclosing * enclosing, 1e-12)
    cap = points[points[:, 2] > height - max(c.cap_band_fraction * height, c.rim_band_m)]
    cap_width = float(robust_extent(cap[:, :2]).max())
    return ShapeCues(
        height_m=height,
        width_m=width,
        ring_roughness=float(roughness),
        top_fill=fill,
        rim_diameter_m=rim_diameter,
        top_rectangularity=rectangularity,
        top_circularity=circularity,
        cap_width_fraction=cap_width / max(width, 1e-6),
        side_share=float(np.mean(points[:, 2] < height - c.rim_band_m)),
    )
