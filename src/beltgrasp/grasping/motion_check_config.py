"""Settings of the motion check (:func:`~beltgrasp.grasping.motion_check.motion_is_clear`).

In a module of their own so that the sampling (:mod:`~beltgrasp.grasping.motion_samples`) and the
check (:mod:`~beltgrasp.grasping.motion_check`) both read them without importing each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from beltgrasp.errors import ConfigError
from beltgrasp.grasping.arm_geometry import ARM_LINKS

LINK_NAMES = (*ARM_LINKS, "hand")
"""Everything :func:`~beltgrasp.grasping.motion_check.motion_is_clear` can check: the arm's capsules
and the hand."""


@dataclass(frozen=True)
class MotionCheckConfig:
    """Settings of the motion check.

    Attributes:
        max_joint_step_rad: largest change of any joint between two samples.
        max_point_step_m: largest displacement of any point of the links' segments or the hand's
            box corners between two samples (the hand's thinnest box, a finger grown by the margin,
            is 2.2 cm across).
        max_time_step_s: largest time between two samples (the points move meanwhile).
        link_radius_m: radius of the forearm's and wrists' capsules (the planner's
            :attr:`~beltgrasp.grasping.static_types.StaticPlannerConfig.link_radius_m`: the real
            links are 3.8-4 cm; the rest is margin).
        upper_arm_radius_m: radius of the upper arm's and elbow's capsules (5-5.5 cm real).
        hand_margin_m: growth of the hand's boxes against the clutter.
        target_margin_m: growth of the hand's boxes against the target: 0 for an approach, which
            brings the open jaws around it by design; more for a move to a pregrasp, which must
            stay clear of it by the prediction's error.
        belt_margin_m: the links' capsules and the hand's boxes must stay this far above the belt.
        clearance_horizon_m: clearances are exact up to this; points farther than it from every
            link may be skipped, so a motion's
            :attr:`~beltgrasp.grasping.motion_check.MotionCheck.min_clearance_m` may read inf.
        links: the links to check, from :data:`LINK_NAMES`.
        stop_at_first_hit: the samples are checked in blocks of ``block_samples``, in time order;
            stop after the block holding the first hit (a fast "no"; the clearance then covers the
            samples checked), or check them all.
        block_samples: samples per block (bounds the memory: ``block_samples`` x the points x 3).
    """

    max_joint_step_rad: float = 0.05
    max_point_step_m: float = 0.01
    max_time_step_s: float = 0.1
    link_radius_m: float = 0.045
    upper_arm_radius_m: float = 0.06
    hand_margin_m: float = 0.005
    target_margin_m: float = 0.0
    belt_margin_m: float = 0.0
    clearance_horizon_m: float = 0.05
    links: tuple[str, ...] = LINK_NAMES
    stop_at_first_hit: bool = True
    block_samples: int = 64

    def __post_init__(self) -> None:
        for name in ("max_joint_step_rad", "max_point_step_m", "max_time_step_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"{name} must be positive, got {v}")
        for name in (
            "link_radius_m",
            "upper_arm_radius_m",
            "hand_margin_m",
            "target_margin_m",
            "belt_margin_m",
            "clearance_horizon_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"{name} must be non-negative, got {v}")
        if self.block_samples < 1:
            raise ConfigError(f"block_samples must be >= 1, got {self.block_samples}")
        unknown = [n for n in self.links if n not in LINK_NAMES]
        if unknown or not self.links:
            raise ConfigError(f"links must be a non-empty subset of {LINK_NAMES}, got {self.links}")
