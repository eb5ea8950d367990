"""Axis-aligned boxes and the static planner's areas (the paper's Fig. 3), as pure NumPy.

Every object of the clutter gets an AABB. For one *target*, its AABB extended backwards along the
motion (against it) is the blue area; each *neighbour's* AABB extended both ways is a red area. The
*collision area* is blue ∪ red, the *overlap area* blue ∩ red. Extending an AABB along a direction
means sweeping it, so the result is again an AABB for any direction; an intersection of AABBs is an
AABB (possibly empty); unions are kept as stacks of boxes. Membership tests take points (n, 3) and
return masks (n,).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class AABB:
    """An axis-aligned box given by its corners (min ≤ max on every axis, or empty).

    Attributes:
        min_m: lower corner (3,), metres.
        max_m: upper corner (3,), metres.
    """

    min_m: FloatArray
    max_m: FloatArray

    def __post_init__(self) -> None:
        lo = np.asarray(self.min_m, dtype=float).reshape(3)
        hi = np.asarray(self.max_m, dtype=float).reshape(3)
        object.__setattr__(self, "min_m", lo)
        object.__setattr__(self, "max_m", hi)

    @staticmethod
    def from_points(points: ArrayLike) -> AABB:
        """The tightest box around points (n, 3), n ≥ 1."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(p) == 0:
            raise ValueError("an AABB needs at least one point")
        return AABB(p.min(axis=0), p.max(axis=0))

    @property
    def is_empty(self) -> bool:
        """Whether the box holds no point (min > max on some axis)."""
        return bool(np.any(self.min_m > self.max_m))

    @property
    def center_m(self) -> FloatArray:
        """Centre (3,)."""
        return (self.min_m + self.max_m) / 2.0

    @property
    def size_m(self) -> FloatArray:
        """Size (3,) along x, y, z (negative on an axis where the box is empty)."""
        return self.max_m - self.min_m

    def inflated(self, margin_m: float) -> AABB:
        """The box grown by ``margin_m`` on every side (shrunk if negative)."""
        return AABB(self.min_m - margin_m, self.max_m + margin_m)

    def translated(self, offset_m: ArrayLike) -> AABB:
        """The box moved by ``offset_m`` (3,)."""
        d = np.asarray(offset_m, dtype=float).reshape(3)
        return AABB(self.min_m + d, self.max_m + d)

    def extended(self, direction: ArrayLike, backward_m: float = 0.0, forward_m: float = 0.0) -> AABB:
        """The box swept from ``-backward_m`` to ``+forward_m`` along a direction.

        Args:
            direction: the motion direction (3,); normalised here.
            backward_m: sweep length against the direction (≥ 0).
            forward_m: sweep length along the direction (≥ 0).
        """
        if backward_m < 0.0 or forward_m < 0.0:
            raise ValueError("extension lengths must be non-negative")
        d = _unit(direction)
        a, b = -backward_m * d, forward_m * d
        return AABB(self.min_m + np.minimum(a, b), self.max_m + np.maximum(a, b))

    def intersection(self, other: AABB) -> AABB:
        """The common part (maybe empty, see :attr:`is_empty`)."""
        return AABB(np.maximum(self.min_m, other.min_m), np.minimum(self.max_m, other.max_m))

    def contains(self, points: ArrayLike) -> BoolArray:
        """Which points (n, 3) lie inside or on the box: mask (n,)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return np.all((p >= self.min_m) & (p <= self.max_m), axis=1)


@dataclass(frozen=True, eq=False)
class BoxUnion:
    """A union of k AABBs (k may be 0: the empty set).

    Attributes:
        mins_m: lower corners (k, 3).
        maxs_m: upper corners (k, 3).
    """

    mins_m: FloatArray
    maxs_m: FloatArray

    def __post_init__(self) -> None:
        lo = np.asarray(self.mins_m, dtype=float).reshape(-1, 3)
        hi = np.asarray(self.maxs_m, dtype=float).reshape(-1, 3)
        if lo.shape != hi.shape:
            raise ValueError(f"mins {lo.shape} and maxs {hi.shape} differ")
        keep = np.all(lo <= hi, axis=1)  # empty boxes add nothing
        object.__setattr__(self, "mins_m", lo[keep])
        object.__setattr__(self, "maxs_m", hi[keep])

    @staticmethod
    def of(boxes: Sequence[AABB]) -> BoxUnion:
        """The union of some boxes."""
        if not boxes:
            return BoxUnion(np.zeros((0, 3)), np.zeros((0, 3)))
        return BoxUnion(np.stack([b.min_m for b in boxes]), np.stack([b.max_m for b in boxes]))

    def __len__(self) -> int:
        return int(self.mins_m.shape[0])

    def boxes(self) -> list[AABB]:
        """The member boxes."""
        return [AABB(lo, hi) for lo, hi in zip(self.mins_m, self.maxs_m, strict=True)]

    def union(self, other: BoxUnion) -> BoxUnion:
        """This ∪ other."""
        return BoxUnion(np.vstack([self.mins_m, other.mins_m]), np.vstack([self.maxs_m, other.maxs_m]))

    def intersection(self, other: BoxUnion) -> BoxUnion:
        """This ∩ other: the pairwise intersections of the member boxes."""
        lo = np.maximum(self.mins_m[:, None, :], other.mins_m[None, :, :]).reshape(-1, 3)
        hi = np.minimum(self.maxs_m[:, None, :], other.maxs_m[None, :, :]).reshape(-1, 3)
        return BoxUnion(lo, hi)

    def contains(self, points: ArrayLike) -> BoolArray:
        """Which points (n, 3) lie in at least one member box: mask (n,)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if len(self) == 0:
            return np.zeros(len(p), dtype=bool)
        inside = (p[:, None, :] >= self.mins_m[None]) & (p[:, None, :] <= self.maxs_m[None])
        return np.asarray(np.any(np.all(inside, axis=2), axis=1))


@dataclass(frozen=True)
class AreaConfig:
    """Extension lengths of the areas.

    Attributes:
        motion_dir: the belt's motion direction (3,) in the world frame.
        target_backward_m: how far the target's AABB is swept against the motion (the blue area).
        neighbour_backward_m: how far each neighbour's AABB is swept against the motion (red).
        neighbour_forward_m: how far each neighbour's AABB is swept along the motion (red).
        margin_m: every AABB is inflated by this before sweeping.
    """

    motion_dir: tuple[float, float, float] = (1.0, 0.0, 0.0)
    target_backward_m: float = 0.30
    neighbour_backward_m: float = 0.30
    neighbour_forward_m: float = 0.30
    margin_m: float = 0.0

    def __post_init__(self) -> None:
        if min(self.target_backward_m, self.neighbour_backward_m, self.neighbour_forward_m) < 0.0:
            raise ValueError("area extension lengths must be non-negative")


@dataclass(frozen=True, eq=False)
class PlanningAreas:
    """The areas of one target among its neighbours.

    Attributes:
        blue: the target's extended AABB.
        red: the neighbours' extended AABBs.
    """

    blue: AABB
    red: BoxUnion

    @property
    def collision(self) -> BoxUnion:
        """blue ∪ red."""
        return BoxUnion.of([self.blue]).union(self.red)

    @property
    def overlap(self) -> BoxUnion:
        """blue ∩ red."""
        return BoxUnion.of([self.blue]).intersection(self.red)

    def in_collision_area(self, points: ArrayLike) -> BoolArray:
        """Mask (n,) of points (n, 3) inside blue ∪ red."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return self.blue.contains(p) | self.red.contains(p)

    def in_overlap_area(self, points: ArrayLike) -> BoolArray:
        """Mask (n,) of points (n, 3) inside blue ∩ red."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        return self.blue.contains(p) & self.red.contains(p)


def planning_areas(
    target: AABB, neighbours: Sequence[AABB], config: AreaConfig | None = None
) -> PlanningAreas:
    """The blue and red areas of a target among its neighbours (Fig. 3).

    Args:
        target: the target's AABB.
        neighbours: the other objects' AABBs (the ones still on the belt).
        config: extension lengths and motion direction.
    """
    cfg = config or AreaConfig()
    blue = target.inflated(cfg.margin_m).extended(cfg.motion_dir, backward_m=cfg.target_backward_m)
    red = BoxUnion.of(
        [
            n.inflated(cfg.margin_m).extended(
                cfg.motion_dir, backward_m=cfg.neighbour_backward_m, forward_m=cfg.neighbour_forward_m
            )
            for n in neighbours
        ]
    )
    return PlanningAreas(blue, red)


def _unit(v: ArrayLike) -> FloatArray:
    d = np.asarray(v, dtype=float).reshape(3)
    n = float(np.linalg.norm(d))
    if n < 1e-12:
        raise ValueError("direction must be non-zero")
    return d / n
