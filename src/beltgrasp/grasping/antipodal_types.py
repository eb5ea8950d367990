"""Value types of antipodal grasp pre-planning (the paper's offline step): its settings and its report.

:class:`AntipodalConfig` is shared by the facet sampling (:mod:`beltgrasp.grasping.facets`), the
planner (:mod:`beltgrasp.grasping.antipodal`) and the grasp cache, whose key hashes its fields.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from beltgrasp.grasping.grasps import GraspSet

REJECTION_REASONS = (
    "sample_near_facet_boundary",
    "contact_occluded",
    "opposite_near_facet_boundary",
    "outside_friction_cone",
    "too_narrow",
    "too_wide",
    "gripper_collision",
    "duplicate",
    "over_max_grasps",
)
"""Keys of :attr:`PlanReport.rejected`, in pipeline order (samples, then pairs, then poses)."""


@dataclass(frozen=True)
class AntipodalConfig:
    """Settings of the antipodal planner (lengths in metres, angles in degrees where named so).

    Attributes:
        facet_angle_deg: a face joins a facet if its normal is within this angle of the facet's
            area-weighted mean normal (region growing).
        facet_margin_m: contacts closer than this to a facet boundary are rejected (both contacts).
        facet_margin_fraction: on a facet too narrow for that margin (round objects), the margin is
            this fraction of the facet's size ``2 area / perimeter`` (a strip's width, a disc's radius).
        n_contact_samples: contacts sampled on the surface (area-weighted) per sampling round.
        max_sampling_rounds: sampling rounds at most; a new round runs while grasps < ``min_grasps``.
        friction_coefficient: μ of the friction cone, used when ``friction_cone_deg`` is None.
        friction_cone_deg: half-angle of the friction cone; None means ``atan(friction_coefficient)``.
        min_width_m: narrowest object the jaws are asked to hold.
        open_clearance_m: the pre-grasp opening is the contact width plus this (capped at the stroke).
        min_open_clearance_m: reject pairs whose width leaves less than this to the stroke.
        rotation_step_deg: step of the approach direction about the contact axis.
        depth_offsets_m: TCP shifts along the approach from the contacts' midpoint; positive moves the
            fingers deeper, so the contacts sit nearer the pads' roots. Each offset is one candidate.
        pad_edge_margin_m: contacts must lie at least this far inside the pad's face along its length.
        check_collisions: run the gripper-mesh collision test (off only for benchmarks' baselines).
        weight_alignment: weight of the normals' alignment with the jaw axis in the quality.
        weight_com: weight of the centre of mass's closeness to the contact axis (less gravity torque).
        weight_facet: weight of the contact facets' area relative to the pad's.
        weight_depth: weight of how far the object's surface is from the palm (room for error).
        com_scale_m: COM-to-axis distance at which the COM term has fallen to ``1/e``.
        dedup_distance_m: grasps with TCPs closer than this (at most a tenth of the object's smallest
            extent) and ...
        dedup_angle_deg: ... orientations closer than this are duplicates (the better one is kept).
        max_grasps: keep at most this many grasps (best first).
        min_grasps: fewer grasps than this is reported as a shortfall (:attr:`PlanReport.shortfall`).
        seed: seed of the sampling generator when the caller passes none.
    """

    facet_angle_deg: float = 15.0
    facet_margin_m: float = 0.003
    facet_margin_fraction: float = 0.25
    n_contact_samples: int = 600
    max_sampling_rounds: int = 6
    friction_coefficient: float = 0.5
    friction_cone_deg: float | None = None
    min_width_m: float = 0.005
    open_clearance_m: float = 0.02
    min_open_clearance_m: float = 0.006
    rotation_step_deg: float = 22.5
    depth_offsets_m: tuple[float, ...] = (0.0,)
    pad_edge_margin_m: float = 0.005
    check_collisions: bool = True
    weight_alignment: float = 0.35
    weight_com: float = 0.35
    weight_facet: float = 0.2
    weight_depth: float = 0.1
    com_scale_m: float = 0.03
    dedup_distance_m: float = 0.005
    dedup_angle_deg: float = 10.0
    max_grasps: int = 600
    min_grasps: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 < self.facet_angle_deg < 90.0:
            raise ValueError(f"facet_angle_deg must be in (0, 90), got {self.facet_angle_deg}")
        if self.n_contact_samples <= 0 or self.max_grasps <= 0:
            raise ValueError("n_contact_samples and max_grasps must be positive")
        if not 0.0 < self.rotation_step_deg <= 360.0:
            raise ValueError(f"rotation_step_deg must be in (0, 360], got {self.rotation_step_deg}")
        if self.friction_cone_deg is not None and not 0.0 < self.friction_cone_deg < 90.0:
            raise ValueError(f"friction_cone_deg must be in (0, 90), got {self.friction_cone_deg}")
        if self.friction_coefficient <= 0.0:
            raise ValueError("friction_coefficient must be positive")

    @property
    def friction_cone_rad(self) -> float:
        """Half-angle of the friction cone, radians."""
        if self.friction_cone_deg is not None:
            return math.radians(self.friction_cone_deg)
        return math.atan(self.friction_coefficient)


@dataclass(frozen=True)
class PlanReport:
    """What the planner did for one model.

    Attributes:
        model_id: the model planned.
        n_faces: triangles in the mesh.
        n_facets: facets found by the segmentation.
        n_samples: contacts sampled.
        n_pairs: contact pairs that passed the antipodal and width tests.
        n_poses_checked: gripper poses run through the collision test.
        n_grasps: grasps returned.
        rejected: count per reason (keys :data:`REJECTION_REASONS`); samples and pairs count once per
            contact pair, poses once per approach direction (covering both finger orders).
        time_s: wall time of the planning, seconds.
        stage_times_s: wall time per stage (segmentation, sampling, pairing, collision, scoring).
        shortfall: None when at least ``min_grasps`` grasps were found, else why not.
    """

    model_id: str
    n_faces: int
    n_facets: int
    n_samples: int
    n_pairs: int
    n_poses_checked: int
    n_grasps: int
    rejected: dict[str, int]
    time_s: float
    stage_times_s: dict[str, float] = field(default_factory=dict)
    shortfall: str | None = None

    def to_dict(self) -> dict[str, object]:
        """The report as JSON-able values."""
        return {
            "model_id": self.model_id,
            "n_faces": self.n_faces,
            "n_facets": self.n_facets,
            "n_samples": self.n_samples,
            "n_pairs": self.n_pairs,
            "n_poses_checked": self.n_poses_checked,
            "n_grasps": self.n_grasps,
            "rejected": dict(self.rejected),
            "time_s": self.time_s,
            "stage_times_s": dict(self.stage_times_s),
            "shortfall": self.shortfall,
        }


@dataclass(frozen=True, eq=False)
class PlanResult:
    """Grasps of one model (object frame, best first) and the planner's report."""

    grasps: GraspSet
    report: PlanReport
