"""Feasibility of grasps at one clutter position (static planning, step 3): the hand against the scene.

For a target object its grasps are checked, all at once with NumPy:

1. the jaw opening fits the stroke;
2. the pregrasp (the grasp backed off along its approach) lies outside the *collision area*
   (:mod:`beltgrasp.geometry.areas`: target AABB swept backwards ∪ neighbours' AABBs swept both ways);
3. every gripper box (palm, fingers, pads at the pre-close opening), swept from the pregrasp to the
   grasp, stays above the belt (a grasp that reaches into it is first moved back along its approach
   when its contacts stay on the pads, see :func:`lift_off_belt`);
4. no observed point of the target (or sampled point of its registered model) lies in those boxes,
   and enough lie between the pads (closing region);
5. no point of a neighbour lies in those boxes inflated by a margin;
6. the pose is IK-solvable with the arm clear of the belt (:mod:`beltgrasp.grasping.reachability`),
   and (``check_pregrasp_reach``) so is its pregrasp: the robot waits there before every grasp.

Each test runs only on the grasps the earlier ones left, and a grasp's reason is its first failure
(:data:`~beltgrasp.grasping.static_types.REJECTION_REASONS`).

:func:`check_grasps_at` re-checks a planned object's grasps translated to a future clutter position
(the dynamic planner's per-step query).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.geometry.areas import AABB, PlanningAreas, planning_areas
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.reachability import solve_ik
from beltgrasp.grasping.static_types import (
    FROM_ABOVE_APPROACH_Z,
    REJECTION_REASONS,
    GraspCheck,
    PlannedObject,
    PlanningObject,
    StaticPlannerConfig,
)
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


# --- gripper geometry -------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class HandBoxes:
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


def hand_boxes(gripper: GripperSpec) -> HandBoxes:
    """The gripper's collision boxes and closing region in the TCP frame, for any opening."""
    boxes = gripper.collision_boxes(0.0)
    names, c0, side, half = [], [], [], []
    for b in boxes:
        names.append(b.name)
        c0.append(b.T_parent_box[:3, 3])
        side.append(1.0 if b.name.endswith("0") else -1.0 if b.name.endswith("1") else 0.0)
        half.append(b.half_extents_m)
    region = gripper.closing_region(gripper.stroke_m)
    return HandBoxes(
        tuple(names),
        np.array(c0),
        np.array(side),
        np.array(half),
        region.T_parent_box[:3, 3].copy(),
        region.half_extents_m[[0, 2]].copy(),
    )


def swept_boxes(
    hand: HandBoxes, open_w: FloatArray, back_m: float, margin_m: float
) -> tuple[FloatArray, FloatArray]:
    """The hand's boxes at openings ``open_w`` (n,), swept back along the approach by ``back_m``.

    Each box is grown along the TCP's z to cover its path from the pregrasp (``back_m`` behind) to
    the grasp, and on every side by ``margin_m``.

    Returns:
        Box centres (n, B, 3) in each TCP frame and half sizes (B, 3).
    """
    c = np.broadcast_to(hand.c0, (len(open_w), *hand.c0.shape)).copy()
    c[:, :, 1] += hand.side[None, :] * open_w[:, None] / 2.0
    c[:, :, 2] -= back_m / 2.0
    half = hand.half + margin_m
    half = half.copy()
    half[:, 2] += back_m / 2.0
    return c, half


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def lowest_z(T: FloatArray, centres: FloatArray, half: FloatArray) -> FloatArray:
    """Lowest world z (n,) of any box corner.

    Args:
        T: TCP poses (n, 4, 4).
        centres: box centres (n, B, 3) in each TCP frame.
        half: box half sizes (B, 3).
    """
    corners = centres[:, :, None, :] + _CORNERS[None, None] * half[None, :, None, :]  # (n, B, 8, 3)
    z = np.einsum("nbcj,nj->nbc", corners, T[:, 2, :3]) + T[:, 2, 3][:, None, None]
    return np.asarray(z.reshape(len(T), -1).min(axis=1))


def points_in_hand(
    points: FloatArray,
    T: FloatArray,
    centres: FloatArray,
    half: FloatArray,
    closing: tuple[FloatArray, FloatArray, FloatArray] | None = None,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """How many points lie in a gripper box, and how many in the closing region, per grasp.

    Args:
        points: points (m, 3), world frame.
        T: TCP poses (n, 4, 4).
        centres: box centres (n, B, 3) in each TCP frame.
        half: box half sizes (B, 3).
        closing: closing region as (centre (3,), half sizes along x and z (2,), half openings (n,)),
            in the TCP frame and inside the boxes' common bound, or None.

    Returns:
        The count of points in some box (n,) and the closing-region count (n,) (zeros when
        ``closing`` is None).
    """
    n, m = len(T), len(points)
    n_hit = np.zeros(n, dtype=np.int64)
    count = np.zeros(n, dtype=np.int64)
    if m == 0 or n == 0:
        return n_hit, count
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
        return n_hit, count
    p = np.stack([c[pj, gi] for c in coords], axis=1)  # (K, 3)
    inside = np.all(np.abs(p[:, None, :] - centres[gi]) <= half[None], axis=2).any(axis=1)
    n_hit = np.bincount(gi[inside], minlength=n).astype(np.int64)
    if closing is not None:
        c, hxz, hy = closing
        in_c = (
            (np.abs(p[:, 0] - c[0]) <= hxz[0])
            & (np.abs(p[:, 1] - c[1]) <= hy[gi])
            & (np.abs(p[:, 2] - c[2]) <= hxz[1])
        )
        count = np.bincount(gi[in_c], minlength=n).astype(np.int64)
    return n_hit, count


def _hand_hits(
    points: FloatArray,
    T: FloatArray,
    centres: FloatArray,
    half: FloatArray,
    closing: tuple[FloatArray, FloatArray, FloatArray] | None = None,
) -> tuple[BoolArray, NDArray[np.int64]]:
    """Which grasps have a point in a gripper box (n,), and the closing-region count (n,)."""
    n_hit, count = points_in_hand(points, T, centres, half, closing)
    return n_hit > 0, count


def _voxel_thin(points: FloatArray, voxel_m: float) -> FloatArray:
    """One point per occupied voxel (the first), order kept."""
    if voxel_m <= 0.0 or len(points) == 0:
        return points
    keys = np.floor(points / voxel_m).astype(np.int64)
    _, idx = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(idx)]


# --- the feasibility check ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class CheckScene:
    """What the checks of one target need, prepared once per round."""

    target_points: FloatArray  # thinned target cloud (and model points), world
    neighbour_points: FloatArray  # thinned neighbours' points, world
    areas: PlanningAreas | None
    belt: BeltConfig  # the cell's belt


def settle_into_object(grasps: GraspSet, target_points_world: FloatArray, belt: BeltConfig) -> GraspSet:
    """Grasps from above (approach z < -0.7) moved down to the target's observed mid-height.

    The target stands on the belt, so its mid-height is halfway between the belt and the top of its
    observed cloud. Grasps already at or below it are left alone.
    """
    if len(grasps) == 0 or len(target_points_world) == 0:
        return grasps
    T = grasps.T_frame_grasp
    a_z = T[:, 2, 2]
    z_mid = 0.5 * (belt.top_z_m + float(np.max(target_points_world[:, 2])))
    drop = T[:, 2, 3] - z_mid  # height to lose
    move = (a_z < -0.7) & (drop > 0.0)
    if not move.any():
        return grasps
    s = np.zeros(len(T))  # distance along the approach that lowers the TCP by ``drop``
    s[move] = drop[move] / -a_z[move]
    T2 = T.copy()
    T2[:, :3, 3] += s[:, None] * T[:, :3, 2]
    return GraspSet(T2, grasps.width_m, grasps.contacts, grasps.normals, grasps.quality, grasps.frame)


def lift_off_belt(
    grasps: GraspSet, gripper: GripperSpec, belt: BeltConfig, config: StaticPlannerConfig | None = None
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
    hand = hand_boxes(gripper)
    T = grasps.T_frame_grasp
    open_w = np.minimum(grasps.width_m + 2.0 * cfg.pre_close_clearance_m, gripper.stroke_m)
    c, h = swept_boxes(hand, open_w, cfg.pregrasp_distance_m, 0.0)
    deficit = belt.top_z_m + cfg.belt_margin_m - lowest_z(T, c, h)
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


def geometric_reasons(
    grasps: GraspSet,
    scene: CheckScene,
    hand: HandBoxes,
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
    c_t, h_t = swept_boxes(hand, open_w, d, 0.0)
    fail(lowest_z(T, c_t, h_t) < scene.belt.top_z_m + cfg.belt_margin_m, "belt_collision")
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
        c_n, h_n = swept_boxes(hand, open_w[alive], d, cfg.collision_margin_m)
        hit_n, _ = _hand_hits(scene.neighbour_points, T[alive], c_n, h_n)
        sub = np.zeros(n, dtype=bool)
        sub[alive[hit_n]] = True
        fail(sub, "neighbour_collision")
    alive = np.flatnonzero((reason < 0) & (T[:, 2, 2] > FROM_ABOVE_APPROACH_Z))
    if cfg.hand_clear_of_target_path and len(alive) and len(scene.target_points):
        sub = np.zeros(n, dtype=bool)
        sub[alive[_hand_in_target_path(scene.target_points, T[alive], open_w[alive], hand, d, cfg)]] = True
        fail(sub, "hand_in_target_path")
    return reason


def _hand_in_target_path(
    target_points: FloatArray,
    T: FloatArray,
    open_w: FloatArray,
    hand: HandBoxes,
    pregrasp_m: float,
    cfg: StaticPlannerConfig,
) -> BoolArray:
    """Which grasps (n,) have the hand, open at the pregrasp, in the way of the target arriving: its
    points carried back against the motion by one step up to the blue area's length (the step at 0
    is the approach itself, which the sweep to the grasp already checks)."""
    steps = np.arange(cfg.target_path_step_m, cfg.areas.target_backward_m + 1e-9, cfg.target_path_step_m)
    if steps.size == 0:
        return np.zeros(len(T), dtype=bool)
    u = np.asarray(cfg.areas.motion_dir, dtype=float)
    u = u / np.linalg.norm(u)
    path = (target_points[None, :, :] - steps[:, None, None] * u).reshape(-1, 3)
    T_pre = T.copy()
    T_pre[:, :3, 3] -= pregrasp_m * T[:, :3, 2]
    c, h = swept_boxes(hand, open_w, 0.0, 0.0)
    hit, _ = _hand_hits(path, T_pre, c, h)
    return hit


def check_prepared(
    grasps: GraspSet,
    scene: CheckScene,
    hand: HandBoxes,
    gripper: GripperSpec,
    kinematics: UR5eKinematics,
    q_ref: FloatArray,
    cfg: StaticPlannerConfig,
    ik_cache: dict[int, tuple[FloatArray, int]] | None = None,
    index: NDArray[np.int64] | None = None,
) -> GraspCheck:
    """All checks (1-6) of grasps (n) against a prepared scene; IK results shared through ``ik_cache``.

    Args:
        grasps: the grasps (world frame).
        scene: the target's and neighbours' points and the areas (:func:`scene_for`).
        hand: the gripper boxes (:func:`hand_boxes`).
        gripper: the hand.
        kinematics: the arm.
        q_ref: configuration (6,) the IK branch is chosen near.
        cfg: planner settings.
        ik_cache: IK result (q (6,), reason code) per grasp index, filled as grasps are solved; or None.
            With ``cfg.links_clear_of_clutter`` the results hold for this scene's clutter only: the
            caller empties the cache when the neighbours change.
        index: each grasp's index (n,) into the object's grasps (the cache's key); with ``ik_cache``.
    """
    reason = geometric_reasons(grasps, scene, hand, gripper, cfg)
    q = np.full((len(grasps), 6), np.nan)
    todo = np.flatnonzero(reason < 0)
    clutter = np.vstack([scene.target_points, scene.neighbour_points]) if cfg.links_clear_of_clutter else None

    def solve(rows: NDArray[np.int64]) -> tuple[FloatArray, NDArray[np.int64]]:
        """The chosen branch and the reason code of the grasps ``rows``."""
        T = grasps.T_frame_grasp[rows]
        qm, reach, free = solve_ik(T, kinematics, q_ref, cfg, belt=scene.belt, clutter_points_world=clutter)
        codes = _ik_codes(reach, free)
        _pregrasp_reach(T, qm, codes, kinematics, cfg)
        return qm, codes

    if len(todo):
        if ik_cache is not None and index is not None:
            missing = np.asarray([i for i in todo if int(index[i]) not in ik_cache], dtype=np.int64)
            if len(missing):
                qm, codes = solve(missing)
                for j, i in enumerate(missing):
                    ik_cache[int(index[i])] = (qm[j], int(codes[j]))
            for i in todo:
                qi, code = ik_cache[int(index[i])]
                q[i] = qi
                reason[i] = code
        else:
            q[todo], reason[todo] = solve(todo)
    return GraspCheck(grasps, reason < 0, q, reason)


def _ik_codes(reach: NDArray[np.bool_], free: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Reason codes (n,) from the IK: -1 where a branch clears the belt (and the clutter, when
    checked), ``robot_collision`` where every branch hits one, ``ik_unreachable`` where there is none."""
    blocked = np.where(
        reach, REJECTION_REASONS.index("robot_collision"), REJECTION_REASONS.index("ik_unreachable")
    )
    return np.where(free, -1, blocked).astype(np.int64)


def _pregrasp_reach(
    T_world_grasp: FloatArray,
    q_rad: FloatArray,
    codes: NDArray[np.int64],
    kinematics: UR5eKinematics,
    cfg: StaticPlannerConfig,
) -> None:
    """Mark (in ``codes``, in place) the reachable grasps whose pregrasp, backed off by
    ``pregrasp_distance_m`` along the approach, the arm cannot reach at all.

    The robot waits at the pregrasp before every grasp, so such a grasp is never executed. Measured
    (P2-C3-A6): a block's 30 usable grasps all came over it from the belt's far side, towards the
    base; their pregrasps lay 0.77 m out, beyond the reach, and the object that led the sequence was
    never grasped at any speed.
    """
    if not cfg.check_pregrasp_reach:
        return
    for j in np.flatnonzero(codes < 0):
        T_pre = np.array(T_world_grasp[j], dtype=float)
        T_pre[:3, 3] -= cfg.pregrasp_distance_m * T_pre[:3, 2]
        if kinematics.ik_nearest(T_pre, q_rad[j]) is None:
            codes[j] = REJECTION_REASONS.index("pregrasp_unreachable")


def _hand_reach_m(cfg: StaticPlannerConfig, gripper: GripperSpec = ROBOTIQ_2F140) -> float:
    """A bound on the distance from the TCP to any point of the hand swept back to the pregrasp."""
    half_w = max(
        gripper.palm_size_m[1] / 2.0,
        gripper.stroke_m / 2.0 + gripper.pad_thickness_m + gripper.finger_thickness_m,
    )
    back = gripper.flange_to_tcp_m + cfg.pregrasp_distance_m
    return float(np.sqrt(gripper.palm_size_m[0] ** 2 / 4.0 + half_w**2 + back**2)) + cfg.collision_margin_m


def scene_for(
    target: PlanningObject,
    neighbours: Sequence[PlanningObject],
    cfg: StaticPlannerConfig,
    belt: BeltConfig,
    with_areas: bool = True,
) -> CheckScene:
    """The scene of ``target``'s checks: thinned clouds, neighbours' points near its grasps, the areas."""
    down = belt.top_z_m if cfg.aabb_down_to_belt else None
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
    return CheckScene(tp, npts, areas, belt)


def check_grasps(
    grasps: GraspSet,
    target: PlanningObject,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    neighbours: Sequence[PlanningObject] = (),
    config: StaticPlannerConfig | None = None,
    gripper: GripperSpec = ROBOTIQ_2F140,
    check_areas: bool = True,
    *,
    belt: BeltConfig,
) -> GraspCheck:
    """Feasibility of grasps on ``target`` among ``neighbours``, all where they are given (vectorised).

    Runs the checks of the module docstring (1-6) on every grasp; the first failing one is the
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
        belt: the cell's belt.
    """
    cfg = config or StaticPlannerConfig()
    scene = scene_for(target, neighbours, cfg, belt, with_areas=check_areas)
    ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
    return check_prepared(grasps, scene, hand_boxes(gripper), gripper, kinematics, ref, cfg)


def check_grasps_at(
    entry: PlannedObject,
    offset_m: ArrayLike,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    neighbours: Sequence[PlanningObject] = (),
    config: StaticPlannerConfig | None = None,
    gripper: GripperSpec = ROBOTIQ_2F140,
    check_areas: bool = False,
    *,
    belt: BeltConfig,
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
        belt: the cell's belt.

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
        belt=belt,
    )
