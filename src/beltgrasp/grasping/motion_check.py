"""Is a joint-space motion clear of the clutter? The arm's links and the hand against moving points.

The grasp checks (:mod:`~beltgrasp.grasping.feasibility`, :mod:`~beltgrasp.grasping.verification`)
test the hand at its grasp and along its straight approach, and the arm only against the belt at
its IK solution. :func:`motion_is_clear` tests a whole :class:`~beltgrasp.robot.trajectory.JointTrajectory`
(a point-to-point move between pregrasps, or the straight approach that
:func:`~beltgrasp.robot.cartesian.linear_path` turns into one) against clutter points that move
with time: at each sample time ``t`` it asks the caller's ``points_at(t)`` where the points are.

The robot is modelled as:

- capsules on the UR5e's links from its DH frames (:func:`~beltgrasp.grasping.reachability.link_frames`):
  the forearm (elbow to wrist 1) and the three wrist links, of radius ``link_radius_m``; the upper
  arm (offset 13.8 cm along the shoulder-lift axis from the DH line, as the real link is) and the
  elbow housing across it, of radius ``upper_arm_radius_m``. Measured against the Menagerie UR5e's
  collision capsules (the twin's) over random configurations: the forearm's axis lies within 7 mm
  of its segment, wrist 1's within 13 mm, wrist 2's within 20 mm (its housing reaches past the
  joint), wrist 3's within 1 mm, the upper arm's within 1 mm, the elbow's within 9 mm;
- the hand: the gripper's boxes (:func:`~beltgrasp.grasping.feasibility.hand_boxes`) at the given
  opening, posed by FK at each sample, plus any boxes the caller mounts on the flange (a wrist
  camera's housing), grown by ``hand_margin_m``.

Samples are spaced so that no joint moves more than ``max_joint_step_rad``, no point of the links
or hand more than ``max_point_step_m`` and the clock no more than ``max_time_step_s`` between two.
The points of every sample are culled against the bounding box of each link at that sample (the
wrist links and the hand share one), skipping the samples where it misses the points' own box, so
only points near the robot reach the exact distance tests.

This module holds the check itself; the robot's capsules and boxes are in
:mod:`~beltgrasp.grasping.arm_geometry`, the sampling in :mod:`~beltgrasp.grasping.motion_samples`
and the settings in :mod:`~beltgrasp.grasping.motion_check_config`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import InputDataError
from beltgrasp.grasping.arm_geometry import (
    ARM_LINKS,
    Hand,
    box_signed_distance,
    hand_at_width,
    segment_distance,
)
from beltgrasp.grasping.motion_check_config import LINK_NAMES, MotionCheckConfig
from beltgrasp.grasping.motion_samples import samples_with_geometry
from beltgrasp.robot.gripper import Box, GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointTrajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

PointsAt = Callable[[float], ArrayLike]
"""World points (n, 3) of the clutter at a world time in seconds."""

OBSTACLES = ("clutter", "target", "belt")
"""What a link can hit: the clutter's points, the target's points, the belt."""


@dataclass(frozen=True, eq=False)
class MotionCheck:
    """Whether a motion is clear, and if not, where it first hits.

    Attributes:
        clear: no checked link comes within its radius (capsules) or margin (hand) of a point, nor
            below the belt, at any sample.
        hit_time_s: world time of the first sample in collision, or None.
        hit_link: what hits first (one of :data:`LINK_NAMES`), or None.
        hit_obstacle: what it hits (one of :data:`OBSTACLES`), or None.
        hit_box: the hand's box that hits ("palm", "finger0", "pad1", a flange box's name) when the
            hand hits, else None.
        hit_point_world: the point hit (3,) (the deepest one at that sample), or None (and for the
            belt).
        min_clearance_m: the smallest clearance of any checked volume (capsule; hand box grown by
            its margin) to any point over the motion; negative is a penetration depth; inf (or a
            value above it) when no point came within ``clearance_horizon_m``; the belt is not
            counted.
        min_clearance_link: the link with that clearance, or None.
        sample_times_s: the world times checked (S,).
    """

    clear: bool
    hit_time_s: float | None
    hit_link: str | None
    hit_obstacle: str | None
    hit_box: str | None
    hit_point_world: FloatArray | None
    min_clearance_m: float
    min_clearance_link: str | None
    sample_times_s: FloatArray


# --- the check -----------------------------------------------------------------------------------------


@dataclass
class _Hits:
    """Per sample (S): the smallest clearance found and what gave it (indices; -1 or NaN for none)."""

    clearance: FloatArray  # (S,)
    link: IntArray  # (S,) into LINK_NAMES
    obstacle: IntArray  # (S,) into OBSTACLES
    box: IntArray  # (S,) into the hand's box names
    point: FloatArray  # (S, 3)

    @staticmethod
    def empty(S: int) -> _Hits:
        none = np.full(S, -1, dtype=np.int64)
        return _Hits(np.full(S, np.inf), none.copy(), none.copy(), none.copy(), np.full((S, 3), np.nan))

    def add(
        self,
        s: IntArray,
        clearance: FloatArray,
        link: str,
        obstacle: str,
        points: FloatArray | None,
        boxes: IntArray | None = None,
    ) -> None:
        """Record the clearances (K,) of candidates at samples s (K,), keeping the smallest per sample."""
        if len(s) == 0:
            return
        if np.any(s[1:] < s[:-1]):  # the culls hand them over in sample order; sort otherwise
            order = np.argsort(s, kind="stable")
            s, clearance = s[order], clearance[order]
            points = None if points is None else points[order]
            boxes = None if boxes is None else boxes[order]
        # The first candidate with its sample's smallest clearance, per sample, without a sort.
        start = np.concatenate([[True], s[1:] != s[:-1]])
        seg = np.cumsum(start) - 1
        seg_min = np.minimum.reduceat(clearance, np.flatnonzero(start))
        at_min = np.flatnonzero(clearance == seg_min[seg])
        k = at_min[np.concatenate([[True], seg[at_min][1:] != seg[at_min][:-1]])]
        better = clearance[k] < self.clearance[s[k]]
        k = k[better]
        si = s[k]
        self.clearance[si] = clearance[k]
        self.link[si] = LINK_NAMES.index(link)
        self.obstacle[si] = OBSTACLES.index(obstacle)
        self.box[si] = -1 if boxes is None else boxes[k]
        self.point[si] = np.nan if points is None else points[k]


def _cull(cloud: _Cloud, lo: FloatArray, hi: FloatArray) -> tuple[IntArray, IntArray]:
    """Sample and point indices (K,) x 2 of the points inside their sample's box ``lo``-``hi`` (S, 3).

    Only samples whose box meets the cloud's are scanned; NaN padding fails every comparison.
    """
    near = np.flatnonzero(np.all((lo <= cloud.hi) & (hi >= cloud.lo), axis=1))
    if len(near) == 0:
        return near, near
    q = cloud.points if len(near) == len(lo) else cloud.points[near]
    lo, hi = lo[near], hi[near]
    m = (q[:, 0] >= lo[:, 0, None]) & (q[:, 0] <= hi[:, 0, None])
    for k in (1, 2):
        m &= q[:, k] >= lo[:, k, None]
        m &= q[:, k] <= hi[:, k, None]
    s, i = np.divmod(np.flatnonzero(m), q.shape[2])
    return near[s], i


_PIECE_M = 0.15
"""Capsules are culled in pieces at most this long."""

_PROXIMAL = ("upper_arm", "elbow", "forearm")
"""The long links, culled piece by piece; the wrist links and the hand are culled together."""


def _check_points(
    hits: _Hits,
    cloud: _Cloud,
    caps: dict[str, tuple[FloatArray, FloatArray]],
    T_tcp: FloatArray,
    corners: FloatArray,
    hand: Hand,
    radii: dict[str, float],
    hand_margin_m: float,
    links: tuple[str, ...],
    horizon_m: float,
    obstacle: str,
    offset: int,
) -> None:
    """Clearances of a cloud's points, each at its sample, to each checked link.

    The geometry (``caps``, ``T_tcp``, ``corners``) is that of the cloud's samples; they are
    recorded in ``hits`` from index ``offset`` on.
    """
    if cloud.points.shape[2] == 0:
        return
    # Each link's parts with their boxes per sample (S, 3) x 2: the hand whole, capsules in pieces
    # of at most _PIECE_M (a long link's box, slanted, holds far more points than its pieces').
    parts: dict[str, list[tuple[FloatArray, FloatArray, FloatArray | None, FloatArray | None]]] = {}
    for name in links:
        if name == "hand":
            grow = hand_margin_m + horizon_m
            parts[name] = [(corners.min(axis=1) - grow, corners.max(axis=1) + grow, None, None)]
            continue
        a, b = caps[name]
        grow = radii[name] + horizon_m
        n = max(1, math.ceil(float(np.linalg.norm(b[0] - a[0])) / _PIECE_M))
        ends = [a + (b - a) * (j / n) for j in range(n + 1)]
        parts[name] = [
            (np.minimum(p, q) - grow, np.maximum(p, q) + grow, p, q) for p, q in itertools.pairwise(ends)
        ]
    # Culled together: each piece of the long proximal links alone, the compact wrist and hand.
    groups = [[(n, part)] for n in _PROXIMAL if n in parts for part in parts[n]]
    groups.append([(n, part) for n in parts if n not in _PROXIMAL for part in parts[n]])
    for group in groups:
        if not group:
            continue
        lo = np.min([part[0] for _, part in group], axis=0)  # the group's box per sample
        hi = np.max([part[1] for _, part in group], axis=0)
        s_g, i_g = _cull(cloud, lo, hi)
        if len(s_g) == 0:
            continue
        p_g = cloud.points[s_g, :, i_g]  # (K, 3)
        for name, (blo_s, bhi_s, pa, pb) in group:
            if len(group) == 1:
                sk, pk = s_g, p_g
            else:
                blo, bhi = blo_s[s_g], bhi_s[s_g]
                keep = (p_g[:, 0] >= blo[:, 0]) & (p_g[:, 0] <= bhi[:, 0])
                for k in (1, 2):
                    keep &= (p_g[:, k] >= blo[:, k]) & (p_g[:, k] <= bhi[:, k])
                sk, pk = s_g[keep], p_g[keep]
            if len(sk) == 0:
                continue
            if pa is None or pb is None:  # the hand
                R, t = T_tcp[sk, :3, :3], T_tcp[sk, :3, 3]
                p_tcp = np.einsum("kji,kj->ki", R, pk - t)
                sd, j = box_signed_distance(p_tcp, hand.centres, hand.half)
                hits.add(sk + offset, sd - hand_margin_m, "hand", obstacle, pk, j)
            else:
                c = segment_distance(pk, pa[sk], pb[sk]) - radii[name]
                hits.add(sk + offset, c, name, obstacle, pk)


def _check_belt(
    hits: _Hits,
    caps: dict[str, tuple[FloatArray, FloatArray]],
    corners: FloatArray,
    radii: dict[str, float],
    links: tuple[str, ...],
    belt: BeltConfig,
    margin_m: float,
) -> None:
    """Clearances of the links' lowest points over the belt to its top (plus the margin)."""
    floor = belt.top_z_m + margin_m
    for name in links:
        if name == "hand":
            pts, r = corners, 0.0
        else:
            pts, r = np.stack(caps[name], axis=1), radii[name]
        S, M, _ = pts.shape
        over = belt.contains_xy(pts.reshape(-1, 3), margin_m=r).reshape(S, M)
        z = np.where(over, pts[..., 2] - r - floor, np.inf).min(axis=1)
        s = np.flatnonzero(z < 0.0)
        hits.add(s, z[s], name, "belt", None)


@dataclass(frozen=True, eq=False)
class _Cloud:
    """Points of every sample, coordinates first (S, 3, n), NaN-padded to the largest count.

    ``lo`` and ``hi`` (S, 3) bound each sample's points (an empty box, +inf to -inf, where it has none).
    """

    points: FloatArray
    lo: FloatArray
    hi: FloatArray


def _points_at_samples(points_at: PointsAt, times_world_s: FloatArray, name: str) -> _Cloud:
    chunks = []
    for t in times_world_s:
        p = np.asarray(points_at(float(t)), dtype=float)
        if p.size == 0:
            p = np.zeros((0, 3))
        elif p.ndim != 2 or p.shape[1] != 3:
            raise InputDataError(f"{name}({t:.3f}) must return points of shape (n, 3), got {p.shape}")
        chunks.append(p)
    counts = [len(c) for c in chunks]
    n = max(counts)
    padded = min(counts) < n
    pts = np.full((len(chunks), 3, n), np.nan) if padded else np.empty((len(chunks), 3, n))
    for s, c in enumerate(chunks):
        pts[s, :, : len(c)] = c.T
    # NaN would fail every comparison and pass as clear (the padding is NaN on purpose).
    finite = all(np.isfinite(c).all() for c in chunks) if padded else np.isfinite(pts).all()
    if not finite:
        raise InputDataError(f"{name} returned NaN or infinite points; drop invalid depth first")
    if n == 0:
        empty = np.full((len(chunks), 3), np.inf)
        return _Cloud(pts, empty, -empty)
    lo = np.fmin.reduce(pts, axis=2)  # fmin skips the padding; an empty sample gives NaN
    hi = np.fmax.reduce(pts, axis=2)
    empty = np.isnan(lo[:, 0])
    lo[empty], hi[empty] = np.inf, -np.inf
    return _Cloud(pts, lo, hi)


def motion_is_clear(
    trajectory: JointTrajectory,
    kinematics: UR5eKinematics,
    gripper: GripperSpec,
    gripper_width_m: float,
    points_at: PointsAt,
    start_time_s: float = 0.0,
    config: MotionCheckConfig | None = None,
    *,
    target_points_at: PointsAt | None = None,
    belt: BeltConfig | None = None,
    flange_boxes: Sequence[Box] = (),
) -> MotionCheck:
    """Whether the arm's links and the hand clear the clutter (and the belt) along a joint motion.

    Args:
        trajectory: the motion; its time 0 is world time ``start_time_s``.
        kinematics: the arm (its base pose; the hand is posed from the flange by the gripper's own
            ``T_flange_tcp``).
        gripper: the hand.
        gripper_width_m: the hand's opening during the motion.
        points_at: the clutter's world points (n, 3) at a world time, seconds (a callable, so the
            caller moves them with the belt); n may change between calls.
        start_time_s: world time at which the motion starts.
        config: sampling, radii and margins.
        target_points_at: the points of the object the motion ends grasping, or None. They are
            checked against the links like the clutter, and against the hand with the config's
            ``target_margin_m`` (0 by default: an approach brings the open jaws around them by
            design, within the pre-close clearance, and
            :func:`~beltgrasp.grasping.verification.verify_grasps` owns that test).
        belt: the cell's belt, or None to skip the belt.
        flange_boxes: more boxes checked as part of the hand, in the flange frame (a wrist camera's
            housing; a turned box counts as its axis-aligned bound in the TCP frame).

    Returns:
        Whether the motion is clear, the first hit and the smallest clearance.

    Raises:
        InputDataError: a callable returned points of the wrong shape or NaN.
    """
    cfg = config or MotionCheckConfig()
    hand = hand_at_width(gripper, gripper_width_m, flange_boxes)
    t_rel, (caps, T_tcp, corners) = samples_with_geometry(trajectory, kinematics, hand, cfg)
    t_world = start_time_s + t_rel
    S = len(t_rel)
    radii = {
        n: cfg.upper_arm_radius_m if n in ("upper_arm", "elbow") else cfg.link_radius_m for n in ARM_LINKS
    }
    hits = _Hits.empty(S)  # the points'
    on_belt = _Hits.empty(S)  # the belt's (hits only)
    if belt is not None:
        _check_belt(on_belt, caps, corners, radii, cfg.links, belt, cfg.belt_margin_m)
    names = {"clutter": "points_at", "target": "target_points_at"}
    # Blocks of 8, 16, 32, ... samples up to block_samples: a motion that starts in collision (a
    # common "no") is told after a few samples.
    b0, size = 0, min(8, cfg.block_samples) if cfg.stop_at_first_hit else cfg.block_samples
    while b0 < S:
        sl = slice(b0, min(b0 + size, S))
        b0, size = sl.stop, min(2 * size, cfg.block_samples)
        caps_b = {n: (a[sl], b[sl]) for n, (a, b) in caps.items()}
        for obstacle, fn, margin in (
            ("clutter", points_at, cfg.hand_margin_m),
            ("target", target_points_at, cfg.target_margin_m),
        ):
            if fn is None:
                continue
            cloud = _points_at_samples(fn, t_world[sl], names[obstacle])
            _check_points(
                hits,
                cloud,
                caps_b,
                T_tcp[sl],
                corners[sl],
                hand,
                radii,
                margin,
                cfg.links,
                cfg.clearance_horizon_m,
                obstacle,
                sl.start,
            )
        if cfg.stop_at_first_hit and (
            np.any(hits.clearance[: sl.stop] < 0.0) or np.any(on_belt.clearance[: sl.stop] < 0.0)
        ):
            break
    if np.isfinite(hits.clearance).any():
        k = int(np.argmin(hits.clearance))
        min_c, min_link = float(hits.clearance[k]), LINK_NAMES[hits.link[k]]
    else:
        min_c, min_link = math.inf, None
    in_hit = np.flatnonzero((hits.clearance < 0.0) | (on_belt.clearance < 0.0))
    if len(in_hit) == 0:
        return MotionCheck(True, None, None, None, None, None, min_c, min_link, t_world)
    s = int(in_hit[0])
    first = hits if hits.clearance[s] < 0.0 else on_belt
    point = first.point[s]
    return MotionCheck(
        False,
        float(t_world[s]),
        LINK_NAMES[first.link[s]],
        OBSTACLES[first.obstacle[s]],
        hand.names[first.box[s]] if first.box[s] >= 0 else None,
        point.copy() if np.all(np.isfinite(point)) else None,
        min_c,
        min_link,
        t_world,
    )
