"""The shape classifier's settings (:mod:`beltgrasp.perception.shape_category`), one frozen dataclass."""

from __future__ import annotations

import math
from dataclasses import dataclass

from beltgrasp.errors import ConfigError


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
