"""Value types of static grasp planning (step 3 of the method): its settings, its input objects, its results.

:class:`StaticPlannerConfig` holds the planner's settings (the paper's values as defaults);
:class:`PlanningObject` is one object of the clutter as perception and matching hand it over;
:class:`GraspCheck` is the feasibility of grasps at one clutter position
(:mod:`beltgrasp.grasping.feasibility`); :class:`PlannedObject` and :class:`StaticPlan` are the
plan (:mod:`beltgrasp.grasping.static_planner`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.areas import AABB, AreaConfig, PlanningAreas
from beltgrasp.grasping.grasps import GraspSet

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

REJECTION_REASONS = (
    "too_wide",
    "pregrasp_in_collision_area",
    "belt_collision",
    "fingers_hit_target",
    "target_not_in_closing_region",
    "neighbour_collision",
    "hand_in_target_path",
    "ik_unreachable",
    "robot_collision",
    "pregrasp_unreachable",
    "not_checked_in_time_window",
)
"""Keys of :attr:`PlannedObject.rejected`, in the order the checks run."""

HOME_Q_RAD = (-math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

FROM_ABOVE_APPROACH_Z = -0.3
"""A grasp whose approach axis has a world z below this comes from above: the closed loop's hand
waits over the clutter for it (``ClosedLoopActions.backoff_m``), and ``hand_clear_of_target_path``
leaves it alone."""


@dataclass(frozen=True)
class StaticPlannerConfig:
    """Settings of the static planner (paper values as defaults).

    Attributes:
        time_window_s: the window ``T`` over which feasible grasps are counted, per object and round.
        theta_max_deg: largest angle between jaw axis and contact normal of a stable grasp.
        pregrasp_distance_m: back-off of the pregrasp along the approach axis.
        check_pregrasp_reach: a grasp whose pregrasp the arm cannot reach at all is rejected
            (``pregrasp_unreachable``). Off by default: the static planner plans later objects as
            if the earlier ones were gone, so an object whose grasps all fail this check stays in
            every later one's way, and in dense clutters nothing is planned (P3-C2-A3 at 5.5 cm/s).
        areas: extension lengths of the collision and overlap areas.
        aabb_down_to_belt: extend every AABB down to the belt top (objects rest on it; the camera
            does not see their bottoms).
        pre_close_clearance_m: extra opening on each side of the contact width before closing.
        min_closing_points: observed target points that must lie between the pads.
        collision_margin_m: inflation of the gripper boxes against the neighbours' points.
        hand_clear_of_target_path: a grasp not from above (:data:`FROM_ABOVE_APPROACH_Z`) is rejected
            (``hand_in_target_path``) when the hand, open at its pregrasp, holds a point of the
            target carried back against the motion by up to ``areas.target_backward_m``: the
            target arriving on the belt would run into the waiting hand. The paper's blue area
            tests the pregrasp's TCP point only; the palm sits a finger's length behind it. From
            above the hand waits higher instead (the closed loop's back-off). Measured before:
            a bottle on its side approached along the motion had feasible grasps at 27 of 40
            future states, and every move to them was blocked by the palm on the bottle
            (P2-C1-A1 at 5.5 cm/s), which took the whole belt; with the check, the box after it
            is the first target and is placed. Off by default: on the full 150 x 2 sweep with it
            (76695ac, CPU-timed) 291 grasps succeeded against 296 without it (addcc4b); pooled
            SR 83.6% / ER 75.3% at 5.5 cm/s and 85.0% / 80.0% at 11, against 86.3% / 73.0% and
            87.7% / 81.3%, with 28 collisions against 23. More targets were performed at 5.5
            cm/s, and more grasps collided (most of the difference: P1-C3's bottles at 11 cm/s).
        target_path_step_m: the spacing of the target's positions along that path.
        belt_margin_m: every gripper box must stay this far above the belt.
        settle_into_object: a grasp approaching from above whose TCP sits above the target's observed
            mid-height is moved down along its approach to it, so the pads cover the object's
            flanks (a reference model of another height puts the grasp too high; measured: a
            7 cm can held by the pads' lower corners dropped in transit); :func:`lift_off_belt` then
            moves it back up where the fingertips would reach the belt.
        lift_off_belt: a grasp whose fingertips would reach into the belt is moved back along its
            approach (same contacts, shallower) when its contacts then stay on the pads, at least
            ``pad_edge_margin_m`` from the pads' ends (low objects: a tuna can, a golf ball).
        pad_edge_margin_m: closest a contact may come to a pad's end after such a lift.
        link_radius_m: radius of the arm's links in its belt and clutter checks.
        links_clear_of_clutter: the IK branch of a grasp must also keep the arm's links (but the
            last wrist, inside the hand) a link radius and the collision margin off the target's and
            neighbours' points (:func:`~beltgrasp.grasping.reachability.solve_ik`); without it, a
            branch with the shoulder turned back over the base swept the upper arm into the
            neighbours (the README's demo, a neighbour hit at 127 N before the close). Off by
            default: with it, in P1-C1-A1 at 5.5 cm/s with the belt 30% faster after t_2
            (tests/pipeline/test_closed_loop.py), the second can kept only grasps whose pregrasps saw
            nothing of the clutter and was never grasped; and the full sweep with it on (e59b25f)
            gained SR in P1 but lost ER in P2, beside no baseline of the same run.
        contact_radius_m: observed points within this of a contact estimate its normal.
        contact_min_points: fewer observed points than this near a contact: the contact is unseen.
        collision_voxel_m: voxel size the clouds are thinned to for the collision tests (0: none).
        max_grasps: most grasps kept per object in the plan (counts use all found).
        chunk: grasps checked per vectorised batch (the time window is tested between batches).
        stop_when_exhausted: end an object's window as soon as all its grasps are checked (else the
            counts are still those of the full set, the window only caps).
        keep_potential_with_stable: also keep potential grasps (after the stable ones) when stable
            ones exist; the paper uses them only when none is stable.
        q_ref_rad: joint configuration the IK branch is chosen near when no observation pose is given.
    """

    time_window_s: float = 5.0
    theta_max_deg: float = 30.0
    pregrasp_distance_m: float = 0.08
    check_pregrasp_reach: bool = False
    areas: AreaConfig = field(default_factory=AreaConfig)
    aabb_down_to_belt: bool = True
    pre_close_clearance_m: float = 0.01
    min_closing_points: int = 3
    collision_margin_m: float = 0.005
    hand_clear_of_target_path: bool = False
    target_path_step_m: float = 0.02
    belt_margin_m: float = 0.003
    lift_off_belt: bool = True
    settle_into_object: bool = True
    pad_edge_margin_m: float = 0.005
    link_radius_m: float = 0.045
    links_clear_of_clutter: bool = False
    contact_radius_m: float = 0.01
    contact_min_points: int = 5
    collision_voxel_m: float = 0.008
    max_grasps: int = 50
    chunk: int = 128
    stop_when_exhausted: bool = True
    keep_potential_with_stable: bool = False
    q_ref_rad: tuple[float, ...] = HOME_Q_RAD

    def __post_init__(self) -> None:
        if self.time_window_s <= 0.0:
            raise ValueError("time_window_s must be positive")
        if not 0.0 < self.theta_max_deg < 90.0:
            raise ValueError("theta_max_deg must lie in (0, 90)")
        if self.pregrasp_distance_m < 0.0 or self.pre_close_clearance_m < 0.0:
            raise ValueError("pregrasp_distance_m and pre_close_clearance_m must be non-negative")
        if self.target_path_step_m <= 0.0:
            raise ValueError("target_path_step_m must be positive")
        if self.chunk < 1 or self.max_grasps < 1 or self.contact_min_points < 3:
            raise ValueError("chunk and max_grasps must be >= 1, contact_min_points >= 3")
        if len(self.q_ref_rad) != 6:
            raise ValueError("q_ref_rad needs 6 joint angles")


@dataclass(frozen=True, eq=False)
class PlanningObject:
    """One object of the clutter as the planner sees it (filled from perception and matching).

    Attributes:
        name: identifier for messages and the plan.
        points_world: observed cloud (n, 3), world frame.
        grasps_world: the reference model's grasps transferred to the object (world frame).
        S_c: segmentation confidence in [0, 1].
        S_f: registration fitness in [0, 1].
        normals_world: observed normals (n, 3), or None (unused by the checks; kept for callers).
        model_points_world: points (k, 3) sampled on the registered model's surface, world frame,
            or None; they join the cloud in the AABB and the collision tests (the unseen sides).
        camera_position_world: camera centre (3,) of the observation, or None.
        aabb: the AABB to use, or None to take it from the points.
    """

    name: str
    points_world: FloatArray
    grasps_world: GraspSet
    S_c: float
    S_f: float
    normals_world: FloatArray | None = None
    model_points_world: FloatArray | None = None
    camera_position_world: FloatArray | None = None
    aabb: AABB | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.points_world, dtype=float).reshape(-1, 3)
        if len(p) == 0:
            raise InputDataError(f"object '{self.name}' has an empty cloud")
        object.__setattr__(self, "points_world", p)
        if self.model_points_world is not None:
            object.__setattr__(
                self, "model_points_world", np.asarray(self.model_points_world, dtype=float).reshape(-1, 3)
            )

    @property
    def collision_points_world(self) -> FloatArray:
        """Cloud and model points (m, 3) together."""
        if self.model_points_world is None or len(self.model_points_world) == 0:
            return self.points_world
        return np.vstack([self.points_world, self.model_points_world])

    def box(self, down_to_z_m: float | None = None) -> AABB:
        """The object's AABB, optionally extended down to ``down_to_z_m``."""
        box = self.aabb if self.aabb is not None else AABB.from_points(self.collision_points_world)
        if down_to_z_m is not None and box.min_m[2] > down_to_z_m:
            lo = box.min_m.copy()
            lo[2] = down_to_z_m
            box = AABB(lo, box.max_m)
        return box

    def translated(self, offset_m: ArrayLike) -> PlanningObject:
        """The object moved by ``offset_m`` (3,) with everything it carries."""
        d = np.asarray(offset_m, dtype=float).reshape(3)
        return replace(
            self,
            points_world=self.points_world + d,
            grasps_world=self.grasps_world.translated(d),
            model_points_world=None if self.model_points_world is None else self.model_points_world + d,
            camera_position_world=None
            if self.camera_position_world is None
            else self.camera_position_world + d,
            aabb=None if self.aabb is None else self.aabb.translated(d),
        )


@dataclass(frozen=True, eq=False)
class GraspCheck:
    """Feasibility of a set of grasps at one clutter position.

    Attributes:
        grasps: the grasps checked (world frame, at that position).
        feasible: mask (n,) of the IK-solvable, collision-free grasps.
        q_rad: chosen IK solution (n, 6) per grasp, NaN where infeasible.
        reason: index into :data:`REJECTION_REASONS` per grasp (n,), -1 where feasible.
    """

    grasps: GraspSet
    feasible: BoolArray
    q_rad: FloatArray
    reason: NDArray[np.int64]

    def rejected_counts(self) -> dict[str, int]:
        """Grasps rejected per reason."""
        return {r: int(np.sum(self.reason == i)) for i, r in enumerate(REJECTION_REASONS)}


@dataclass(frozen=True, eq=False)
class PlannedObject:
    """The static plan of one object (all poses in the world frame at ``p_0``).

    Attributes:
        object: the object at ``p_0``.
        rank: position in the grasp sequence (0 first).
        P: priority (eq. 1) when it was chosen.
        G_p: feasible grasps (IK-solvable, collision-free) found within the time window.
        G_u: unstable ones among them.
        n_stable: feasible grasps with θ ≤ θ_max at both contacts.
        n_potential: feasible grasps with an unseen contact and no unstable one.
        S_c: segmentation confidence.
        S_f: registration fitness.
        grasps: usable grasps, best first: stable ones (by quality), then potential ones if no
            grasp is stable (or always, with ``keep_potential_with_stable``); at most ``max_grasps``.
        labels: "stable" or "potential" per usable grasp.
        theta_rad: θ (k, 2) at the two contacts per usable grasp, NaN where unseen.
        q_rad: chosen IK solution (k, 6) per usable grasp.
        outside_overlap: mask (k,) of usable grasps whose centres lie outside the overlap area.
        offset_m: translation (3,) from the observed pose to ``p_0``.
        rejected: grasps rejected per reason (:data:`REJECTION_REASONS`).
        seconds: checking time of the round in which the object was chosen.
        candidates: all its grasps at ``p_0`` (for pictures).
        candidate_feasible: mask over ``candidates`` of the feasible ones.
        candidate_outside_overlap: mask over ``candidates`` of centres outside the overlap area.
        areas: the collision and overlap areas of the round in which it was chosen.
        reason: why no grasp is usable, or None.
    """

    object: PlanningObject
    rank: int
    P: float
    G_p: int
    G_u: int
    n_stable: int
    n_potential: int
    S_c: float
    S_f: float
    grasps: GraspSet
    labels: tuple[str, ...]
    theta_rad: FloatArray
    q_rad: FloatArray
    outside_overlap: BoolArray
    offset_m: FloatArray
    rejected: dict[str, int]
    seconds: float
    candidates: GraspSet
    candidate_feasible: BoolArray
    candidate_outside_overlap: BoolArray
    areas: PlanningAreas
    reason: str | None = None

    @property
    def name(self) -> str:
        """The object's name."""
        return self.object.name


@dataclass(frozen=True, eq=False)
class StaticPlan:
    """The static plan of the clutter.

    Attributes:
        sequence: planned objects in grasp order (objects with no usable grasp come last).
        offset_m: translation (3,) from the observed clutter to ``p_0``.
        local_observation: the adaptive local observation pose, or None when not computed.
        q_ref_rad: configuration (6,) the IK branches were chosen near.
        seconds: time per step ("setup", "observation", "rounds", "total").
    """

    sequence: tuple[PlannedObject, ...]
    offset_m: FloatArray
    local_observation: object | None
    q_ref_rad: FloatArray
    seconds: dict[str, float]
