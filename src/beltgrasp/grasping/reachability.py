"""Reachability of grasp poses (static planning, step 3): IK on the UR5e and a coarse arm-belt check.

Every kept grasp must be IK-solvable: all UR5e branches are solved; branches whose elbow, forearm or
wrist would dip into the belt are dropped (a coarse self check on link points from FK; links
against the objects and link against link are not checked); the branch closest to ``q_ref`` (the
local observation configuration) is kept. The last of the checks of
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


def solve_ik(
    T_world_tcp: FloatArray,
    kinematics: UR5eKinematics,
    q_ref_rad: ArrayLike,
    config: StaticPlannerConfig | None = None,
    *,
    belt: BeltConfig,
) -> tuple[FloatArray, BoolArray, BoolArray]:
    """IK of many TCP poses: all branches, the arm's belt check, the branch nearest ``q_ref_rad``.

    Args:
        T_world_tcp: poses (n, 4, 4).
        kinematics: the arm.
        q_ref_rad: reference configuration (6,).
        config: planner settings (the link radius).
        belt: the cell's belt (the arm's links must stay clear of it).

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
    ok = ~_arm_hits_belt(sols, kinematics, cfg, belt)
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
