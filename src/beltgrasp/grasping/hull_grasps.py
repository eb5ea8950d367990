"""Grasps planned on what the camera saw, for an object the database references leave few grasps for.

The paper's grasps come from the reference: pre-planned on the database model and carried over by the
registration. A novel object the database has nothing like fits some reference only loosely, and the
grasps carried over can then miss it: in the real-scan P1-C2-A1, three scaled sugar boxes 4.5 cm
thin were matched to a wood block 8.5 cm square, a mustard bottle and a cracker box, whose grasps
close 8.8 cm wide; two boxes were left 2 and 4 usable grasps, none of them feasible once the belt
had moved them, and were passed over.

What the camera saw is a better model of that object than any reference: the object rests on the
belt, so its visible surface and that surface dropped straight down onto the belt enclose it, and the
convex hull of the two is a watertight solid the antipodal planner takes as it takes a model's mesh. A box's
top face outlines its whole footprint from an oblique view; a bottle's or a can's hull is its
silhouette swept down. What it cannot know: concavities (a cup is solid) and anything hidden under
an overhang, so it is the last resort, after every reference within the fit margin
(:mod:`beltgrasp.pipeline.reference_fallback`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray
from scipy.spatial import QhullError

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.grasping.antipodal import plan_antipodal_grasps
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.robot.gripper import GripperSpec

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class HullGraspConfig:
    """The observed-hull grasps of an object no reference leaves a grasp for.

    Attributes:
        enabled: plan them at all (False: such an object is passed over, as the paper's method
            does). Frozen-clock A/Bs at 86c53f7: on the 18 episodes of the last full sweeps that
            passed an object over with no usable grasp (12 real-scan, 6 built-in), 22 performed and
            19 successes of 34 targets against 18 and 18 (five grasps from hulls: three placed, one
            collision, one drop; the built-in six unchanged); on the real-scan P1-C2 (thin boxes)
            A1-A5 at both speeds, 9 performed and 7 successes of 15 against 5 and 3 (four grasps from
            hulls, all placed), P1-C3 unchanged. Not yet measured in a full sweep.
        below_usable: an object the references leave fewer usable grasps than this has its hull's
            grasps planned (and keeps them if they are more). At 5, the thin boxes above (2 and 4
            usable, none feasible once the belt moved them) are; most objects keep 50.
        min_points: an object seen by fewer points has no hull worth grasping.
        max_points: the cloud is thinned to at most this many points (evenly, by index) before the
            hull: the hull of 1000 points is as good, and the planner's time is in the grasps.
        min_height_m: an object whose seen top is less than this above the belt is too flat for the
            fingers (the planner's belt check would reject every grasp anyway).
        surface_points: points sampled on the hull that join the cloud in the collision checks (its
            unseen sides, in place of the loosely fitting reference's).
    """

    enabled: bool = True
    below_usable: int = 5
    min_points: int = 30
    max_points: int = 1000
    min_height_m: float = 0.01
    surface_points: int = 500

    def __post_init__(self) -> None:
        if self.below_usable < 1:
            raise ConfigError(f"HullGraspConfig.below_usable must be >= 1, got {self.below_usable}")
        if self.min_points < 4 or self.max_points < self.min_points:
            raise ConfigError(
                f"HullGraspConfig: need 4 <= min_points <= max_points, got {self.min_points} and "
                f"{self.max_points}"
            )
        if not (math.isfinite(self.min_height_m) and self.min_height_m >= 0.0) or self.surface_points < 0:
            raise ConfigError("HullGraspConfig: min_height_m and surface_points must be >= 0")


def observed_hull(
    points_world: NDArray[np.float64], belt_top_z_m: float, config: HullGraspConfig | None = None
) -> trimesh.Trimesh | None:
    """The convex hull of the object's seen points and their drop onto the belt (world frame), or
    None when the points are too few, too flat, or all on one plane."""
    cfg = config or HullGraspConfig()
    p = np.asarray(points_world, dtype=float).reshape(-1, 3)
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] > belt_top_z_m)]
    if len(p) < cfg.min_points or float(p[:, 2].max()) - belt_top_z_m < cfg.min_height_m:
        return None
    if len(p) > cfg.max_points:
        p = p[np.linspace(0, len(p) - 1, cfg.max_points).astype(np.int64)]
    floor = p.copy()
    floor[:, 2] = belt_top_z_m
    both = np.vstack([p, floor])
    spread = np.linalg.svd(both - both.mean(axis=0), compute_uv=False)
    if spread[-1] <= 1e-6 * spread[0]:  # all on one vertical plane: no volume to grasp across
        return None
    try:
        hull = trimesh.convex.convex_hull(both)
    except QhullError:  # degenerate all the same
        return None
    if len(hull.faces) < 4 or hull.volume <= 0.0 or not hull.is_watertight:
        return None
    return hull


def plan_hull_grasps(
    points_world: NDArray[np.float64],
    belt_top_z_m: float,
    gripper: GripperSpec,
    antipodal: AntipodalConfig,
    config: HullGraspConfig | None = None,
) -> tuple[GraspSet, trimesh.Trimesh] | None:
    """Antipodal grasps (world frame) on the object's observed hull, and the hull; None when it has
    no hull (:func:`observed_hull`) or the planner finds no grasp on it."""
    hull = observed_hull(points_world, belt_top_z_m, config)
    if hull is None:
        return None
    try:
        result = plan_antipodal_grasps(hull, gripper, antipodal)
    except InputDataError as exc:
        log.info("no grasp planned on the observed hull: %s", exc)
        return None
    if len(result.grasps) == 0:
        return None
    g = result.grasps
    return GraspSet(g.T_frame_grasp, g.width_m, g.contacts, g.normals, g.quality, frame="world"), hull
