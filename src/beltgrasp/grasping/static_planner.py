"""Static grasp planning at ``p_0`` (step 3 of the method): priority and the grasp sequence.

The clutter, as seen in the global view, is moved along the belt so that its centre sits at ``p_0``
in front of the robot (objects keep their relative poses; their transferred grasps move with them).
Each object's grasps are checked for feasibility (:mod:`beltgrasp.grasping.feasibility`), those whose
centres lie outside the *overlap area* first, and the feasible ones are rated for stability
(:mod:`beltgrasp.grasping.stability`). Priority (eq. 1): ``P = S_c · S_f · (|G_p| − |G_u|) / T`` over
the feasible grasps found within the time window ``T``. The top object is planned, removed from the
others' neighbours, and the rest re-rated, which gives the grasp sequence.

The value types (settings, input objects, the plan) are in :mod:`beltgrasp.grasping.static_types`.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from beltgrasp.cell import BeltConfig, Cell
from beltgrasp.errors import InputDataError
from beltgrasp.geometry.areas import PlanningAreas
from beltgrasp.grasping.feasibility import (
    HandBoxes,
    check_prepared,
    hand_boxes,
    lift_off_belt,
    scene_for,
    settle_into_object,
)
from beltgrasp.grasping.stability import classify_stability, contact_angles
from beltgrasp.grasping.static_types import (
    REJECTION_REASONS,
    PlannedObject,
    PlanningObject,
    StaticPlan,
    StaticPlannerConfig,
)
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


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
    hand: HandBoxes,
    gripper: GripperSpec,
    kinematics: UR5eKinematics,
    q_ref: FloatArray,
    cfg: StaticPlannerConfig,
    belt: BeltConfig,
    ik_cache: dict[int, tuple[FloatArray, int]],
    trees: dict[int, cKDTree],
    timer: Callable[[], float],
    check_areas: bool = True,
) -> _Rating:
    t0 = timer()
    target = objects[i]
    scene = scene_for(target, [objects[j] for j in remaining if j != i], cfg, belt)
    assert scene.areas is not None
    # The areas always order the checks (outside the overlap area first); without check_areas the
    # pregrasp is not tested against the collision area, as at Algorithm 1's future states.
    checked = scene if check_areas else replace(scene, areas=None)
    g = target.grasps_world
    n = len(g)
    outside = ~scene.areas.in_overlap_area(g.centers) if n else np.zeros(0, dtype=bool)
    order = np.lexsort((-g.quality, ~outside)) if n else np.zeros(0, dtype=np.int64)
    feasible = np.zeros(n, dtype=bool)
    q = np.full((n, 6), np.nan)
    reason = np.full(n, REJECTION_REASONS.index("not_checked_in_time_window"), dtype=np.int64)
    for s in range(0, n, cfg.chunk):
        if timer() - t0 > cfg.time_window_s:
            break
        idx = order[s : s + cfg.chunk]
        chk = check_prepared(g.subset(idx), checked, hand, gripper, kinematics, q_ref, cfg, ik_cache, idx)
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
    *,
    cell: Cell,
    timer: Callable[[], float] = time.perf_counter,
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
        cell: the cell (``p_0`` and the belt).
        timer: the seconds the window ``T`` is counted in (the world clock's compute measure, so
            that a sweep timed by CPU is not cut short by a loaded machine).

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
    offset = clutter_offset(objects, cell.p0_x_m)
    at_p0 = [o.translated(offset) for o in objects]
    if cfg.settle_into_object:
        at_p0 = [
            replace(o, grasps_world=settle_into_object(o.grasps_world, o.points_world, cell.belt))
            for o in at_p0
        ]
    if cfg.lift_off_belt:
        at_p0 = [
            replace(o, grasps_world=lift_off_belt(o.grasps_world, gripper, cell.belt, cfg)) for o in at_p0
        ]
    hand = hand_boxes(gripper)
    ik_caches: dict[int, dict[int, tuple[FloatArray, int]]] = {i: {} for i in range(len(at_p0))}
    trees: dict[int, cKDTree] = {}
    remaining = list(range(len(at_p0)))
    sequence: list[PlannedObject] = []
    seconds_setup = time.perf_counter() - t_start
    t_rounds = time.perf_counter()
    while remaining:
        ratings = [
            _rate(
                i,
                at_p0,
                remaining,
                hand,
                gripper,
                kinematics,
                q_ref,
                cfg,
                cell.belt,
                ik_caches[i],
                trees,
                timer,
            )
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
        if cfg.links_clear_of_clutter:
            # The IK branches were chosen clear of this round's neighbours, one more than the next's.
            for i in remaining:
                ik_caches[i].clear()
    seconds = {
        "setup": seconds_setup,
        "rounds": time.perf_counter() - t_rounds,
        "total": time.perf_counter() - t_start,
    }
    return StaticPlan(tuple(sequence), offset, local_observation, q_ref, seconds)


def replan_object(
    entry: PlannedObject,
    neighbours: Sequence[PlanningObject],
    kinematics: UR5eKinematics,
    gripper: GripperSpec,
    config: StaticPlannerConfig,
    q_ref_rad: ArrayLike,
    *,
    belt: BeltConfig,
    timer: Callable[[], float] = time.perf_counter,
) -> PlannedObject:
    """``entry`` planned again at ``p_0`` against ``neighbours`` (at ``p_0`` too), its rank kept.

    The sequence plans each object as if those before it had left the belt. When one of them is still
    there (no grasp of it could be executed), the later objects' usable grasps were chosen through
    it (measured: P1-C3-A6 at 5.5 cm/s, the first bottle could not be grasped at any state, and
    each of the other two bottles' 50 usable grasps then hit it at every state). Their candidates are
    rated again against the objects actually left, with the checks Algorithm 1 makes at each future
    state (:func:`~beltgrasp.grasping.feasibility.check_grasps_at`): not the collision area, which
    orders the sequence at ``p_0`` (measured: with it, P1-C5-A1's two fruits left by a first one
    never grasped kept 0 usable grasps of 14 and 22, 72 and 32 of their candidates rejected by it).
    """
    objects = [entry.object, *neighbours]
    hand = hand_boxes(gripper)
    q_ref = np.asarray(q_ref_rad, dtype=float).reshape(6)
    rating = _rate(
        0,
        objects,
        range(len(objects)),
        hand,
        gripper,
        kinematics,
        q_ref,
        config,
        belt,
        {},
        {},
        timer,
        check_areas=False,
    )
    return _entry(rating, entry.object, entry.rank, entry.offset_m, config)
