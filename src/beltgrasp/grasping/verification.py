"""Verification of grasps just before closing, on what the wrist camera saw from the pregrasp.

The planners check grasps on the global view's clouds (and registered models) at a predicted clutter
position. Before the jaws close the caller has a closer, fresher view: the frame taken at the
pregrasp, split into the target's points and everyone else's, moved with the belt to the time of
closing. :func:`verify_grasps` re-checks grasps on those points, all at once; a grasp's reason is
its first failure (:data:`VERIFICATION_REASONS`, in the order the checks run):

1. ``too_wide``: the grasp width exceeds the stroke;
2. ``below_belt``: the hand (its boxes at the pre-close opening, swept from the pregrasp to the
   grasp) reaches below the belt's top plus a margin (only with a belt);
3. ``jaw_off_target``: a jaw's contact (the pad centre at the grasp width, TCP ± width/2 along the
   jaw axis y) has no observed target point within ``max_contact_distance_m``;
4. ``target_not_between_jaws``: fewer than ``min_points_between_jaws`` target points lie between
   the open jaws;
5. ``fingers_hit_target``: a target point lies in the swept hand (no margin: the cloud is the
   surface itself);
6. ``sweep_hits_neighbour``: some other point lies in the swept hand grown by a margin.

Checks 2, 5 and 6 use the planner's box machinery (:func:`~beltgrasp.grasping.feasibility.swept_boxes`,
:func:`~beltgrasp.grasping.feasibility.points_in_hand`), so a grasp passes here what it passed there
when the points agree.

Two choices follow from where the camera is. At the pregrasp the wrist camera looks along the
approach axis, from behind the palm: it sees the target's near side (the top of an object grasped
from above), while the flanks the pads will touch face the jaw axis and are seen edge-on or not at
all. So:

- a contact's distance is measured *across* the approach axis (in the TCP's x-y plane), to the
  nearest target point at a depth the jaws span (between the palm's end face and the fingertips). The
  camera fixes where the target is across its line of sight to a few millimetres, but not how far the
  unseen flank lies under the top face: measured in 3D, the contacts of a centred grasp at mid-height
  on a 6 cm box seen from above lie 3 cm from the nearest observed point (the depth of the TCP under
  the top), as far as those of a grasp whose jaw misses the box by 3 cm.
- "between the jaws" is the box between the fingers' inner faces at the pre-close opening, a finger
  width across, from the palm's end face to the fingertips; not the planner's closing region (the
  pads only), which the top of an object grasped at mid-height lies above.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.grasping.feasibility import hand_boxes, lowest_z, points_in_hand, swept_boxes
from beltgrasp.grasping.static_types import StaticPlannerConfig
from beltgrasp.robot.gripper import GripperSpec

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.int64]

VERIFICATION_REASONS = (
    "too_wide",
    "below_belt",
    "jaw_off_target",
    "target_not_between_jaws",
    "fingers_hit_target",
    "sweep_hits_neighbour",
)
"""Why a grasp fails verification, in the order the checks run (a grasp's reason is its first)."""


@dataclass(frozen=True)
class VerificationConfig:
    """Settings of the pre-close verification.

    Attributes:
        max_contact_distance_m: largest distance, across the approach axis, from each jaw's contact
            to the nearest observed target point at a depth the jaws span.
        min_points_between_jaws: observed target points that must lie between the open jaws.
        neighbour_margin_m: growth of the swept hand's boxes against the other objects' points.
        belt_slack_m: how far into the planner's belt margin a corrected grasp may sink. The planner
            lifts grasps that reach into the belt to exactly the margin; a planar correction keeps
            their height only to rounding, and the margin is a clearance, not contact.

    The sweep's length (the pregrasp back-off), the pre-close opening and the belt margin are the
    static planner's (:class:`StaticPlannerConfig`), given to :func:`verify_grasps`: one source for
    the facts both use.
    """

    max_contact_distance_m: float = 0.015
    min_points_between_jaws: int = 8
    neighbour_margin_m: float = 0.005
    belt_slack_m: float = 0.0005

    def __post_init__(self) -> None:
        if not self.max_contact_distance_m > 0.0:
            raise ConfigError(f"max_contact_distance_m must be positive, got {self.max_contact_distance_m}")
        if self.min_points_between_jaws < 1:
            raise ConfigError(f"min_points_between_jaws must be >= 1, got {self.min_points_between_jaws}")
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v):
                raise ConfigError(f"{f.name} must be finite, got {v}")
            if v < 0:
                raise ConfigError(f"{f.name} must be non-negative, got {v}")


@dataclass(frozen=True, eq=False)
class Verification:
    """The verification of one grasp.

    Attributes:
        ok: the grasp passed every check.
        reason: its first failure (one of :data:`VERIFICATION_REASONS`), or None when ok.
        contact_distance_m: distance (2,) of each jaw's contact (jaw 0 on +y, jaw 1 on -y) to the
            nearest observed target point, across the approach axis; inf where no target point
            lies at a depth the jaws span.
        contacts_world: the two contacts (2, 3), world frame.
        n_between_jaws: observed target points between the open jaws.
        n_target_in_hand: target points inside the swept hand (no margin).
        n_other_in_hand: other points inside the swept hand grown by the neighbour margin.
        hand_lowest_z_m: lowest world z of the swept hand.
    """

    ok: bool
    reason: str | None
    contact_distance_m: FloatArray
    contacts_world: FloatArray
    n_between_jaws: int
    n_target_in_hand: int
    n_other_in_hand: int
    hand_lowest_z_m: float


@dataclass(frozen=True, eq=False)
class GraspVerifications:
    """The verification of k grasps, in the order given (fields as :class:`Verification`, stacked).

    Attributes:
        ok: mask (k,) of the grasps that passed.
        reason_index: index into :data:`VERIFICATION_REASONS` per grasp (k,), -1 where ok.
        contact_distance_m: (k, 2).
        contacts_world: (k, 2, 3), world frame.
        n_between_jaws: (k,).
        n_target_in_hand: (k,).
        n_other_in_hand: (k,).
        hand_lowest_z_m: (k,).
    """

    ok: BoolArray
    reason_index: IntArray
    contact_distance_m: FloatArray
    contacts_world: FloatArray
    n_between_jaws: IntArray
    n_target_in_hand: IntArray
    n_other_in_hand: IntArray
    hand_lowest_z_m: FloatArray

    def __len__(self) -> int:
        return len(self.ok)

    def __getitem__(self, i: int) -> Verification:
        r = int(self.reason_index[i])
        return Verification(
            bool(self.ok[i]),
            None if r < 0 else VERIFICATION_REASONS[r],
            self.contact_distance_m[i].copy(),
            self.contacts_world[i].copy(),
            int(self.n_between_jaws[i]),
            int(self.n_target_in_hand[i]),
            int(self.n_other_in_hand[i]),
            float(self.hand_lowest_z_m[i]),
        )

    @property
    def reasons(self) -> tuple[str | None, ...]:
        """Each grasp's reason (k,), None where it passed."""
        return tuple(None if r < 0 else VERIFICATION_REASONS[r] for r in self.reason_index)

    def first_ok(self) -> int | None:
        """Index of the first grasp that passed (the caller's next try), or None."""
        idx = np.flatnonzero(self.ok)
        return int(idx[0]) if len(idx) else None


def _points(name: str, points: ArrayLike) -> FloatArray:
    p = np.asarray(points, dtype=float)
    if p.size == 0:
        return np.zeros((0, 3))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputDataError(f"{name} must have shape (n, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputDataError(f"{name} contains NaN or infinite values; drop invalid depth before verifying")
    return p


def _contact_distances(
    T: FloatArray, width_m: FloatArray, target_world: FloatArray, gripper: GripperSpec
) -> FloatArray:
    """Distance (k, 2) across the approach axis from each contact to the nearest target point at jaw depth."""
    k = len(T)
    out = np.full((k, 2), np.inf)
    if len(target_world) == 0:
        return out
    R, t = T[:, :3, :3], T[:, :3, 3]
    p = np.einsum("kji,knj->kni", R, target_world[None, :, :] - t[:, None, :])  # (k, n, 3) in TCP
    at_depth = (p[..., 2] >= gripper.palm_end_z_m) & (p[..., 2] <= gripper.fingertip_z_m)
    for j, side in enumerate((1.0, -1.0)):
        d2 = p[..., 0] ** 2 + (p[..., 1] - side * width_m[:, None] / 2.0) ** 2
        d2 = np.where(at_depth, d2, np.inf)
        out[:, j] = np.sqrt(d2.min(axis=1))
    return out


def verify_grasps(
    T_world_grasp: ArrayLike,
    width_m: ArrayLike,
    target_points_world: ArrayLike,
    other_points_world: ArrayLike,
    gripper: GripperSpec,
    config: VerificationConfig | None = None,
    belt: BeltConfig | None = None,
    planner: StaticPlannerConfig | None = None,
    contact_seen: ArrayLike | None = None,
) -> GraspVerifications:
    """Verify k grasps against the points seen from the pregrasp (vectorised; checks of the module docstring).

    Args:
        T_world_grasp: TCP poses (k, 4, 4) at closing (z the approach, y the jaw axis).
        width_m: grasp widths (k,) between the contacts.
        target_points_world: the target's observed points (n, 3) at the time of closing, world frame.
        other_points_world: every other observed point (m, 3) at the time of closing (neighbours;
            not the belt), world frame.
        gripper: the hand.
        config: the thresholds.
        belt: the cell's belt, or None to skip the belt check.
        planner: the static planner's settings (pregrasp back-off, pre-close clearance, belt margin).
        contact_seen: mask (k, 2) of the contacts the camera could see (in its image); a contact it
            could not is not held against the observed points (nothing says it is off the target).
            None: all were.

    Returns:
        The verification of each grasp, in order.

    Raises:
        InputDataError: a pose, width or point array has the wrong shape or holds NaN.
    """
    cfg = config or VerificationConfig()
    plan = planner or StaticPlannerConfig()
    T = np.asarray(T_world_grasp, dtype=float).reshape(-1, 4, 4)
    w = np.asarray(width_m, dtype=float).reshape(-1)
    if len(w) != len(T):
        raise InputDataError(f"{len(T)} grasp poses but {len(w)} widths")
    if not (np.all(np.isfinite(T)) and np.all(np.isfinite(w))):
        raise InputDataError("grasp poses or widths contain NaN or infinite values")
    target = _points("target_points_world", target_points_world)
    other = _points("other_points_world", other_points_world)
    k = len(T)
    reason = np.full(k, -1, dtype=np.int64)

    def fail(mask: ArrayLike, name: str) -> None:
        reason[(reason < 0) & np.asarray(mask, dtype=bool)] = VERIFICATION_REASONS.index(name)

    if k == 0:
        z = np.zeros(0, dtype=np.int64)
        return GraspVerifications(
            z.astype(bool), z, np.zeros((0, 2)), np.zeros((0, 2, 3)), z, z, z, np.zeros(0)
        )
    hand = hand_boxes(gripper)
    open_w = np.minimum(w + 2.0 * plan.pre_close_clearance_m, gripper.stroke_m)
    d = plan.pregrasp_distance_m
    c_t, h_t = swept_boxes(hand, open_w, d, 0.0)
    lowest = lowest_z(T, c_t, h_t)
    dist = _contact_distances(T, w, target, gripper)
    contacts = T[:, None, :3, 3] + np.array([0.5, -0.5])[None, :, None] * w[:, None, None] * T[:, None, :3, 1]
    # Between the jaws: the fingers' inner faces at the pre-close opening, a finger width across,
    # palm to fingertips; inside the swept boxes' bound, as points_in_hand requires.
    jaws_c = np.array([0.0, 0.0, (gripper.palm_end_z_m + gripper.fingertip_z_m) / 2.0])
    jaws_hxz = np.array([gripper.finger_width_m / 2.0, gripper.finger_length_m / 2.0])
    n_target, n_between = points_in_hand(target, T, c_t, h_t, (jaws_c, jaws_hxz, open_w / 2.0))
    c_n, h_n = swept_boxes(hand, open_w, d, cfg.neighbour_margin_m)
    n_other, _ = points_in_hand(other, T, c_n, h_n)

    fail(w > gripper.stroke_m, "too_wide")
    if belt is not None:
        fail(lowest < belt.top_z_m + plan.belt_margin_m - cfg.belt_slack_m, "below_belt")
    seen = (
        np.ones((k, 2), dtype=bool)
        if contact_seen is None
        else np.asarray(contact_seen, dtype=bool).reshape(k, 2)
    )
    fail(((dist > cfg.max_contact_distance_m) & seen).any(axis=1), "jaw_off_target")
    fail(n_between < cfg.min_points_between_jaws, "target_not_between_jaws")
    fail(n_target > 0, "fingers_hit_target")
    fail(n_other > 0, "sweep_hits_neighbour")
    return GraspVerifications(reason < 0, reason, dist, contacts, n_between, n_target, n_other, lowest)


def verify_grasp(
    T_world_grasp: ArrayLike,
    width_m: float,
    target_points_world: ArrayLike,
    other_points_world: ArrayLike,
    gripper: GripperSpec,
    config: VerificationConfig | None = None,
    belt: BeltConfig | None = None,
    planner: StaticPlannerConfig | None = None,
    contact_seen: ArrayLike | None = None,
) -> Verification:
    """Verify one grasp (pose (4, 4), width) against the points seen from its pregrasp.

    See :func:`verify_grasps` for the arguments.
    """
    T = np.asarray(T_world_grasp, dtype=float).reshape(1, 4, 4)
    seen = None if contact_seen is None else np.asarray(contact_seen, dtype=bool).reshape(1, 2)
    return verify_grasps(
        T, [width_m], target_points_world, other_points_world, gripper, config, belt, planner, seen
    )[0]
