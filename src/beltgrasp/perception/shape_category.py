"""An object's category from its shape alone: primitives fitted to its visible surface, then a table.

Similarity matching needs a category per object (the pre-screen ranks database models by it), and
without a detector there is only the object's shape to read it from. One RGB-D view shows an object's
upper surface and the side facing the camera; the belt plane under it is known. That is enough to tell
the paper's categories apart by their primitive and their size:

===================================  ==========================================  ========
what the view shows                  and its dimensions                          category
===================================  ==========================================  ========
an open rim: the top is a thin ring  rim 4-15 cm across, height >= 0.4 x rim     cup
and nothing high lies inside it
a body (cylinder or box fits best)   height >= 8 cm; its top 15% narrower        bottle
with a narrow cap on top             than 0.6 x the body's width
any other open top (a thick ring,    (any)                                       unknown
a bowl, a plate)
no primitive holds the points        robust residual > 6 mm (or 8% of the        unknown
                                     width), or < 80% of the points within 6 mm
an upright cylinder (closed top)     2-16 cm across, 1.5-30 cm tall              can
an upright box                       every side <= 3.5 cm                        block
an upright box                       height < 0.6 x its shorter side (flat)      box
an upright box                       shorter side < 0.6 x longer side (a slab)   box
an upright box                       otherwise (square section, chunky)          block
an ellipsoid                         axes within 0.86 of each other, <= 18 cm    ball
an ellipsoid                         otherwise, <= 18 cm                         fruit
===================================  ==========================================  ========

The rows are tried top to bottom. Between the cylinder, the box and the ellipsoid the smallest robust
residual decides; seen from straight above (no side below the top band) a top face fits a cylinder
and a box alike, and its outline decides instead (a rectangle fills its smallest box, a disc pi/4).
Sizes are the fits' and come out a few millimetres small: the segmenter erodes each mask by a pixel.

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

The fits (:mod:`beltgrasp.perception.primitive_fit`) rest every primitive on the belt; the points are
cleaned and the top's cues measured first (:mod:`beltgrasp.perception.shape_cues`).

The confidence says how clearly the deciding rule was met: the margins of the features it tested
(how far past the threshold, relative to it), the best fit's lead over the next primitive, and how
well that fit holds the points. A category below ``min_confidence`` is reported as "unknown", which
makes the pre-screen rank by shape alone rather than by a category that may be wrong.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.perception.primitive_fit import PrimitiveFit, fit_primitive
from beltgrasp.perception.shape_category_config import ShapeCategoryConfig
from beltgrasp.perception.shape_cues import ShapeCues, clean_points, shape_cues, thin

FloatArray = NDArray[np.float64]

UNKNOWN = "unknown"
"""The category when no row of the table fits."""

SHAPE_CATEGORIES = ("can", "box", "bottle", "cup", "fruit", "ball", "block")
"""The paper's categories, the ones this classifier names."""

__all__ = ["SHAPE_CATEGORIES", "UNKNOWN", "ShapeCategory", "ShapeCategoryConfig", "classify_shape"]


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
        features: the measured cues (:class:`~beltgrasp.perception.shape_cues.ShapeCues`), the fits'
            residuals and inlier shares, and the margins behind the confidence.
    """

    category: str
    confidence: float
    primitive: str
    size_m: FloatArray
    rule: str
    fits: dict[str, PrimitiveFit] = field(default_factory=dict)
    features: dict[str, float] = field(default_factory=dict)


def _margin(value: float, threshold: float, above: bool) -> float:
    """How far ``value`` is past ``threshold`` on the required side, relative to it, in [0, 1]."""
    past = (value - threshold) if above else (threshold - value)
    return float(np.clip(past / max(abs(threshold), 1e-9), 0.0, 1.0))


def _in(value: float, bounds: tuple[float, float]) -> bool:
    return bounds[0] <= value <= bounds[1]


def classify_shape(
    points_world: ArrayLike, belt_top_z_m: float, config: ShapeCategoryConfig | None = None
) -> ShapeCategory:
    """The category of an object standing on the belt, from its visible points (the module's table).

    Args:
        points_world: the object's points (n, 3) from one view, in a frame whose z is up.
        belt_top_z_m: height of the belt's top surface in that frame.
        config: thresholds.

    Returns:
        The category (or "unknown"), its confidence, the deciding primitive and its dimensions.
    """
    c = config or ShapeCategoryConfig()
    p = clean_points(points_world, belt_top_z_m, c)
    if len(p) < c.min_points:
        return ShapeCategory(UNKNOWN, 0.0, "none", np.zeros(3), "too few points", features={"points": len(p)})
    cues = shape_cues(p, c)
    features = {"points": float(len(p)), **cues.as_dict()}
    # Nothing high inside the top band: the top is open (a cup, a bowl, a ring), not a can's or box's.
    open_top = cues.top_fill < c.ring_max_fill and cues.ring_roughness < c.open_max_roughness
    if open_top and cues.ring_roughness < c.ring_max_roughness:
        cup = _cup(cues, c, features)
        if cup is not None:
            return cup
    q = thin(p, c.voxel_m, c.max_fit_points)
    fits = {k: fit_primitive(k, q, c.loss_scale_m, c.inlier_m) for k in ("cylinder", "box", "ellipsoid")}
    for k, f in fits.items():
        features.update({f"residual_{k}_m": f.residual_m, f"inliers_{k}": f.inlier_share})
    ranked = sorted(fits, key=lambda k: fits[k].residual_m)
    if cues.side_share < c.min_side_share and ranked[0] != "ellipsoid":
        rectangular = cues.top_rectangularity >= c.box_min_rectangularity
        ranked = ["box", "cylinder", "ellipsoid"] if rectangular else ["cylinder", "box", "ellipsoid"]
    best, fit = ranked[0], fits[ranked[0]]
    lead = abs(1.0 - fit.residual_m / max(fits[ranked[1]].residual_m, 1e-9))
    tolerance = max(c.max_residual_m, c.max_residual_fraction * cues.width_m)
    quality = _margin(fit.residual_m, tolerance, above=False)
    features.update(fit_lead=lead, fit_quality=quality)
    narrow_top = cues.cap_width_fraction < c.cap_max_width_fraction
    if best != "ellipsoid" and cues.height_m >= c.bottle_min_height_m and narrow_top:
        confidence = _margin(cues.cap_width_fraction, c.cap_max_width_fraction, above=False) + 0.5
        return _decided(
            "bottle", confidence, "capped body", fits["box"].size_m, "a body with a cap", fits, features, c
        )
    if open_top:
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "an open top, no cup's", fits, features)
    if fit.residual_m > tolerance or fit.inlier_share < c.min_inlier_share:
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "no primitive fits", fits, features)
    fit_confidence = min(2.0 * lead + 0.3, 0.5 * quality + 0.5)
    if best == "cylinder":
        if _in(float(fit.size_m[0]), c.can_diameter_m) and _in(float(fit.size_m[2]), c.can_height_m):
            return _decided("can", fit_confidence, best, fit.size_m, "a closed cylinder", fits, features, c)
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "a cylinder of no can's size", fits, features)
    if best == "box":
        row = _box_row(fit.size_m, c)
        if row is None:
            return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "a box too large", fits, features)
        category, rule, margin = row
        return _decided(
            category, min(fit_confidence, 2.0 * margin + 0.3), best, fit.size_m, rule, fits, features, c
        )
    if float(fit.size_m.max()) > c.round_max_diameter_m:
        return ShapeCategory(UNKNOWN, 0.0, best, fit.size_m, "a round object too large", fits, features)
    ratio = float(fit.size_m.min() / fit.size_m.max())
    features["axis_ratio"] = ratio
    if ratio >= c.sphere_min_axis_ratio:
        sphere = fit_primitive("sphere", q, c.loss_scale_m, c.inlier_m)
        fits["sphere"] = sphere
        confidence = min(fit_confidence, 4.0 * _margin(ratio, c.sphere_min_axis_ratio, above=True) + 0.3)
        return _decided("ball", confidence, "sphere", sphere.size_m, "a sphere", fits, features, c)
    confidence = min(fit_confidence, 4.0 * _margin(ratio, c.sphere_min_axis_ratio, above=False) + 0.3)
    return _decided("fruit", confidence, best, fit.size_m, "an ellipsoid", fits, features, c)


def _cup(cues: ShapeCues, c: ShapeCategoryConfig, features: dict[str, float]) -> ShapeCategory | None:
    """The cup row for a thin open rim, or None when the rim is no cup's (too shallow, too small or big)."""
    d = cues.rim_diameter_m
    if cues.height_m < c.cup_min_depth_ratio * d or not _in(d, c.cup_diameter_m):
        return None
    confidence = min(
        _margin(cues.ring_roughness, c.ring_max_roughness, above=False),
        _margin(cues.height_m, c.cup_min_depth_ratio * d, above=True) + 0.5,
    )
    size = np.array([d, d, cues.height_m])
    return _decided("cup", confidence, "open cylinder", size, "an open rim", {}, features, c)


def _box_row(size_m: FloatArray, c: ShapeCategoryConfig) -> tuple[str, str, float] | None:
    """(category, rule, margin) of an upright box of full extents (3,), or None if it is too large."""
    short, long_ = sorted(float(v) for v in size_m[:2])
    h = float(size_m[2])
    if max(long_, h) > c.box_max_side_m:
        return None
    if max(long_, h) <= c.small_block_max_m:
        return "block", "a small box", _margin(max(long_, h), c.small_block_max_m, above=False)
    if h < c.flat_box_max_height_ratio * short:
        return "box", "a flat box", _margin(h / short, c.flat_box_max_height_ratio, above=False)
    if short < c.slab_max_section_ratio * long_:
        return "box", "a slab", _margin(short / long_, c.slab_max_section_ratio, above=False)
    margin = min(
        _margin(h / short, c.flat_box_max_height_ratio, above=True),
        _margin(short / long_, c.slab_max_section_ratio, above=True),
    )
    return "block", "a chunky box", margin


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
