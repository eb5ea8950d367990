"""Reachability of grasp poses (static planning, step 3): IK on the UR5e and a coarse arm-belt check.

Every kept grasp must be IK-solvable: all UR5e branches are solved; branches whose elbow, forearm or
wrist would dip into the belt are dropped (a coarse self check on link points from FK), and so are
branches whose links (but the last wrist, inside the hand's boxes) would touch the clutter, when its
points are given; link against link is not checked. The branch closest to ``q_ref`` (the local
observation configuration) is kept. The last of the checks of
:mod:`beltgrasp.grasping.feasibility`, and the test of the local observation pose
(:mod:`beltgrasp.grasping.observation`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.grasping.static_types import StaticPlannerConfig
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.ur5e_dh import dh_frames

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def link_frames(q_rad: ArrayLike) -> FloatArray:
    """DH frames 1-6 (N, 6, 4, 4) of the nominal UR5e in the base frame for configurations (N, 6).

    Frame ``i`` (1-based) has its z along joint ``i + 1``'s axis; frame 6 is the flange. The nominal
    model is within a few millimetres of any calibrated one, far inside the links' radii.
    """
    return dh_frames(q_rad)


ARM_LINKS = ("upper_arm", "elbow", "forearm", "wrist1", "wrist2", "wrist3")
"""The arm's capsules, shoulder to flange."""

UR5E_SHOULDER_OFFSET_M = 0.138
"""The upper arm's offset from the DH line along the shoulder-lift axis (UR5e datasheet, Menagerie)."""


def link_capsules(F: FloatArray) -> dict[str, tuple[FloatArray, FloatArray]]:
    """The axis (end points (S, 3), (S, 3)) of each of :data:`ARM_LINKS`, from the DH frames
    (S, 6, 4, 4) of :func:`link_frames` (in whatever frame those are given)."""
    o = F[:, :, :3, 3]
    off = UR5E_SHOULDER_OFFSET_M * F[:, 0, :3, 2]  # along the shoulder-lift axis
    return {
        "upper_arm": (o[:, 0] + off, o[:, 1] + off),
        "elbow": (o[:, 1], o[:, 1] + off),
        "forearm": (o[:, 1], o[:, 2]),
        "wrist1": (o[:, 2], o[:, 3]),
        "wrist2": (o[:, 3], o[:, 4]),
        "wrist3": (o[:, 4], o[:, 5]),
    }


def link_points(q_rad: ArrayLike) -> FloatArray:
    """Points on the UR5e's links (N, 11, 3) in the base frame for configurations (N, 6).

    The DH frame origins 1-6 (shoulder to flange) and the midpoints of the five segments between
    them; frame 6 is the flange (agrees with :meth:`UR5eKinematics.flange_pose` for an identity base).
    """
    o = link_frames(q_rad)[:, :, :3, 3]  # (N, 6, 3)
    mids = (o[:, :-1] + o[:, 1:]) / 2.0
    return np.concatenate([o, mids], axis=1)


def _arm_hits_belt(
    q: FloatArray, kinematics: UR5eKinematics, cfg: StaticPlannerConfig, belt: BeltConfig
) -> BoolArray:
    """Mask (N,) of configurations whose elbow, forearm or wrist points dip into the belt."""
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    pts = link_points(q)[:, 1:, :]  # the shoulder sits on the base
    Tb = np.asarray(kinematics.T_world_base)
    pts = pts @ Tb[:3, :3].T + Tb[:3, 3]
    r = cfg.link_radius_m
    over_belt = np.abs(pts[..., 1] - belt.center_y_m) < belt.width_m / 2.0 + r
    low = pts[..., 2] < belt.top_z_m + r
    return np.asarray((over_belt & low).any(axis=1))


CLUTTER_LINKS = ("upper_arm", "elbow", "forearm", "wrist1", "wrist2")
"""The links checked against the clutter at a grasp: all but the last wrist, whose axis ends at the
flange, inside the hand's boxes (the hand is checked against the clutter by its own boxes)."""


def _arm_hits_clutter(
    q: FloatArray, kinematics: UR5eKinematics, cfg: StaticPlannerConfig, points_world: FloatArray
) -> BoolArray:
    """Mask (N,) of configurations one of whose :data:`CLUTTER_LINKS` comes within the link radius
    (and the collision margin) of a clutter point.

    On the usual branches every link stands well above the clutter and is culled by its box; on a
    branch with the shoulder turned back over the base, the upper arm and elbow sweep low beside the
    hand (measured on the README's demo: 7 cm from the grasped box, and a neighbouring box hit at
    127 N before the jaws closed). The points are what the caller gives: the planner's checks pass
    the neighbours within the hand's reach of the target's grasps (about 0.3 m), which holds the
    links that sweep beside the hand but not an upper arm reaching further out.
    """
    hits = np.zeros(len(q), dtype=bool)
    if len(q) == 0 or len(points_world) == 0:
        return hits
    r = cfg.link_radius_m + cfg.collision_margin_m
    lo, hi = points_world.min(axis=0) - r, points_world.max(axis=0) + r
    capsules = link_capsules(np.matmul(np.asarray(kinematics.T_world_base), link_frames(q)))
    for name in CLUTTER_LINKS:
        a, b = capsules[name]
        # Only links whose box meets the clutter's can touch it.
        near = np.flatnonzero(
            ~hits & (np.minimum(a, b) <= hi).all(axis=1) & (np.maximum(a, b) >= lo).all(axis=1)
        )
        for chunk in np.array_split(near, max(1, len(near) // 64)) if len(near) else ():
            hits[chunk] = segments_min_distance(a[chunk], b[chunk], points_world) < r
    return hits


def segments_min_distance(a: FloatArray, b: FloatArray, p: FloatArray) -> FloatArray:
    """Least distance (S,) from points to each segment a[s]-b[s] ((S, 3) each): the same points
    p (K, 3) for every segment, or their own p[s] (S, K, 3)."""
    ab = b - a
    ap = (p if p.ndim == 3 else p[None, :, :]) - a[:, None, :]  # (S, K, 3)
    u = np.clip(np.einsum("skj,sj->sk", ap, ab) / np.maximum((ab * ab).sum(axis=1), 1e-18)[:, None], 0.0, 1.0)
    d = ap - u[:, :, None] * ab[:, None, :]
    return np.asarray(np.sqrt(np.einsum("skj,skj->sk", d, d).min(axis=1)))


def solve_ik(
    T_world_tcp: FloatArray,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    config: StaticPlannerConfig | None = None,
    *,
    belt: BeltConfig,
    clutter_points_world: FloatArray | None = None,
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """IK of many TCP poses: all branches, the arm's belt check (and clutter check), the branch
    nearest ``q_ref_rad``.

    Args:
        T_world_tcp: poses (n, 4, 4).
        kinematics: the arm.
        q_ref_rad: reference configuration (6,).
        config: planner settings (the link radius).
        belt: the cell's belt (the arm's links must stay clear of it).
        clutter_points_world: points (K, 3) of the clutter the links (but the last wrist) must
            stay clear of, or None for no such check.

    Returns:
        q (n, 6) (NaN where none), reachable (n,) (some branch exists), free (n,) (some branch clears
        the belt, and the clutter when its points are given).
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
    ok = ~_arm_hits_belt(sols, kinematics, cfg, belt)
    sols, who = sols[ok], who[ok]
    if clutter_points_world is not None and len(sols):
        ok = ~_arm_hits_clutter(sols, kinematics, cfg, np.asarray(clutter_points_world, dtype=float))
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
