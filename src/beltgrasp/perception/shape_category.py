"""An object's category from its shape alone: primitives fitted to its visible surface, then a table.

Similarity matching needs a category per object (the pre-screen ranks database models by it), and
without a detector there is only the object's shape to read it from. One RGB-D view shows an object's
upper surface and the side facing the camera; the belt plane under it is known. That is enough to tell
the paper's categories apart by their primitive and their size:

================================  ==========================================  ========
what the view shows               and its dimensions                          category
================================  ==========================================  ========
an open rim: the top is a ring    rim 4-15 cm across, height >= 0.4 x rim     cup
and nothing high lies inside it
a body (cylinder or box best)     height >= 8 cm; the top band (its upper      bottle
with a narrow cap on top          15%) < 0.6 x the body's width
an upright cylinder (closed top)  2-16 cm across, 1.5-30 cm tall               can
an upright box                    every side <= 3.5 cm                        block
an upright box                    height < 0.6 x its shorter side (flat)       box
an upright box                    shorter side < 0.6 x longer side (a slab)    box
an upright box                    otherwise (square section, chunky)          block
an ellipsoid                      axes within 0.86 of each other               ball
an ellipsoid                      otherwise                                    fruit
no primitive fits                 (or sizes outside every row)                unknown
================================  ==========================================  ========

Why these rows. Cups are the only open shells among the paper's categories: from above their rim is
a ring, and inside it there is either nothing seen or the inside wall and bottom, well below the rim
(bowls and plates, shallower than 0.4 x their width, are not cups). A bottle is a body with a neck and
cap: its highest 15% is the cap, 35-55% of the body's width in the YCB bottles (mustard, bleach,
Windex) and their variants; every other category's top band spans the whole top (a can's or box's top
face: 1.0; a sphere's top 15%: 0.71). Cans are the closed cylinders (YCB: 6.8-10.2 cm across, 3.4-14
cm tall; variants +-30%). Boxes and blocks are both boxes; the YCB boxes are flat (pudding, gelatin:
height 0.4 x the shorter side) or slabs (cracker, sugar: shorter side 0.44-0.52 x the longer), the
blocks chunky (foam brick: 0.98 and 0.67; wood block: square section) or small (a die, 1.7 cm). Balls
are spheres, fruit are ellipsoids with unequal axes (an apple's or orange's are within 4%, but the
variants' differ by 15% or more; a banana's or pear's by far more). The thresholds sit between those
families, and were checked on the built-in models rendered in a few poses
(``tests/perception/test_shape_category.py``) and on the 150 global views
(``benchmarks/segmentation.py``).

Colour is not used: the twin's novel objects take random hues, and a real can and cup may share one.

The fits (:mod:`beltgrasp.perception.primitive_fit`) rest every primitive on the belt. The points are
cleaned first: the belt and anything above the clutter's height are dropped, the cloud is thinned on a
voxel grid, and flying pixels (the D435's depths between an edge and what lies behind it, scattered
along the rays) go with the cells of a coarse grid that hold too few points or lie apart from the
object's largest clump.

The confidence says how clearly the deciding rule was met: the margins of the features it tested
(how far past the threshold, relative to it), the best fit's lead over the next primitive, and how
well that fit holds the points. A category below ``min_confidence`` is reported as "unknown", which
makes the pre-screen rank by shape alone rather than by a category that may be wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import open3d as o3d
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from beltgrasp.errors import ConfigError
from beltgrasp.perception.primitive_fit import PrimitiveFit, fit_primitive

FloatArray = NDArray[np.float64]

UNKNOWN = "unknown"
"""The category when no row of the table fits."""

SHAPE_CATEGORIES = ("can", "box", "bottle", "cup", "fruit", "ball", "block")
"""The paper's categories, the ones this classifier names."""


@dataclass(frozen=True)
class ShapeCategoryConfig:
    """How the visible surface is cleaned, fitted and read. Lengths in metres.

    Attributes:
        min_height_m: points this close to the belt are the belt's (or the object's lowest rim).
        max_height_m: points higher than this above the belt are not an object's.
        voxel_m: the cloud is thinned to one point per voxel of this size.
        max_points: more points than this are thinned again with a larger voxel (time).
        max_fit_points: the fits use at most this many of them (evenly spread).
        cluster_cell_m: cell of the coarse grid that flying pixels are found on.
        cluster_min_cell_points: a cell with fewer points is empty (a lone flying pixel).
        cluster_min_share: clumps of cells smaller than this share of the largest are dropped.
        min_points: fewer points than this after cleaning: "unknown".
        loss_scale_m: the fits' soft-L1 scale: about the depth noise at the global view's range
            (the D435's 0.0037 m⁻¹ · z² is 3 mm at 0.9 m).
        inlier_m: a point this close to a fitted surface holds to it.
        max_residual_m: a fit whose robust residual exceeds this (or ``max_residual_fraction`` of
            the object's width, whichever is larger) does not fit: an irregular object is "unknown".
        max_residual_fraction: see ``max_residual_m``.
        min_inlier_share: and a fit holding less than this share of the points within ``inlier_m``
            does not fit either (a lumpy object's lobes stand off any primitive; the paper's objects
            seen whole hold 0.8 or more, 0.93 or more in nine views of ten).
        rim_band_m: the top band of a can or cup is at least this thick (3 x the depth noise).
        ring_max_roughness: the top band is a ring when its points lie this close to one circle
            (robust radial spread / radius); a filled top face scores 0.25 or more, a rim below 0.1.
        ring_max_fill: and when at most this share of its points lie inside 0.7 of the radius.
        open_max_roughness: a top band with nothing inside 0.7 of its radius and its points this
            close to a circle is open (a thick ring, a bowl's rim); a can or a box is never open, a
            bottle's cap may look it (its side shows in the band).
        cup_min_depth_ratio: a cup is at least this tall for its rim's diameter (bowls are not).
        cup_diameter_m: rim diameters a cup may have.
        cap_band_fraction: the cap is the points in this top share of the height.
        cap_max_width_fraction: a cap narrower than this share of the body's width makes a bottle.
        bottle_min_height_m: bottles are at least this tall.
        can_diameter_m: diameters a can may have.
        can_height_m: heights a can may have.
        min_side_share: with less than this share of the points below the top band (the view is
            from straight above, no side shows), the top face's outline tells a cylinder from a box.
        box_min_rectangularity: that outline is a box's when its hull fills at least this share of its
            smallest rectangle (a disc fills pi/4 = 0.785, a rectangle nearly 1).
        small_block_max_m: a box with no side longer than this is a block (a die).
        flat_box_max_height_ratio: a box lower than this share of its shorter side is a flat box.
        slab_max_section_ratio: a box whose shorter side is below this share of its longer is a box.
        box_max_side_m: boxes and blocks with a longer side are "unknown".
        sphere_min_axis_ratio: an ellipsoid whose smallest axis is at least this share of its
            largest is a ball.
        round_max_diameter_m: balls and fruit larger than this are "unknown".
        min_confidence: below this confidence the category is "unknown".
    """

    min_height_m: float = 0.006
    max_height_m: float = 0.35
    voxel_m: float = 0.003
    max_points: int = 300
    max_fit_points: int = 200
    cluster_cell_m: float = 0.01
    cluster_min_cell_points: int = 3
    cluster_min_share: float = 0.25
    min_points: int = 25
    loss_scale_m: float = 0.003
    inlier_m: float = 0.006
    max_residual_m: float = 0.006
    max_residual_fraction: float = 0.08
    min_inlier_share: float = 0.8
    rim_band_m: float = 0.008
    ring_max_roughness: float = 0.12
    ring_max_fill: float = 0.1
    open_max_roughness: float = 0.25
    cup_min_depth_ratio: float = 0.4
    cup_diameter_m: tuple[float, float] = (0.04, 0.15)
    cap_band_fraction: float = 0.15
    cap_max_width_fraction: float = 0.6
    bottle_min_height_m: float = 0.08
    can_diameter_m: tuple[float, float] = (0.02, 0.16)
    can_height_m: tuple[float, float] = (0.015, 0.30)
    small_block_max_m: float = 0.035
    min_side_share: float = 0.2
    box_min_rectangularity: float = 0.86
    flat_box_max_height_ratio: float = 0.6
    slab_max_section_ratio: float = 0.6
    box_max_side_m: float = 0.30
    sphere_min_axis_ratio: float = 0.86
    round_max_diameter_m: float = 0.18
    min_confidence: float = 0.0

    def __post_init__(self) -> None:
        positive = ("voxel_m", "cluster_cell_m", "loss_scale_m", "inlier_m", "max_residual_m", "rim_band_m")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"ShapeCategoryConfig.{name} must be positive, got {value}")
        if not 0.0 <= self.min_height_m < self.max_height_m:
            raise ConfigError("ShapeCategoryConfig: need 0 <= min_height_m < max_height_m")
        if self.max_fit_points < 10 or self.min_points < 10 or self.max_points < self.max_fit_points:
            raise ConfigError(
                "ShapeCategoryConfig: min_points and max_fit_points >= 10, max_points >= max_fit_points"
            )
        for name in ("cup_diameter_m", "can_diameter_m", "can_height_m"):
            lo, hi = getattr(self, name)
            if not 0.0 <= lo < hi:
                raise ConfigError(f"ShapeCategoryConfig.{name} must be a range (low, high), got {(lo, hi)}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise ConfigError("ShapeCategoryConfig.min_confidence must be in [0, 1]")


@dataclass(frozen=True)
class ShapeCategory:
    """What the shape says an object is.

    Attributes:
        category: one of :data:`SHAPE_CATEGORIES`, or "unknown".
        confidence: how clearly the table's row was met, in [0, 1] (0 for "unknown" with no fit).
        primitive: "cylinder", "box", "sphere", "ellipsoid", "open cylinder" (a cup's rim and
            height), "capped body" (a bottle: its body's box) or "none".
        size_m: the primitive's full extents (3,): (diameter, diameter, height) for round ones,
            (x, y, z) along its axes for a box or an ellipsoid; zeros for "none".
        rule: the table's row that decided, in words.
        fits: every primitive fitted, by name.
        features: the measured cues (heights, ring roughness, cap width, residuals, ...).
    """

    category: str
    confidence: float
    primitive: str
    size_m: FloatArray
    rule: str
    fits: dict[str, PrimitiveFit] = field(default_factory=dict)
    features: dict[str, float] = field(default_factory=dict)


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
    p = _voxel_down(p, c.voxel_m)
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
    return _thin(p, c.voxel_m, c.max_points)


def _thin(points: FloatArray, voxel_m: float, max_points: int) -> FloatArray:
    """The points on ever larger voxels until at most ``max_points`` remain (a surface's point count
    falls as the voxel's area)."""
    while len(points) > max_points:
        voxel_m *= math.sqrt(len(points) / max_points)
        points = _voxel_down(points, voxel_m)
    return points


def _voxel_down(points: FloatArray, voxel_m: float) -> FloatArray:
    """One point (the mean) per occupied voxel (Open3D)."""
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    return np.asarray(cloud.voxel_down_sample(voxel_m).points)


def robust_extent(xy: FloatArray, trim_pct: float = 2.0) -> FloatArray:
    """Extents (2,) of x-y points along their principal axes between the trimmed percentiles, major first."""
    if len(xy) < 3:
        return np.zeros(2)
    centred = xy - xy.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    lo, hi = np.percentile(centred @ vt.T, [trim_pct, 100.0 - trim_pct], axis=0)
    return np.asarray(hi - lo)


def circle_fit(xy: FloatArray) -> tuple[FloatArray, float, float]:
    """Algebraic (Kåsa) circle through x-y points (n, 2): centre (2,), radius, robust radial spread."""
    a = np.column_stack([2.0 * xy, np.ones(len(xy))])
    sol, *_ = np.linalg.lstsq(a, np.sum(xy * xy, axis=1), rcond=None)
    center = sol[:2]
    radius = math.sqrt(max(float(sol[2] + center @ center), 1e-12))
    spread = 1.4826 * float(np.median(np.abs(np.linalg.norm(xy - center, axis=1) - radius)))
    return center, radius, spread


def _margin(value: float, threshold: float, above: bool) -> float:
    """How far ``value`` is past ``threshold`` on the required side, relative to it, in [0, 1]."""
    past = (value - threshold) if above else (threshold - value)
    return float(np.clip(past / max(abs(threshold), 1e-9), 0.0, 1.0))


def _in(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


def classify_shape(
    points_world: ArrayLike, belt_top_z_m: float, config: ShapeCategoryConfig | None = None
) -> ShapeCategory:
    """The category of an object standing on the belt, from its visible points (see the module's table).

    Args:
        points_world: the object's points (n, 3) from one view, in a frame whose z is up.
        belt_top_z_m: height of the belt's top surface in that frame.
        config: thresholds.

    Returns:
        The category (or "unknown"), its confidence, the deciding primitive and its dimensions.
    """
    c = config or ShapeCategoryConfig()
    p = clean_points(points_world, belt_top_z_m, c)
    features: dict[str, float] = {"points": float(len(p))}
    if len(p) < c.min_points:
        return ShapeCategory(UNKNOWN, 0.0, "none", np.zeros(3), "too few points", features=features)
    height = float(np.percentile(p[:, 2], 98))
    body = robust_extent(p[:, :2])
    features.update(height_m=height, width_m=float(body.max()))
    # The rim: is the top band a ring with nothing high inside it?
    rim = p[p[:, 2] > height - c.rim_band_m]
    roughness, fill, rim_diameter = 1.0, 1.0, 0.0
    if len(rim) >= 8:
        center, radius, spread = circle_fit(rim[:, :2])
        roughness = spread / radius
        fill = float(np.mean(np.linalg.norm(rim[:, :2] - center, axis=1) < 0.7 * radius))
        rim_diameter = 2.0 * radius
    features.update(ring_roughness=roughness, top_fill=fill, rim_diameter_m=rim_diameter)
    if len(rim) >= 8:
        hull = cv2.convexHull(rim[:, :2].astype(np.float32))
        area = float(cv2.contourArea(hull))
        (_, _), (w, l), _ = cv2.minAreaRect(hull)
        (_, _), rad = cv2.minEnclosingCircle(hull)
        features.update(
            top_rectangularity=area / max(w * l, 1e-12),
            top_circularity=area / max(math.pi * rad * rad, 1e-12),
        )
    # Nothing high inside the top band: the top is open (a cup, a bowl, a ring), not a can's or box's.
    open_top = fill < c.ring_max_fill and roughness < c.open_max_roughness
    features["open_top"] = float(open_top)
    if open_top and roughness < c.ring_max_roughness:
        size = np.array([rim_diameter, rim_diameter, height])
        deep = height >= c.cup_min_depth_ratio * rim_diameter
        if deep and _in(rim_diameter, c.cup_diameter_m):
            confidence = min(
                _margin(roughness, c.ring_max_roughness, above=False),
                _margin(height, c.cup_min_depth_ratio * rim_diameter, above=True) + 0.5,
                1.0,
            )
            return _decided("cup", confidence, "open cylinder", size, "an open rim", {}, features, c)
    # The cap: the top band of a bottle is its cap, narrower than the body.
    cap = p[p[:, 2] > height - max(c.cap_band_fraction * height, c.rim_band_m)]
    cap_fraction = float(robust_extent(cap[:, :2]).max()) / max(float(body.max()), 1e-6)
    features["cap_width_fraction"] = cap_fraction
    q = _thin(p, c.voxel_m, c.max_fit_points)
    fits = {k: fit_primitive(k, q, c.loss_scale_m, c.inlier_m) for k in ("cylinder", "box", "ellipsoid")}
    for k, f in fits.items():
        features[f"residual_{k}_m"] = f.residual_m
        features[f"p90_{k}_m"] = f.p90_m
        features[f"inliers_{k}"] = f.inlier_share
    ranked = sorted(("cylinder", "box", "ellipsoid"), key=lambda k: fits[k].residual_m)
    # Seen from straight above, a top face fits a cylinder as well as a box (no side shows which);
    # its outline does: a rectangle fills its smallest box, a disc only pi/4 of it.
    side_share = float(np.mean(p[:, 2] < height - c.rim_band_m))
    features["side_share"] = side_share
    if side_share < c.min_side_share and ranked[0] != "ellipsoid":
        rectangular = features.get("top_rectangularity", 0.0) >= c.box_min_rectangularity
        ranked = ["box", "cylinder"] if rectangular else ["cylinder", "box"]
        ranked.append("ellipsoid")
    best, fit = ranked[0], fits[ranked[0]]
    lead = abs(1.0 - fit.residual_m / max(fits[ranked[1]].residual_m, 1e-9))
    tolerance = max(c.max_residual_m, c.max_residual_fraction * float(body.max()))
    quality = _margin(fit.residual_m, tolerance, above=False)
    features.update(fit_lead=lead, fit_quality=quality)
    if best != "ellipsoid" and height >= c.bottle_min_height_m and cap_fraction < c.cap_max_width_fraction:
        confidence = _margin(cap_fraction, c.cap_max_width_fraction, above=False) + 0.5
        return _decided(
            "bottle", confidence, "capped body", fits["box"].size_m, "a body with a cap", fits, features, c
        )
    if open_top:
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "an open top, no cup's", fits, features)
    if fit.residual_m > tolerance or fit.inlier_share < c.min_inlier_share:
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "no primitive fits", fits, features)
    fit_confidence = min(2.0 * lead + 0.3, 0.5 * quality + 0.5)
    if best == "cylinder":
        d, h = float(fit.size_m[0]), float(fit.size_m[2])
        if _in(d, c.can_diameter_m) and _in(h, c.can_height_m):
            return _decided("can", fit_confidence, best, fit.size_m, "a closed cylinder", fits, features, c)
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "a cylinder of no can's size", fits, features)
    if best == "box":
        short, long_ = sorted(float(v) for v in fit.size_m[:2])
        h = float(fit.size_m[2])
        if max(long_, h) > c.box_max_side_m:
            return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "a box too large", fits, features)
        if max(long_, h) <= c.small_block_max_m:
            category, rule, margin = (
                "block",
                "a small box",
                _margin(max(long_, h), c.small_block_max_m, False),
            )
        elif h < c.flat_box_max_height_ratio * short:
            category, rule = "box", "a flat box"
            margin = _margin(h / short, c.flat_box_max_height_ratio, above=False)
        elif short < c.slab_max_section_ratio * long_:
            category, rule = "box", "a slab"
            margin = _margin(short / long_, c.slab_max_section_ratio, above=False)
        else:
            category, rule = "block", "a chunky box"
            margin = min(
                _margin(h / short, c.flat_box_max_height_ratio, above=True),
                _margin(short / long_, c.slab_max_section_ratio, above=True),
            )
        confidence = min(fit_confidence, 2.0 * margin + 0.3)
        return _decided(category, confidence, best, fit.size_m, rule, fits, features, c)
    axes = fit.size_m
    if float(axes.max()) > c.round_max_diameter_m:
        return ShapeCategory(UNKNOWN, 0.0, best, axes, "a round object too large", fits, features)
    ratio = float(axes.min() / axes.max())
    sphere = fit_primitive("sphere", q, c.loss_scale_m, c.inlier_m)
    fits["sphere"] = sphere
    sphere_excess = sphere.residual_m / max(fit.residual_m, 1e-9)
    features.update(axis_ratio=ratio, sphere_excess=sphere_excess)
    if ratio >= c.sphere_min_axis_ratio:
        confidence = min(fit_confidence, 4.0 * _margin(ratio, c.sphere_min_axis_ratio, above=True) + 0.3)
        return _decided("ball", confidence, "sphere", sphere.size_m, "a sphere", fits, features, c)
    confidence = min(fit_confidence, 4.0 * _margin(ratio, c.sphere_min_axis_ratio, above=False) + 0.3)
    return _decided("fruit", confidence, best, axes, "an ellipsoid", fits, features, c)


def _decided(
    category: str,
    confidence: float,
    primitive: str,
    size_m: FloatArray,
    rule: str,
    fits: dict[str, PrimitiveFit],
    features: dict[str, float],
    config: ShapeCategoryConfig,
) -> ShapeCategory:
    """The table's answer, or "unknown" when it is less sure than ``config.min_confidence``."""
    confidence = float(np.clip(confidence, 0.0, 1.0))
    if confidence < config.min_confidence:
        return ShapeCategory(UNKNOWN, confidence, primitive, size_m, f"{rule}, unsure", fits, features)
    return ShapeCategory(category, confidence, primitive, np.asarray(size_m), rule, fits, features)
