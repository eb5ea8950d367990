"""Where the arm takes what it holds: the configuration above the box, clear of its own load.

The carry swings the base over to the box, keeping the lifted pose's shape, then moves in joint space
to the drop pose above the box. The IK solution nearest the swung pose is the natural choice, and
usually the right one; but from a grasp on an unusual branch (the shoulder turned back over the
base, which a grasp far downstream may need) the nearest solution at the drop folds the forearm onto
the load (:mod:`~beltgrasp.grasping.load_clearance`). So each IK solution of the drop pose, with the
hand's orientation kept and with the hand levelled to point straight down, is tried in order of
joint distance, and the first whose move keeps the links' surfaces ``clearance_m`` off the load, dips
the hand at most ``MAX_DIP_M`` below the lower of its ends, and turns no joint more than
``MAX_TURN_RAD``, is taken.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import invert
from beltgrasp.grasping.load_clearance import load_clearance_m
from beltgrasp.grasping.static_types import PlannedObject
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

MAX_SAMPLE_STEP_RAD = 0.02
"""Largest joint step between two configurations looked at along a move: the upper arm's far end
(0.43 m out) moves under 1 cm between two, inside the 2 cm margin asked beyond the links' radius."""

MAX_TURN_RAD = 2.5
"""No joint turns more than this in the move to the box: a looping wrist turn flung a held can out of
the jaws (see :func:`~beltgrasp.pipeline.actions.lift_and_place`)."""

MAX_DIP_M = 0.03
"""A move may take the hand at most this far below the lower of its two ends (a joint move between
IK branches can sweep the load down into the box's wall)."""


@dataclass(frozen=True)
class DropMove:
    """The move to the drop pose that was chosen.

    Attributes:
        trajectory: the joint move.
        clearance_m: free space between the links' surfaces and the load along it (the least).
        rank: which candidate it was, counted over the poses in order and each pose's IK solutions
            nearest first (0: the first pose's nearest solution; with the hand's orientation kept
            first, the carry before the load was checked).
        clear: whether it keeps the asked clearance (False: none did; the clearest was taken).
    """

    trajectory: JointTrajectory
    clearance_m: float
    rank: int
    clear: bool


def levelled(T_world_tcp: FloatArray) -> FloatArray:
    """The pose with the hand turned to point straight down (approach along -z), its jaw axis kept
    as nearly as it can be (projected onto the horizontal)."""
    T = np.array(T_world_tcp, dtype=float)
    y = T[:3, 1].copy()
    y[2] = 0.0
    if np.linalg.norm(y) < 1e-6:  # the jaw axis was vertical: take the old approach's heading
        y = np.cross([0.0, 0.0, -1.0], T[:3, 2])
    y /= np.linalg.norm(y)
    z = np.array([0.0, 0.0, -1.0])
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    return T


def choose_drop_move(
    kinematics: UR5eKinematics,
    q_from: FloatArray,
    T_drop_candidates: Sequence[FloatArray],
    load_points_tcp: FloatArray,
    limits: JointLimits,
    link_radius_m: float,
    clearance_m: float,
) -> DropMove | None:
    """The move from ``q_from`` to the first drop configuration that keeps the load clear (see the
    module's docstring), or the clearest one when none does; None when no drop pose is reachable.

    Args:
        kinematics: the arm and its tool.
        q_from: where the carry's last move starts (6,).
        T_drop_candidates: TCP poses above the box, in order of preference.
        load_points_tcp: the held object's points (K, 3) in the TCP frame.
        limits: the carry's joint limits.
        link_radius_m: the links' radius about their axes.
        clearance_m: free space asked between the links' surfaces and the load.
    """
    start_z = float(kinematics.tcp_pose(q_from)[2, 3])
    tried: list[tuple[bool, DropMove]] = []  # (the hand stays high enough, the move)
    for T in T_drop_candidates:
        lowest_allowed = min(start_z, float(T[2, 3])) - MAX_DIP_M
        for q in kinematics.ik_all_near(T, q_from):
            turn = float(np.max(np.abs(q - q_from)))
            if turn > MAX_TURN_RAD:
                continue
            traj = plan_point_to_point(q_from, q, limits)
            n = max(2, math.ceil(turn / MAX_SAMPLE_STEP_RAD) + 1)
            qs = np.array([traj.position(t) for t in np.linspace(0.0, traj.duration_s, n)])
            free = float(load_clearance_m(qs, kinematics, load_points_tcp).min()) - link_radius_m
            high = min(float(kinematics.tcp_pose(c)[2, 3]) for c in qs) >= lowest_allowed
            move = DropMove(traj, free, len(tried), high and free >= clearance_m)
            tried.append((high, move))
            if move.clear:
                if move.rank > 0:
                    log.info(
                        "carry: the nearest drop configuration leaves %.0f mm between the arm and the "
                        "load; taking IK candidate %d (%.0f mm)",
                        1e3 * tried[0][1].clearance_m,
                        move.rank,
                        1e3 * free,
                    )
                return move
    if not tried:
        return None
    _, best = max(tried, key=lambda hm: (hm[0], hm[1].clearance_m))
    log.warning(
        "carry: no drop configuration keeps the arm %.0f mm off the load; the clearest leaves %.0f mm",
        1e3 * clearance_m,
        1e3 * best.clearance_m,
    )
    return best


MAX_LOAD_POINTS = 400
"""Points of the held object the carry checks (a cloud of thousands changes nothing at 1 cm)."""


def load_points_of(planned: PlannedObject, grasp_index: int | None) -> FloatArray | None:
    """The planned object's cloud and model points (K, 3) in the frame of its grasp ``grasp_index``
    (the TCP's frame once it holds the object), or None without a grasp.

    Both come from the plan at ``p_0``; the grasp executed later is the same grasp of the object
    moved with it, so the object's points in its frame are the same.
    """
    if grasp_index is None or not 0 <= grasp_index < len(planned.grasps.T_frame_grasp):
        return None
    points = planned.object.collision_points_world
    if len(points) > MAX_LOAD_POINTS:
        points = points[np.linspace(0, len(points) - 1, MAX_LOAD_POINTS).astype(int)]
    T_grasp_world = invert(planned.grasps.T_frame_grasp[grasp_index])
    return np.asarray(points @ T_grasp_world[:3, :3].T + T_grasp_world[:3, 3])
