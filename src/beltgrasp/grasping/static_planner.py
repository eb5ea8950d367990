"""Static grasp planning at ``p_0``: feasibility, stability, priority and the grasp sequence.

The clutter, as seen in the global view, is moved along the belt so that its centre sits at ``p_0``
in front of the robot (objects keep their relative poses; their transferred grasps move with them).
For each target object its grasps are checked, all at once per object with NumPy:

1. the jaw opening fits the stroke;
2. the pregrasp (the grasp backed off along its approach) lies outside the *collision area*
   (:mod:`beltgrasp.geometry.areas`: target AABB swept backwards ∪ neighbours' AABBs swept both ways);
3. every gripper box (palm, fingers, pads at the pre-close opening), swept from the pregrasp to the
   grasp, stays above the belt (a grasp that reaches into it is first moved back along its approach
   when its contacts stay on the pads, see :func:`lift_off_belt`);
4. no observed point of the target (or sampled point of its registered model) lies in those boxes,
   and enough lie between the pads (closing region);
5. no point of a neighbour lies in those boxes inflated by a margin;
6. the pose is IK-solvable (all UR5e branches); branches whose elbow, forearm or wrist would dip
   into the belt are dropped (a coarse self check on link points from FK; links against the
   objects and link against link are not checked); the branch closest to ``q_ref`` (the local
   observation configuration) is kept.

Each test runs only on the grasps the earlier ones left, and a grasp's reason is its first failure.
Grasps whose centres lie outside the *overlap area* are checked first. The kept ones are rated by
θ, the acute angle between the jaw axis and the surface normal estimated (PCA) from the observed
cloud near each contact: θ > θ_max at a contact makes the grasp unstable (``G_u``); a contact with too
few observed points near it is unseen, which makes the grasp *potential* (used only when no stable
grasp exists). Priority (eq. 1): ``P = S_c · S_f · (|G_p| − |G_u|) / T`` over the feasible grasps found
within the time window ``T``. The top object is planned, removed from the others' neighbours, and
the rest re-rated, which gives the grasp sequence.

:func:`check_grasps_at` re-checks a planned object's grasps translated to a future clutter position
(the dynamic planner's per-step query).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.areas import AABB, AreaConfig, PlanningAreas, planning_areas
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

REJECTION_REASONS = (
    "too_wide",
    "pregrasp_in_collision_area",
    "belt_collision",
    "fingers_hit_target",
    "target_not_in_closing_region",
    "neighbour_collision",
    "ik_unreachable",
    "robot_collision",
    "not_checked_in_time_window",
)
"""Keys of :attr:`PlannedObject.rejected`, in the order the checks run."""

HOME_Q_RAD = (-math.pi / 2, -math.pi / 2, math.pi / 2, -math.pi / 2, -math.pi / 2, 0.0)

# UR5e DH parameters (the model ``ur_analytic_ik`` uses, so link points agree with its FK).
_UR5E_D = np.array([0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996])
_UR5E_A = np.array([0.0, -0.425, -0.3922, 0.0, 0.0, 0.0])
_UR5E_ALPHA = np.array([math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0])


@dataclass(frozen=True)
class StaticPlannerConfig:
    """Settings of the static planner (paper values as defaults).

    Attributes:
        time_window_s: the window ``T`` over which feasible grasps are counted, per object and round.
        theta_max_deg: largest angle between jaw axis and contact normal of a stable grasp.
        pregrasp_distance_m: back-off of the pregrasp along the approach axis.
        p0_x_m: x of ``p_0``, where the clutter's centre is assumed during planning.
        areas: extension lengths of the collision and overlap areas.
        aabb_down_to_belt: extend every AABB down to the belt top (objects rest on it; the camera
            does not see their bottoms).
        pre_close_clearance_m: extra opening on each side of the contact width before closing.
        min_closing_points: observed target points that must lie between the pads.
        collision_margin_m: inflation of the gripper boxes against the neighbours' points.
        belt_top_z_m: height of the belt surface.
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
        belt_center_y_m: y of the belt's centre line (for the arm's link check).
        belt_width_m: belt width (for the arm's link check).
        link_radius_m: radius of the forearm and wrist links in the arm's belt check.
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
    p0_x_m: float = 0.0
    areas: AreaConfig = field(default_factory=AreaConfig)
    aabb_down_to_belt: bool = True
    pre_close_clearance_m: float = 0.01
    min_closing_points: int = 3
    collision_margin_m: float = 0.005
    belt_top_z_m: float = 0.0
    belt_margin_m: float = 0.003
    lift_off_belt: bool = True
    settle_into_object: bool = True
    pad_edge_margin_m: float = 0.005
    belt_center_y_m: float = 0.5
    belt_width_m: float = 0.4
    link_radius_m: float = 0.045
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


# --- gripper geometry -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _HandBoxes:
    """The gripper boxes in the TCP frame, parametrised by the opening.

    A box's centre is ``c0 + side · (w / 2) · ŷ`` at opening ``w``; ``side`` is ±1 for the fingers
    and pads, 0 for the palm.
    """

    names: tuple[str, ...]
    c0: FloatArray  # (B, 3)
    side: FloatArray  # (B,)
    half: FloatArray  # (B, 3)
    closing_c: FloatArray  # (3,) centre of the closing region
    closing_half_xz: FloatArray  # (2,) its half sizes along x and z (y is w / 2)


def _hand_boxes(gripper: GripperSpec) -> _HandBoxes:
    boxes = gripper.collision_boxes(0.0)
    names, c0, side, half = [], [], [], []
    for b in boxes:
        names.append(b.name)
        c0.append(b.T_parent_box[:3, 3])
        side.append(1.0 if b.name.endswith("0") else -1.0 if b.name.endswith("1") else 0.0)
        half.append(b.half_extents_m)
    region = gripper.closing_region(gripper.stroke_m)
    return _HandBoxes(
        tuple(names),
        np.array(c0),
        np.array(side),
        np.array(half),
        region.T_parent_box[:3, 3].copy(),
        region.half_extents_m[[0, 2]].copy(),
    )


def _swept(
    hand: _HandBoxes, open_w: FloatArray, back_m: float, margin_m: float
) -> tuple[FloatArray, FloatArray]:
    """Box centres (n, B, 3) and half sizes (B, 3) at openings ``open_w`` (n,), swept back by ``back_m``."""
    c = np.broadcast_to(hand.c0, (len(open_w), *hand.c0.shape)).copy()
    c[:, :, 1] += hand.side[None, :] * open_w[:, None] / 2.0
    c[:, :, 2] -= back_m / 2.0
    half = hand.half + margin_m
    half = half.copy()
    half[:, 2] += back_m / 2.0
    return c, half


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def _hand_hits(
    points: FloatArray,
    T: FloatArray,
    centres: FloatArray,
    half: FloatArray,
    closing: tuple[FloatArray, FloatArray, FloatArray] | None = None,
) -> tuple[BoolArray, NDArray[np.int64]]:
    """Which grasps have a point in a gripper box, and how many points lie in the closing region.

    Args:
        points: points (m, 3), world frame.
        T: TCP poses (n, 4, 4).
        centres: box centres (n, B, 3) in each TCP frame.
        half: box half sizes (B, 3).
        closing: closing region as (centre (3,), half sizes along x and z (2,), half openings (n,)),
            or None.

    Returns:
        hit (n,) and the closing-region count (n,) (zeros when ``closing`` is None).
    """
    n, m = len(T), len(points)
    hit = np.zeros(n, dtype=bool)
    count = np.zeros(n, dtype=np.int64)
    if m == 0 or n == 0:
        return hit, count
    R, t = T[:, :3, :3], T[:, :3, 3]
    # Every point in every TCP frame, one coordinate at a time (each a single matrix product,
    # (m, n)), tested against the bound of all boxes; only the (point, grasp) pairs inside it
    # (few: the hand is small) get the per-box tests.
    lo = (centres - half[None]).min(axis=1)  # (n, 3)
    hi = (centres + half[None]).max(axis=1)
    near = np.ones((m, n), dtype=bool)
    coords = []
    for k in range(3):
        ck = points @ R[:, :, k].T
        ck -= np.einsum("nl,nl->n", t, R[:, :, k])[None, :]
        near &= ck >= lo[None, :, k]
        near &= ck <= hi[None, :, k]
        coords.append(ck)
    pj, gi = np.nonzero(near)
    if len(gi) == 0:
        return hit, count
    p = np.stack([c[pj, gi] for c in coords], axis=1)  # (K, 3)
    inside = np.all(np.abs(p[:, None, :] - centres[gi]) <= half[None], axis=2).any(axis=1)
    hit[gi[inside]] = True
    if closing is not None:
        c, hxz, hy = closing
        in_c = (
            (np.abs(p[:, 0] - c[0]) <= hxz[0])
            & (np.abs(p[:, 1] - c[1]) <= hy[gi])
            & (np.abs(p[:, 2] - c[2]) <= hxz[1])
        )
        count = np.bincount(gi[in_c], minlength=n).astype(np.int64)
    return hit, count


def _voxel_thin(points: FloatArray, voxel_m: float) -> FloatArray:
    """One point per occupied voxel (the first), order kept."""
    if voxel_m <= 0.0 or len(points) == 0:
        return points
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(idx)]


# --- robot link check -------------------------------------------------------------------------------


def link_points(q_rad: ArrayLike) -> FloatArray:
    """Points on the UR5e's links (N, 11, 3) in the base frame for configurations (N, 6).

    The DH frame origins 1-6 (shoulder to flange) and the midpoints of the five segments between
    them; frame 6 is the flange (agrees with :meth:`UR5eKinematics.flange_pose` for an identity base).
    """
    q = np.asarray(q_rad, dtype=float).reshape(-1, 6)
    N = len(q)
    T = np.broadcast_to(np.eye(4), (N, 4, 4)).copy()
    origins = []
    for i in range(6):
        ct, st = np.cos(q[:, i]), np.sin(q[:, i])
        ca, sa = math.cos(_UR5E_ALPHA[i]), math.sin(_UR5E_ALPHA[i])
        A = np.zeros((N, 4, 4))
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st * ca, st * sa, _UR5E_A[i] * ct
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st, ct * ca, -ct * sa, _UR5E_A[i] * st
        A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = sa, ca, _UR5E_D[i]
        A[:, 3, 3] = 1.0
        T = T @ A
        origins.append(T[:, :3, 3].copy())
    o = np.stack(origins, axis=1)  # (N, 6, 3)
    mids = (o[:, :-1] + o[:, 1:]) / 2.0
    return np.concatenate([o, mids], axis=1)


def _arm_hits_belt(q: FloatArray, kinematics: UR5eKinematics, cfg: StaticPlannerConfig) -> BoolArray:
    """Mask (N,) of configurations whose elbow, forearm or wrist points dip into the belt."""
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    pts = link_points(q)[:, 1:, :]  # the shoulder sits on the base
    Tb = np.asarray(kinematics.T_world_base)
    pts = pts @ Tb[:3, :3].T + Tb[:3, 3]
    r = cfg.link_radius_m
    over_belt = np.abs(pts[..., 1] - cfg.belt_center_y_m) < cfg.belt_width_m / 2.0 + r
    low = pts[..., 2] < cfg.belt_top_z_m + r
    return np.asarray((over_belt & low).any(axis=1))


def solve_ik(
    T_world_tcp: FloatArray,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    config: StaticPlannerConfig | None = None,
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """IK of many TCP poses: all branches, the arm's belt check, the branch nearest ``q_ref_rad``.

    Args:
        T_world_tcp: poses (n, 4, 4).
        kinematics: the arm.
        q_ref_rad: reference configuration (6,).
        config: planner settings (belt geometry, link radius).

    Returns:
        q (n, 6) (NaN where none), reachable (n,) (some branch exists), free (n,) (some branch clears
        the belt).
    """
    cfg = config or StaticPlannerConfig()
    ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
    n = len(T_world_tcp)
    q_out = np.full((n, 6), np.nan)
    reachable = np.zeros(n, dtype=bool)
    free = np.zeros(n, dtype=bool)
    all_sols, owner = [], []
    for i in range(n):
        s = kinematics.ik_all(T_world_tcp[i])
        if len(s):
            reachable[i] = True
            all_sols.append(s)
            owner.append(np.full(len(s), i))
    if not all_sols:
        return q_out, reachable, free
    sols = np.vstack(all_sols)
    who = np.concatenate(owner)
    ok = ~_arm_hits_belt(sols, kinematics, cfg)
    sols, who = sols[ok], who[ok]
    if len(sols) == 0:
        return q_out, reachable, free
    shifted = sols + 2 * math.pi * np.rint((ref - sols) / (2 * math.pi))
    inside = (shifted >= kinematics.lower_rad) & (shifted <= kinematics.upper_rad)
    shifted = np.where(inside, shifted, sols)
    dist = np.abs(shifted - ref).max(axis=1)
    order = np.lexsort((dist, who))  # by grasp, then by distance
    first = np.ones(len(order), dtype=bool)
    first[1:] = who[order][1:] != who[order][:-1]
    pick = order[first]
    q_out[who[pick]] = shifted[pick]
    free[who[pick]] = True
    return q_out, reachable, free


# --- stability ----------------------------------------------------------------------------------------


def contact_angles(
    grasps: GraspSet,
    observed_points: FloatArray,
    config: StaticPlannerConfig | None = None,
    tree: cKDTree | None = None,
) -> FloatArray:
    """θ (n, 2): acute angle between the jaw axis and the observed surface normal at each contact.

    The normal at a contact is the least-variance direction (PCA) of the observed points within
    ``contact_radius_m`` of it (up to 16 of them); with fewer than ``contact_min_points`` the contact
    is unseen and θ is NaN.
    """
    cfg = config or StaticPlannerConfig()
    n = len(grasps)
    if n == 0:
        return np.zeros((0, 2))
    tree = tree if tree is not None else cKDTree(observed_points)
    k = min(16, len(observed_points))
    c = grasps.contacts.reshape(-1, 3)
    dist, idx = tree.query(c, k=k, distance_upper_bound=cfg.contact_radius_m)
    dist = np.asarray(dist).reshape(len(c), k)
    idx = np.asarray(idx).reshape(len(c), k)
    valid = np.isfinite(dist)
    count = valid.sum(axis=1)
    idx = np.where(valid, idx, 0)
    nb = observed_points[idx]  # (2n, k, 3)
    w = valid[..., None].astype(float)
    mean = (nb * w).sum(axis=1) / np.maximum(count, 1)[:, None]
    d = (nb - mean[:, None, :]) * w
    cov = np.einsum("nki,nkj->nij", d, d)
    _, vecs = np.linalg.eigh(cov)
    normal = vecs[:, :, 0]  # smallest eigenvalue
    jaw = np.repeat(grasps.jaw_axes, 2, axis=0)
    cosang = np.clip(np.abs(np.sum(normal * jaw, axis=1)), 0.0, 1.0)
    theta = np.arccos(cosang)
    theta[count < cfg.contact_min_points] = np.nan
    return theta.reshape(n, 2)


def classify_stability(theta_rad: FloatArray, theta_max_rad: float) -> NDArray[np.int64]:
    """Per grasp (n,): 0 stable, 1 potential (an unseen contact, none unstable), 2 unstable."""
    unstable = np.any(theta_rad > theta_max_rad, axis=1)  # NaN compares False
    unseen = np.any(np.isnan(theta_rad), axis=1)
    return np.where(unstable, 2, np.where(unseen, 1, 0)).astype(np.int64)


# --- the feasibility check ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class _Scene:
    """What the checks of one target need, prepared once per round."""

    target_points: FloatArray  # thinned target cloud (and model points), world
    neighbour_points: FloatArray  # thinned neighbours' points, world
    areas: PlanningAreas | None


def settle_into_object(
    grasps: GraspSet, target_points_world: FloatArray, config: StaticPlannerConfig
) -> GraspSet:
    """Grasps from above (approach z < -0.7) moved down to the target's observed mid-height.

    The target stands on the belt, so its mid-height is halfway between the belt and the top of its
    observed cloud. Grasps already at or below it are left alone.
    """
    if len(grasps) == 0 or len(target_points_world) == 0:
        return grasps
    T = grasps.T_frame_grasp
    a_z = T[:, 2, 2]
    z_mid = 0.5 * (config.belt_top_z_m + float(np.max(target_points_world[:, 2])))
    drop = T[:, 2, 3] - z_mid  # height to lose
    move = (a_z < -0.7) & (drop > 0.0)
    if not move.any():
        return grasps
    s = np.where(move, drop / -a_z, 0.0)  # distance along the approach that lowers the TCP by ``drop``
    T2 = T.copy()
    T2[:, :3, 3] += s[:, None] * T[:, :3, 2]
    return GraspSet(T2, grasps.width_m, grasps.contacts, grasps.normals, grasps.quality, grasps.frame)


def lift_off_belt(
    grasps: GraspSet, gripper: GripperSpec, config: StaticPlannerConfig | None = None
) -> GraspSet:
    """The grasps, each moved back along its approach just enough for the hand to clear the belt.

    Only grasps that reach into the belt (at the pre-close opening, swept from the pregrasp) are
    moved, and only when their contacts stay at least ``pad_edge_margin_m`` inside the pads' length;
    the others are returned unchanged (the belt check then rejects them).
    """
    cfg = config or StaticPlannerConfig()
    n = len(grasps)
    if n == 0:
        return grasps
    hand = _hand_boxes(gripper)
    T = grasps.T_frame_grasp
    open_w = np.minimum(grasps.width_m + 2.0 * cfg.pre_close_clearance_m, gripper.stroke_m)
    c, h = _swept(hand, open_w, cfg.pregrasp_distance_m, 0.0)
    corners = c[:, :, None, :] + _CORNERS[None, None] * h[None, :, None, :]
    z = np.einsum("nbcj,nj->nbc", corners, T[:, 2, :3]) + T[:, 2, 3][:, None, None]
    deficit = cfg.belt_top_z_m + cfg.belt_margin_m - z.reshape(n, -1).min(axis=1)
    a_z = T[:, 2, 2]
    rise = np.where(a_z < -0.2, -a_z, np.inf)  # moving back by s raises the hand by s·|a_z|
    s = np.where(deficit > 0.0, deficit / rise + 1e-6, 0.0)
    # Contacts along the approach, in the TCP frame (0 at the pads' centre, + toward the fingertips).
    contact_z = np.einsum("nkj,nj->nk", grasps.contacts - T[:, None, :3, 3], T[:, :3, 2]).max(axis=1)
    room = gripper.pad_length_m / 2.0 - cfg.pad_edge_margin_m - contact_z
    move = (s > 0.0) & np.isfinite(s) & (s <= room)
    if not move.any():
        return grasps
    T2 = T.copy()
    T2[move, :3, 3] -= s[move, None] * T[move, :3, 2]
    return GraspSet(T2, grasps.width_m, grasps.contacts, grasps.normals, grasps.quality, grasps.frame)


def _geometric_reasons(
    grasps: GraspSet,
    scene: _Scene,
    hand: _HandBoxes,
    gripper: GripperSpec,
    cfg: StaticPlannerConfig,
) -> NDArray[np.int64]:
    """First failing check (index into REJECTION_REASONS) per grasp (n,), -1 when all pass (before IK)."""
    n = len(grasps)
    reason = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return reason

    def fail(mask: ArrayLike, name: str) -> None:
        reason[(reason < 0) & np.asarray(mask, dtype=bool)] = REJECTION_REASONS.index(name)

    fail(grasps.width_m > gripper.stroke_m, "too_wide")
    open_w = np.minimum(grasps.width_m + 2.0 * cfg.pre_close_clearance_m, gripper.stroke_m)
    T = grasps.T_frame_grasp
    d = cfg.pregrasp_distance_m
    if scene.areas is not None:
        pre = T[:, :3, 3] - d * T[:, :3, 2]
        fail(scene.areas.in_collision_area(pre), "pregrasp_in_collision_area")
    # The cheap tests first (above); then the belt, the target's points and the neighbours'
    # points, each only on the grasps still alive.
    c_t, h_t = _swept(hand, open_w, d, 0.0)
    corners = c_t[:, :, None, :] + _CORNERS[None, None] * h_t[None, :, None, :]  # (n, B, 8, 3)
    z = np.einsum("nbcj,nj->nbc", corners, T[:, 2, :3]) + T[:, 2, 3][:, None, None]
    fail(z.reshape(n, -1).min(axis=1) < cfg.belt_top_z_m + cfg.belt_margin_m, "belt_collision")
    # Target: boxes at the pre-close opening, swept from the pregrasp, no margin (the cloud is the
    # surface itself); the closing region at the same opening.
    alive = np.flatnonzero(reason < 0)
    if len(alive):
        hit_t, n_closing = _hand_hits(
            scene.target_points,
            T[alive],
            c_t[alive],
            h_t,
            (hand.closing_c, hand.closing_half_xz, open_w[alive] / 2.0),
        )
        sub = np.zeros(n, dtype=bool)
        sub[alive[hit_t]] = True
        fail(sub, "fingers_hit_target")
        sub[:] = False
        sub[alive[n_closing < cfg.min_closing_points]] = True
        fail(sub, "target_not_in_closing_region")
    alive = np.flatnonzero(reason < 0)
    if len(scene.neighbour_points) and len(alive):
        c_n, h_n = _swept(hand, open_w[alive], d, cfg.collision_margin_m)
        hit_n, _ = _hand_hits(scene.neighbour_points, T[alive], c_n, h_n)
        sub = np.zeros(n, dtype=bool)
        sub[alive[hit_n]] = True
        fail(sub, "neighbour_collision")
    return reason


def _check(
    grasps: GraspSet,
    scene: _Scene,
    hand: _HandBoxes,
    gripper: GripperSpec,
    kinematics: UR5eKinematics,
    q_ref: FloatArray,
    cfg: StaticPlannerConfig,
    ik_cache: dict[int, tuple[FloatArray, int]] | None = None,
    index: NDArray[np.int64] | None = None,
) -> GraspCheck:
    reason = _geometric_reasons(grasps, scene, hand, gripper, cfg)
    q = np.full((len(grasps), 6), np.nan)
    todo = np.flatnonzero(reason < 0)
    if len(todo):
        if ik_cache is not None and index is not None:
            missing = [i for i in todo if int(index[i]) not in ik_cache]
            if missing:
                mi = np.asarray(missing)
                qm, reach, free = solve_ik(grasps.T_frame_grasp[mi], kinematics, q_ref, cfg)
                for j, i in enumerate(mi):
                    code = (
                        -1
                        if free[j]
                        else (
                            REJECTION_REASONS.index("robot_collision")
                            if reach[j]
                            else REJECTION_REASONS.index("ik_unreachable")
                        )
                    )
                    ik_cache[int(index[i])] = (qm[j], code)
            for i in todo:
                qi, code = ik_cache[int(index[i])]
                q[i] = qi
                reason[i] = code
        else:
            qm, reach, free = solve_ik(grasps.T_frame_grasp[todo], kinematics, q_ref, cfg)
            q[todo] = qm
            reason[todo] = np.where(
                free,
                -1,
                np.where(
                    reach,
                    REJECTION_REASONS.index("robot_collision"),
                    REJECTION_REASONS.index("ik_unreachable"),
                ),
            )
    return GraspCheck(grasps, reason < 0, q, reason)


def _hand_reach_m(cfg: StaticPlannerConfig, gripper: GripperSpec = ROBOTIQ_2F140) -> float:
    """A bound on the distance from the TCP to any point of the hand swept back to the pregrasp."""
    half_w = max(
        gripper.palm_size_m[1] / 2.0,
        gripper.stroke_m / 2.0 + gripper.pad_thickness_m + gripper.finger_thickness_m,
    )
    back = gripper.flange_to_tcp_m + cfg.pregrasp_distance_m
    return float(np.sqrt(gripper.palm_size_m[0] ** 2 / 4.0 + half_w**2 + back**2)) + cfg.collision_margin_m


def _scene_for(
    target: PlanningObject,
    neighbours: Sequence[PlanningObject],
    cfg: StaticPlannerConfig,
    with_areas: bool = True,
) -> _Scene:
    down = cfg.belt_top_z_m if cfg.aabb_down_to_belt else None
    areas = (
        planning_areas(target.box(down), [o.box(down) for o in neighbours], cfg.areas) if with_areas else None
    )
    tp = _voxel_thin(target.collision_points_world, cfg.collision_voxel_m)
    nps = [_voxel_thin(o.collision_points_world, cfg.collision_voxel_m) for o in neighbours]
    npts = np.vstack(nps) if nps else np.zeros((0, 3))
    if len(npts) and len(target.grasps_world):
        # Points beyond the hand's reach from every grasp centre cannot touch it.
        reach = _hand_reach_m(cfg)
        c = target.grasps_world.centers
        box = AABB(c.min(axis=0) - reach, c.max(axis=0) + reach)
        npts = npts[box.contains(npts)]
    return _Scene(tp, npts, areas)


def check_grasps(
    grasps: GraspSet,
    target: PlanningObject,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    neighbours: Sequence[PlanningObject] = (),
    config: StaticPlannerConfig | None = None,
    gripper: GripperSpec = ROBOTIQ_2F140,
    check_areas: bool = True,
) -> GraspCheck:
    """Feasibility of grasps on ``target`` among ``neighbours``, all where they are given (vectorised).

    Runs the checks of the module docstring (1-5) on every grasp; the first failing one is the
    grasp's reason.

    Args:
        grasps: the grasps (world frame), e.g. ``target.grasps_world``.
        target: the object grasped (its points for the finger and closing-region tests).
        kinematics: the arm.
        q_ref_rad: configuration (6,) the IK branch is chosen near.
        neighbours: the other objects on the belt.
        config: planner settings.
        gripper: the hand.
        check_areas: test the pregrasp against the collision area.
    """
    cfg = config or StaticPlannerConfig()
    scene = _scene_for(target, neighbours, cfg, with_areas=check_areas)
    ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
    return _check(grasps, scene, _hand_boxes(gripper), gripper, kinematics, ref, cfg)


def check_grasps_at(
    entry: PlannedObject,
    offset_m: ArrayLike,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    neighbours: Sequence[PlanningObject] = (),
    config: StaticPlannerConfig | None = None,
    gripper: GripperSpec = ROBOTIQ_2F140,
    check_areas: bool = False,
) -> GraspCheck:
    """Re-check a planned object's usable grasps with the clutter moved from ``p_0`` by ``offset_m``.

    The target's cloud and the given neighbours (in the ``p_0`` frame, as in the plan) move by the
    same offset, so the hand-object checks are those of the plan; what changes is the IK (and the
    arm's belt check), which is what the dynamic planner queries at each future position ``p_n``.

    Args:
        entry: the object's static plan.
        offset_m: translation (3,) from ``p_0`` to the future position.
        kinematics: the arm.
        q_ref_rad: configuration (6,) the IK branch is chosen near (the current one).
        neighbours: objects still on the belt, at ``p_0`` (their points are checked against the
            swept gripper boxes).
        config: planner settings (the plan's).
        gripper: the hand.
        check_areas: also test the pregrasp against the collision area.

    Returns:
        The check of ``entry.grasps`` translated by ``offset_m``, in the same order.
    """
    d = np.asarray(offset_m, dtype=float).reshape(3)
    return check_grasps(
        entry.grasps.translated(d),
        entry.object.translated(d),
        kinematics,
        q_ref_rad,
        [o.translated(d) for o in neighbours],
        config,
        gripper,
        check_areas,
    )


# --- planning -----------------------------------------------------------------------------------------


@dataclass
class _Rating:
    """One object's evaluation in one round."""

    index: int
    P: float
    G_p: int
    G_u: int
    check_order: NDArray[np.int64]
    feasible: BoolArray  # over the object's grasps
    outside_overlap: BoolArray
    q: FloatArray
    theta: FloatArray
    klass: NDArray[np.int64]
    rejected: dict[str, int]
    seconds: float
    areas: PlanningAreas


def clutter_offset(objects: Sequence[PlanningObject], p0_x_m: float) -> FloatArray:
    """Translation (3,) along x that moves the clutter's AABB centre to ``x = p0_x_m``."""
    lo = min(float(o.box().min_m[0]) for o in objects)
    hi = max(float(o.box().max_m[0]) for o in objects)
    return np.array([p0_x_m - (lo + hi) / 2.0, 0.0, 0.0])


def _rate(
    i: int,
    objects: Sequence[PlanningObject],
    remaining: Sequence[int],
    hand: _HandBoxes,
    gripper: GripperSpec,
    kinematics: UR5eKinematics,
    q_ref: FloatArray,
    cfg: StaticPlannerConfig,
    ik_cache: dict[int, tuple[FloatArray, int]],
    trees: dict[int, cKDTree],
) -> _Rating:
    t0 = time.perf_counter()
    target = objects[i]
    scene = _scene_for(target, [objects[j] for j in remaining if j != i], cfg)
    assert scene.areas is not None
    g = target.grasps_world
    n = len(g)
    outside = ~scene.areas.in_overlap_area(g.centers) if n else np.zeros(0, dtype=bool)
    order = np.lexsort((-g.quality, ~outside)) if n else np.zeros(0, dtype=np.int64)
    feasible = np.zeros(n, dtype=bool)
    q = np.full((n, 6), np.nan)
    reason = np.full(n, REJECTION_REASONS.index("not_checked_in_time_window"), dtype=np.int64)
    for s in range(0, n, cfg.chunk):
        if time.perf_counter() - t0 > cfg.time_window_s:
            break
        idx = order[s : s + cfg.chunk]
        chk = _check(g.subset(idx), scene, hand, gripper, kinematics, q_ref, cfg, ik_cache, idx)
        feasible[idx] = chk.feasible
        q[idx] = chk.q_rad
        reason[idx] = chk.reason
    if i not in trees:
        trees[i] = cKDTree(target.points_world)
    theta = np.full((n, 2), np.nan)
    klass = np.full(n, -1, dtype=np.int64)
    if feasible.any():
        theta[feasible] = contact_angles(g.subset(feasible), target.points_world, cfg, trees[i])
        klass[feasible] = classify_stability(theta[feasible], math.radians(cfg.theta_max_deg))
    G_p = int(feasible.sum())
    G_u = int(np.sum(klass == 2))
    P = target.S_c * target.S_f * (G_p - G_u) / cfg.time_window_s
    rejected = {r: int(np.sum(reason == k)) for k, r in enumerate(REJECTION_REASONS)}
    return _Rating(
        i,
        P,
        G_p,
        G_u,
        order,
        feasible,
        outside,
        q,
        theta,
        klass,
        rejected,
        time.perf_counter() - t0,
        scene.areas,
    )


def _entry(
    r: _Rating, obj: PlanningObject, rank: int, offset: FloatArray, cfg: StaticPlannerConfig
) -> PlannedObject:
    g = obj.grasps_world
    stable = np.flatnonzero(r.klass == 0)
    potential = np.flatnonzero(r.klass == 1)

    def best_first(ix: NDArray[np.int64]) -> NDArray[np.int64]:
        return ix[np.lexsort((-g.quality[ix], ~r.outside_overlap[ix]))]

    stable, potential = best_first(stable), best_first(potential)
    if len(stable) and not cfg.keep_potential_with_stable:
        use = stable
    else:
        use = np.concatenate([stable, potential])
    use = use[: cfg.max_grasps]
    labels = tuple("stable" if r.klass[k] == 0 else "potential" for k in use)
    reason = None
    if len(use) == 0:
        if r.G_p:
            reason = f"all {r.G_p} feasible grasps are unstable (θ > {cfg.theta_max_deg:.0f}°)"
        elif len(g) == 0:
            reason = "no grasps were transferred to the object"
        else:
            top = sorted(((v, k) for k, v in r.rejected.items() if v), reverse=True)
            reason = "no feasible grasp: " + ", ".join(f"{k} {v}" for v, k in top)
    return PlannedObject(
        object=obj,
        rank=rank,
        P=float(r.P),
        G_p=r.G_p,
        G_u=r.G_u,
        n_stable=int(np.sum(r.klass == 0)),
        n_potential=int(np.sum(r.klass == 1)),
        S_c=obj.S_c,
        S_f=obj.S_f,
        grasps=g.subset(use),
        labels=labels,
        theta_rad=r.theta[use],
        q_rad=r.q[use],
        outside_overlap=r.outside_overlap[use],
        offset_m=offset.copy(),
        rejected=r.rejected,
        seconds=r.seconds,
        candidates=g,
        candidate_feasible=r.feasible,
        candidate_outside_overlap=r.outside_overlap,
        areas=r.areas,
        reason=reason,
    )


def plan_static(
    objects: Sequence[PlanningObject],
    kinematics: UR5eKinematics,
    gripper: GripperSpec = ROBOTIQ_2F140,
    config: StaticPlannerConfig | None = None,
    q_ref_rad: ArrayLike | None = None,
    local_observation: object | None = None,
) -> StaticPlan:
    """Plan the clutter at ``p_0``: usable grasps per object and the grasp sequence.

    Args:
        objects: the clutter as observed (world frame, at its observed position).
        kinematics: the arm (its ``T_flange_tcp`` must be the gripper's).
        gripper: the hand.
        config: planner settings.
        q_ref_rad: configuration (6,) to choose IK branches near (e.g. the local observation pose's);
            default ``config.q_ref_rad``, or the local observation's when given.
        local_observation: the local observation pose to record in the plan (an object with a
            ``q_rad`` attribute, see :mod:`beltgrasp.grasping.observation`), or None.

    Returns:
        The plan; objects whose grasps are all infeasible come last with a reason.

    Raises:
        InputDataError: no objects.
    """
    cfg = config or StaticPlannerConfig()
    if not objects:
        raise InputDataError("static planning needs at least one object")
    t_start = time.perf_counter()
    if q_ref_rad is None:
        q_obs = getattr(local_observation, "q_rad", None)
        q_ref_rad = q_obs if q_obs is not None else cfg.q_ref_rad
    q_ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
    offset = clutter_offset(objects, cfg.p0_x_m)
    at_p0 = [o.translated(offset) for o in objects]
    if cfg.settle_into_object:
        at_p0 = [
            replace(o, grasps_world=settle_into_object(o.grasps_world, o.points_world, cfg)) for o in at_p0
        ]
    if cfg.lift_off_belt:
        at_p0 = [replace(o, grasps_world=lift_off_belt(o.grasps_world, gripper, cfg)) for o in at_p0]
    hand = _hand_boxes(gripper)
    ik_caches: dict[int, dict[int, tuple[FloatArray, int]]] = {i: {} for i in range(len(at_p0))}
    trees: dict[int, cKDTree] = {}
    remaining = list(range(len(at_p0)))
    sequence: list[PlannedObject] = []
    seconds_setup = time.perf_counter() - t_start
    t_rounds = time.perf_counter()
    while remaining:
        ratings = [
            _rate(i, at_p0, remaining, hand, gripper, kinematics, q_ref, cfg, ik_caches[i], trees)
            for i in remaining
        ]
        usable = [r for r in ratings if np.any((r.klass == 0) | (r.klass == 1))]
        if not usable:
            # Nothing left can be grasped: these objects stay on the belt, so none is removed from
            # the others' planning; they end the sequence with their reasons.
            for r in sorted(ratings, key=lambda r: (-r.P, -r.G_p, r.index)):
                sequence.append(_entry(r, at_p0[r.index], len(sequence), offset, cfg))
            break
        best = max(usable, key=lambda r: (r.P, r.G_p, -r.index))
        sequence.append(_entry(best, at_p0[best.index], len(sequence), offset, cfg))
        log.debug(
            "planned %s: P %.3f G_p %d G_u %d (%.1f ms)",
            at_p0[best.index].name,
            best.P,
            best.G_p,
            best.G_u,
            best.seconds * 1e3,
        )
        remaining.remove(best.index)
    seconds = {
        "setup": seconds_setup,
        "rounds": time.perf_counter() - t_rounds,
        "total": time.perf_counter() - t_start,
    }
    return StaticPlan(tuple(sequence), offset, local_observation, q_ref, seconds)
