"""An object's category from its shape alone: primitives fitted to its visible surface, then a table.

(draft)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import ConfigError
from beltgrasp.perception.primitive_fit import PrimitiveFit, fit_primitive, footprint_rectangle

FloatArray = NDArray[np.float64]
UNKNOWN = "unknown"


@dataclass(frozen=True)
class ShapeCategoryConfig:
    min_height_m: float = 0.006
    max_height_m: float = 0.35
    voxel_m: float = 0.003
    max_points: int = 300
    outlier_radius_m: float = 0.01
    outlier_min_neighbours: int = 8
    min_points: int = 25
    cluster_eps_m: float = 0.01
    cluster_min_share: float = 0.25
    loss_scale_m: float = 0.003
    inlier_m: float = 0.006
    max_residual_m: float = 0.006
    max_residual_fraction: float = 0.08
    rim_band_m: float = 0.008
    hollow_drop_m: float = 0.015
    hollow_min_share: float = 0.5
    cap_band_fraction: float = 0.15
    cap_max_width_fraction: float = 0.6
    bottle_min_height_m: float = 0.08
    sphere_min_axis_ratio: float = 0.86
    flat_box_max_height_ratio: float = 0.6
    slab_max_section_ratio: float = 0.6
    small_block_max_m: float = 0.035


@dataclass(frozen=True)
class ShapeCategory:
    category: str
    confidence: float
    primitive: str
    size_m: FloatArray
    fits: dict[str, PrimitiveFit] = field(default_factory=dict)
    features: dict[str, float] = field(default_factory=dict)


def clean_points(points_world: ArrayLike, belt_top_z_m: float, config: ShapeCategoryConfig) -> FloatArray:
    c = config
    p = np.asarray(points_world, dtype=float).reshape(-1, 3).copy()
    p = p[np.all(np.isfinite(p), axis=1)]
    p[:, 2] -= belt_top_z_m
    p = p[(p[:, 2] > c.min_height_m) & (p[:, 2] < c.max_height_m)]
    if len(p) == 0:
        return p
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p))
    cloud = cloud.voxel_down_sample(c.voxel_m)
    cloud, _ = cloud.remove_radius_outlier(c.outlier_min_neighbours, c.outlier_radius_m)
    if len(cloud.points) == 0:
        return np.zeros((0, 3))
    labels = np.asarray(cloud.cluster_dbscan(c.cluster_eps_m, 4))
    if labels.max() >= 0:
        counts = np.bincount(labels[labels >= 0])
        keep = np.flatnonzero(counts >= c.cluster_min_share * counts.max())
        cloud = cloud.select_by_index(np.flatnonzero(np.isin(labels, keep)).tolist())
    voxel = c.voxel_m
    while len(cloud.points) > c.max_points:
        voxel *= math.sqrt(len(cloud.points) / c.max_points)
        cloud = cloud.voxel_down_sample(voxel)
    return np.asarray(cloud.points)


def robust_extent(xy: FloatArray, lo_pct: float = 2.0) -> FloatArray:
    """Extents (2,) of x-y points along their principal axes, between percentiles (major first)."""
    if len(xy) < 3:
        return np.zeros(2)
    centred = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    proj = centred @ vt.T
    lo, hi = np.percentile(proj, [lo_pct, 100.0 - lo_pct], axis=0)
    return np.asarray(hi - lo)


def _kasa_circle(xy: FloatArray) -> tuple[FloatArray, float, float]:
    """Algebraic circle fit: centre (2,), radius, robust radial residual."""
    a = np.column_stack([2.0 * xy, np.ones(len(xy))])
    b = np.sum(xy * xy, axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    center = sol[:2]
    r = math.sqrt(max(sol[2] + float(center @ center), 1e-12))
    resid = np.abs(np.linalg.norm(xy - center, axis=1) - r)
    return center, r, float(1.4826 * np.median(resid))


def classify_shape(
    points_world: ArrayLike, belt_top_z_m: float, config: ShapeCategoryConfig | None = None
) -> ShapeCategory:
    c = config or ShapeCategoryConfig()
    p = clean_points(points_world, belt_top_z_m, c)
    if len(p) < c.min_points:
        return ShapeCategory(UNKNOWN, 0.0, "none", np.zeros(3), features={"points": float(len(p))})
    h = float(np.percentile(p[:, 2], 98))
    features: dict[str, float] = {"points": float(len(p)), "height_m": h}
    # Hollow: a round rim at the top, and what lies inside it is well below it (a cup's inside).
    rim = p[p[:, 2] > h - max(c.rim_band_m, 0.1 * h)]
    ring, fill = 1.0, 1.0
    if len(rim) >= 8:
        center, r, rim_resid = _kasa_circle(rim[:, :2])
        ring = rim_resid / max(r, 1e-6)
        fill = float(np.mean(np.linalg.norm(rim[:, :2] - center, axis=1) < 0.7 * r))
        features.update(rim_diameter_m=2 * r)
    features.update(ring_roundness=ring, top_fill=fill)
    # Cap: the top of the object is much narrower than its body (a bottle's neck and cap).
    cap = p[p[:, 2] > h - max(c.cap_band_fraction * h, c.rim_band_m)]
    body = robust_extent(p[:, :2])
    features["cap_width_fraction"] = float(robust_extent(cap[:, :2]).max()) / max(float(body.max()), 1e-6)
    fits = {
        k: fit_primitive(k, p, c.loss_scale_m, c.inlier_m) for k in ("cylinder", "box", "sphere", "ellipsoid")
    }
    for k, f in fits.items():
        features[f"residual_{k}_m"] = f.residual_m
    size_scale = float(np.max(body))
    if ring < 0.12 and fill < 0.1:
        return ShapeCategory("cup", 1.0, "cylinder", fits["cylinder"].size_m, fits, features)
    best = min(("cylinder", "box", "ellipsoid"), key=lambda k: fits[k].residual_m)
    f = fits[best]
    if (
        best != "ellipsoid"
        and h >= c.bottle_min_height_m
        and features["cap_width_fraction"] < c.cap_max_width_fraction
    ):
        return ShapeCategory(
            "bottle", 1.0 - features["cap_width_fraction"], "box", fits["box"].size_m, fits, features
        )
    if best == "cylinder":
        return ShapeCategory("can", 1.0, best, f.size_m, fits, features)
    if best == "box":
        a, b = sorted(f.size_m[:2])
        hh = f.size_m[2]
        if max(f.size_m) <= c.small_block_max_m:
            cat = "block"
        elif hh < c.flat_box_max_height_ratio * a:
            cat = "box"
        elif a / b < c.slab_max_section_ratio:
            cat = "box"
        else:
            cat = "block"
        return ShapeCategory(cat, 1.0, best, f.size_m, fits, features)
    e = f.size_m
    ratio = float(e.min() / e.max())
    features["axis_ratio"] = ratio
    features["sphere_vs_ellipsoid"] = fits["sphere"].residual_m / max(fits["ellipsoid"].residual_m, 1e-6)
    cat = "ball" if ratio >= c.sphere_min_axis_ratio else "fruit"
    return ShapeCategory(cat, 1.0, "sphere" if cat == "ball" else "ellipsoid", f.size_m, fits, features)
