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
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.grasping.feasibility import hand_boxes, swept_boxes
from beltgrasp.grasping.reachability import link_frames
from beltgrasp.robot.gripper import Box, GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointTrajectory

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

PointsAt = Callable[[float], ArrayLike]
"""World points (n, 3) of the clutter at a world time in seconds."""

ARM_LINKS = ("upper_arm", "elbow", "forearm", "wrist1", "wrist2", "wrist3")
"""The arm's capsules, shoulder to flange."""
LINK_NAMES = (*ARM_LINKS, "hand")
"""Everything :func:`motion_is_clear` can check: the arm's capsules and the hand."""
OBSTACLES = ("clutter", "target", "belt")
"""What a link can hit: the clutter's points, the target's points, the belt."""

UR5E_SHOULDER_OFFSET_M = 0.138
"""The upper arm's offset from the DH line along the shoulder-lift axis (UR5e datasheet, Menagerie)."""

_CORNERS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)


@dataclass(frozen=True)
class MotionCheckConfig:
    """Settings of the motion check.

    Attributes:
        max_joint_step_rad: largest change of any joint between two samples.
        max_point_step_m: largest displacement of any point of the links' segments or the hand's
            box corners between two samples (the hand's thinnest box, a finger grown by the margin,
            is 2.2 cm across).
        max_time_step_s: largest time between two samples (the points move meanwhile).
        link_radius_m: radius of the forearm's and wrists' capsules (the planner's
            :attr:`~beltgrasp.grasping.static_types.StaticPlannerConfig.link_radius_m`: the real
            links are 3.8-4 cm; the rest is margin).
        upper_arm_radius_m: radius of the upper arm's and elbow's capsules (5-5.5 cm real).
        hand_margin_m: growth of the hand's boxes against the clutter.
        target_margin_m: growth of the hand's boxes against the target: 0 for an approach, which
            brings the open jaws around it by design; more for a move to a pregrasp, which must
            stay clear of it by the prediction's error.
        belt_margin_m: the links' capsules and the hand's boxes must stay this far above the belt.
        clearance_horizon_m: clearances are exact up to this; points farther than it from every
            link may be skipped, so a motion's :attr:`MotionCheck.min_clearance_m` may read inf.
        links: the links to check, from :data:`LINK_NAMES`.
        stop_at_first_hit: the samples are checked in blocks of ``block_samples``, in time order;
            stop after the block holding the first hit (a fast "no"; the clearance then covers the
            samples checked), or check them all.
        block_samples: samples per block (bounds the memory: ``block_samples`` x the points x 3).
    """

    max_joint_step_rad: float = 0.05
    max_point_step_m: float = 0.01
    max_time_step_s: float = 0.1
    link_radius_m: float = 0.045
    upper_arm_radius_m: float = 0.06
    hand_margin_m: float = 0.005
    target_margin_m: float = 0.0
    belt_margin_m: float = 0.0
    clearance_horizon_m: float = 0.05
    links: tuple[str, ...] = LINK_NAMES
    stop_at_first_hit: bool = True
    block_samples: int = 64

    def __post_init__(self) -> None:
        for name in ("max_joint_step_rad", "max_point_step_m", "max_time_step_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ConfigError(f"{name} must be positive, got {v}")
        for name in (
            "link_radius_m",
            "upper_arm_radius_m",
            "hand_margin_m",
            "target_margin_m",
            "belt_margin_m",
            "clearance_horizon_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ConfigError(f"{name} must be non-negative, got {v}")
        if self.block_samples < 1:
            raise ConfigError(f"block_samples must be >= 1, got {self.block_samples}")
        unknown = [n for n in self.links if n not in LINK_NAMES]
        if unknown or not self.links:
            raise ConfigError(f"links must be a non-empty subset of {LINK_NAMES}, got {self.links}")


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


# --- the robot's geometry at many configurations --------------------------------------------------------


def arm_capsules(q_rad: ArrayLike, kinematics: UR5eKinematics) -> dict[str, tuple[FloatArray, FloatArray]]:
    """The arm's capsule axes at configurations (S, 6): each link's end points (S, 3) and (S, 3), world.

    Args:
        q_rad: joint configurations (S, 6).
        kinematics: the arm (its base pose).

    Returns:
        The segment of each of :data:`ARM_LINKS`.
    """
    F = _world_frames(q_rad, kinematics)
    return _capsules(F)


def _world_frames(q_rad: ArrayLike, kinematics: UR5eKinematics) -> FloatArray:
    F = link_frames(q_rad)  # (S, 6, 4, 4) in the base frame
    return np.asarray(np.matmul(kinematics.T_world_base, F))


def _capsules(F: FloatArray) -> dict[str, tuple[FloatArray, FloatArray]]:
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


@dataclass(frozen=True, eq=False)
class _Hand:
    """The hand's boxes in the TCP frame at one opening (axis-aligned there)."""

    names: tuple[str, ...]
    centres: FloatArray  # (B, 3)
    half: FloatArray  # (B, 3)
    T_flange_tcp: FloatArray  # (4, 4)


def _hand(gripper: GripperSpec, width_m: float, flange_boxes: Sequence[Box]) -> _Hand:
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
    return _Hand(tuple(names), centres, half, np.asarray(gripper.T_flange_tcp, dtype=float))


def _hand_corners(T_world_tcp: FloatArray, hand: _Hand) -> FloatArray:
    """World corners (S, B·8, 3) of the hand's (ungrown) boxes."""
    corners = (hand.centres[:, None, :] + _CORNERS[None] * hand.half[:, None, :]).reshape(-1, 3)
    return np.asarray(np.einsum("sij,cj->sci", T_world_tcp[:, :3, :3], corners) + T_world_tcp[:, None, :3, 3])


def _geometry(
    q: FloatArray, kinematics: UR5eKinematics, hand: _Hand
) -> tuple[dict[str, tuple[FloatArray, FloatArray]], FloatArray, FloatArray]:
    F = _world_frames(q, kinematics)
    T_tcp = F[:, 5] @ hand.T_flange_tcp
    return _capsules(F), T_tcp, _hand_corners(T_tcp, hand)


# --- sampling --------------------------------------------------------------------------------------------


def _q_at(trajectory: JointTrajectory, t: FloatArray) -> FloatArray:
    """Joint positions (S, 6) at times t (S,), as :meth:`JointTrajectory.position` (linear between knots)."""
    times, qs = trajectory.times_s, trajectory.positions_rad
    if len(times) == 1:
        return np.broadcast_to(qs[0], (len(t), 6)).copy()
    tc = np.clip(t, 0.0, trajectory.duration_s)
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, len(times) - 2)
    s = ((tc - times[i]) / (times[i + 1] - times[i]))[:, None]
    return np.asarray((1.0 - s) * qs[i] + s * qs[i + 1])


def _refine(t: FloatArray, step: FloatArray, max_step: float) -> FloatArray:
    """Times t (S,) with each interval split evenly so that its ``step`` (S-1,) falls to ``max_step``."""
    parts = np.maximum(np.ceil(step / max_step - 1e-9), 1).astype(np.int64)
    if np.all(parts == 1):
        return t
    i = np.repeat(np.arange(len(parts)), parts)
    j = np.arange(int(parts.sum())) - np.repeat(np.cumsum(parts) - parts, parts)
    return np.concatenate([t[i] + (t[i + 1] - t[i]) * j / parts[i], t[-1:]])


Geometry = tuple[dict[str, tuple[FloatArray, FloatArray]], FloatArray, FloatArray]
"""The robot at S samples: each link's capsule axis ((S, 3), (S, 3)), TCP poses (S, 4, 4), hand corners."""


def _samples(
    trajectory: JointTrajectory, kinematics: UR5eKinematics, hand: _Hand, cfg: MotionCheckConfig
) -> tuple[FloatArray, Geometry]:
    """The sample times (S,) of :func:`sample_times` and the robot's geometry at them."""
    T = trajectory.duration_s
    if T <= 0.0:
        t = np.zeros(1)
        return t, _geometry(_q_at(trajectory, t), kinematics, hand)
    n_time = max(1, math.ceil(T / cfg.max_time_step_s - 1e-9))
    # Even in time, and even along the joint path's arc (max over joints, cumulated over the knots,
    # between which the path is linear): a step's largest joint change is at most its arc.
    knots = trajectory.times_s
    arc = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(trajectory.positions_rad, axis=0)).max(axis=1))])
    n_joint = max(1, math.ceil(arc[-1] / cfg.max_joint_step_rad - 1e-9))
    t = np.union1d(
        np.linspace(0.0, T, n_time + 1), np.interp(np.linspace(0.0, arc[-1], n_joint + 1), arc, knots)
    )
    t = t[np.concatenate([[True], np.diff(t) > 1e-9])]
    t[-1] = T
    # Then split the steps in which a point of the links or hand moves too far; the motion is not
    # even within a step (it accelerates), so measure again.
    for _ in range(4):
        geometry = _geometry(_q_at(trajectory, t), kinematics, hand)
        caps, _, corners = geometry
        pts = np.concatenate([corners, *[np.stack(ab, axis=1) for ab in caps.values()]], axis=1)  # (S, M, 3)
        d = np.diff(pts, axis=0)
        step = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2).max(axis=1)
        if step.max() <= cfg.max_point_step_m:
            return t, geometry
        t = _refine(t, step, cfg.max_point_step_m)
    return t, _geometry(_q_at(trajectory, t), kinematics, hand)


def sample_times(
    trajectory: JointTrajectory,
    kinematics: UR5eKinematics,
    gripper: GripperSpec,
    gripper_width_m: float,
    config: MotionCheckConfig | None = None,
) -> FloatArray:
    """The times (S,) (from the trajectory's start) at which :func:`motion_is_clear` checks it.

    Spaced so that no joint moves more than ``max_joint_step_rad``, no point of the links or hand more
    than ``max_point_step_m`` and the clock no more than ``max_time_step_s`` between two; the first
    and last are the trajectory's ends.
    """
    cfg = config or MotionCheckConfig()
    return _samples(trajectory, kinematics, _hand(gripper, gripper_width_m, ()), cfg)[0]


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


def _segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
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


def _box_signed_distance(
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
    hand: _Hand,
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
                sd, j = _box_signed_distance(p_tcp, hand.centres, hand.half)
                hits.add(sk + offset, sd - hand_margin_m, "hand", obstacle, pk, j)
            else:
                c = _segment_distance(pk, pa[sk], pb[sk]) - radii[name]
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
    hand = _hand(gripper, gripper_width_m, flange_boxes)
    t_rel, (caps, T_tcp, corners) = _samples(trajectory, kinematics, hand, cfg)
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
