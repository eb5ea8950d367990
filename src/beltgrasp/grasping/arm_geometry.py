"""The UR5e's links as capsules and the hand as boxes, at many joint configurations at once.

The geometry :func:`~beltgrasp.grasping.motion_check.motion_is_clear` tests against the clutter,
kept apart from the check so that the sampling (:mod:`~beltgrasp.grasping.motion_samples`) can
measure how far the links and the hand move between two samples. The capsules follow the UR5e's DH
frames (:func:`~beltgrasp.grasping.reachability.link_frames`); the hand is the gripper's boxes
(:func:`~beltgrasp.grasping.feasibility.hand_boxes`) at one opening, plus any boxes mounted on the
flange. The distance functions measure points against a capsule's axis and against the hand's boxes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.grasping.feasibility import hand_boxes, swept_boxes
from beltgrasp.grasping.reachability import ARM_LINKS as ARM_LINKS  # re-exported: defined in reachability
from beltgrasp.grasping.reachability import link_capsules, link_frames
from beltgrasp.robot.gripper import Box, GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


def arm_capsules(q_rad: ArrayLike, kinematics: UR5eKinematics) -> dict[str, tuple[FloatArray, FloatArray]]:
    """The arm's capsule axes at configurations (S, 6): each link's end points (S, 3) and (S, 3), world.

    Args:
        q_rad: joint configurations (S, 6).
        kinematics: the arm (its base pose).

    Returns:
        The segment of each of :data:`ARM_LINKS`.
    """
    F = _world_frames(q_rad, kinematics)
    return link_capsules(F)


def arm_capsules_and_flange(
    q_rad: ArrayLike, kinematics: UR5eKinematics
) -> tuple[dict[str, tuple[FloatArray, FloatArray]], FloatArray]:
    """The arm's capsule axes (as :func:`arm_capsules`) and the flange poses (S, 4, 4), world."""
    F = _world_frames(q_rad, kinematics)
    return link_capsules(F), np.asarray(F[:, 5])


def _world_frames(q_rad: ArrayLike, kinematics: UR5eKinematics) -> FloatArray:
    F = link_frames(q_rad)  # (S, 6, 4, 4) in the base frame
    return np.asarray(np.matmul(kinematics.T_world_base, F))


@dataclass(frozen=True, eq=False)
class Hand:
    """The hand's boxes in the TCP frame at one opening (axis-aligned there)."""

    names: tuple[str, ...]
    centres: FloatArray  # (B, 3)
    half: FloatArray  # (B, 3)
    T_flange_tcp: FloatArray  # (4, 4)


def hand_at_width(gripper: GripperSpec, width_m: float, flange_boxes: Sequence[Box]) -> Hand:
    """The hand at opening ``width_m``: the gripper's boxes plus ``flange_boxes`` (flange frame)."""
    hb = hand_boxes(gripper)
    c, half = swept_boxes(hb, np.array([gripper.clamp_width(width_m)]), 0.0, 0.0)
    centres = c[0]
    names = list(hb.names)
    T_tcp_flange = np.linalg.inv(gripper.T_flange_tcp)
    extra_c, extra_h = [], []
    for b in flange_boxes:
        T = T_tcp_flange @ np.asarray(b.T_parent_box, dtype=float)
        # A box turned in the flange frame is bounded by its axis-aligned box in the TCP frame.
        extra_c.append(T[:3, 3])
        extra_h.append(np.abs(T[:3, :3]) @ np.asarray(b.half_extents_m, dtype=float))
        names.append(b.name)
    if extra_c:
        centres = np.vstack([centres, extra_c])
        half = np.vstack([half, extra_h])
    return Hand(tuple(names), centres, half, np.asarray(gripper.T_flange_tcp, dtype=float))


def hand_corners_tcp(hand: Hand) -> FloatArray:
    """The corners (B·8, 3) of the hand's (ungrown) boxes in the TCP frame."""
    return np.asarray((hand.centres[:, None, :] + _CORNERS[None] * hand.half[:, None, :]).reshape(-1, 3))


def _hand_corners(T_world_tcp: FloatArray, hand: Hand) -> FloatArray:
    """World corners (S, B·8, 3) of the hand's (ungrown) boxes."""
    corners = hand_corners_tcp(hand)
    return np.asarray(np.einsum("sij,cj->sci", T_world_tcp[:, :3, :3], corners) + T_world_tcp[:, None, :3, 3])


def robot_geometry(
    q: FloatArray, kinematics: UR5eKinematics, hand: Hand
) -> tuple[dict[str, tuple[FloatArray, FloatArray]], FloatArray, FloatArray]:
    """The :data:`Geometry` of the robot at configurations q (S, 6) with the hand ``hand``."""
    F = _world_frames(q, kinematics)
    T_tcp = F[:, 5] @ hand.T_flange_tcp
    return link_capsules(F), T_tcp, _hand_corners(T_tcp, hand)


Geometry = tuple[dict[str, tuple[FloatArray, FloatArray]], FloatArray, FloatArray]
"""The robot at S samples: each link's capsule axis ((S, 3), (S, 3)), TCP poses (S, 4, 4), hand corners."""


def segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance (K,) of points p (K, 3) to segments a-b (K, 3)."""
    # Coordinate by coordinate: NumPy's reductions over a length-3 axis are slow.
    ab = [b[:, j] - a[:, j] for j in range(3)]
    ap = [p[:, j] - a[:, j] for j in range(3)]
    u = (ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]) / np.maximum(
        ab[0] * ab[0] + ab[1] * ab[1] + ab[2] * ab[2], 1e-18
    )
    np.clip(u, 0.0, 1.0, out=u)
    d = [ap[j] - u * ab[j] for j in range(3)]
    return np.asarray(np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))


def box_signed_distance(
    p_tcp: FloatArray, centres: FloatArray, half: FloatArray
) -> tuple[FloatArray, IntArray]:
    """Smallest signed distance (K,) of points (K, 3) to the boxes (B, 3), and which box (K,)."""
    best = np.full(len(p_tcp), np.inf)
    which = np.zeros(len(p_tcp), dtype=np.int64)
    for j in range(len(centres)):
        q = [np.abs(p_tcp[:, k] - centres[j, k]) - half[j, k] for k in range(3)]
        out = [np.maximum(qk, 0.0) for qk in q]
        sd = np.sqrt(out[0] * out[0] + out[1] * out[1] + out[2] * out[2]) + np.minimum(
            np.maximum(np.maximum(q[0], q[1]), q[2]), 0.0
        )
        closer = sd < best
        best[closer] = sd[closer]
        which[closer] = j
    return best, which
