"""Dense arrangement of upright objects on the belt, by their footprints.

Objects stand upright in their canonical frames (resting on z = 0), so each one's footprint on the belt
is the convex hull of its vertices projected on x-y, rotated by its yaw. Objects are added one at a
time: a random yaw, a random direction from the cluster's centre, and a bisection along that direction
for the position where the gap to the nearest placed footprint equals a drawn target (1-5 mm by
default), so every object nearly touches at least one other. Positions that leave the belt's width are
redrawn. Physics settles the result afterwards (``scenarios.settle``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.affinity import rotate, translate
from shapely.geometry import MultiPoint, Polygon

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.objects.model import ObjectModel


@dataclass(frozen=True)
class ArrangeConfig:
    """How clutter is packed.

    Attributes:
        gap_min_m: smallest gap drawn between an object and its nearest neighbour.
        gap_max_m: largest gap drawn (≤ 1 cm keeps the clutter "dense" as the paper's).
        belt_margin_m: free border kept along both belt edges.
        max_tries: direction draws per object before giving up.
    """

    gap_min_m: float = 0.001
    gap_max_m: float = 0.005
    belt_margin_m: float = 0.02
    max_tries: int = 200


def footprint(model: ObjectModel) -> Polygon:
    """The object's footprint (its x-y convex hull) in its canonical frame."""
    hull = MultiPoint(np.asarray(model.mesh.vertices)[:, :2]).convex_hull
    if not isinstance(hull, Polygon):
        raise InputDataError(f"object '{model.model_id}' has a degenerate footprint")
    return shapely.simplify(hull, 0.0005)


def arrange(
    models: Sequence[ObjectModel],
    center_xy_m: tuple[float, float],
    belt_width_m: float,
    rng: np.random.Generator,
    config: ArrangeConfig | None = None,
    belt_top_z_m: float = 0.0,
) -> list[NDArray[np.float64]]:
    """Poses ``T_world_object`` (4, 4) packing ``models`` densely around ``center_xy_m`` on the belt.

    Args:
        models: objects in placement order.
        center_xy_m: where the clutter is centred (x along the belt, y across).
        belt_width_m: usable belt width (the belt's centre line is ``center_xy_m[1]``).
        rng: source of every random choice.
        config: packing settings.
        belt_top_z_m: height of the belt surface.

    Raises:
        InputDataError: an object cannot be placed within the belt's width.
    """
    cfg = config or ArrangeConfig()
    usable_width = belt_width_m - 2.0 * cfg.belt_margin_m
    placed: list[Polygon] = []
    local: list[tuple[float, float, float]] = []  # (x, y, yaw) around the cluster's own origin
    for model in models:
        base = footprint(model)
        for _ in range(cfg.max_tries):
            yaw = float(rng.uniform(-math.pi, math.pi)) if model.symmetry == "none" else 0.0
            shape = rotate(base, yaw, origin=(0.0, 0.0), use_radians=True)
            gap = float(rng.uniform(cfg.gap_min_m, cfg.gap_max_m))
            if not placed:
                xy = np.zeros(2)
            else:
                centroid = shapely.union_all(placed).centroid
                phi = float(rng.uniform(-math.pi, math.pi))
                found = _slide_in(shape, placed, np.array([centroid.x, centroid.y]), phi, gap)
                if found is None:
                    continue
                xy = found
            moved = translate(shape, float(xy[0]), float(xy[1]))
            _, lo_y, _, hi_y = shapely.union_all([*placed, moved]).bounds
            if hi_y - lo_y > usable_width:
                continue
            placed.append(moved)
            local.append((float(xy[0]), float(xy[1]), yaw))
            break
        else:
            raise InputDataError(
                f"could not place '{model.model_id}' in a {belt_width_m:.2f} m wide belt after "
                f"{cfg.max_tries} tries; use fewer or smaller objects"
            )
    lo_x, lo_y, hi_x, hi_y = shapely.union_all(placed).bounds
    shift = np.array(center_xy_m) - np.array([(lo_x + hi_x) / 2.0, (lo_y + hi_y) / 2.0])
    return [make_transform(rot_z(yaw), [x + shift[0], y + shift[1], belt_top_z_m]) for x, y, yaw in local]


def _slide_in(
    shape: Polygon, placed: list[Polygon], center: NDArray[np.float64], phi: float, gap_m: float
) -> NDArray[np.float64] | None:
    """Position along direction ``phi`` from ``center`` where the nearest gap to ``placed`` is ``gap_m``."""
    direction = np.array([math.cos(phi), math.sin(phi)])
    union = shapely.union_all(placed)

    def gap_at(s: float) -> float:
        p = center + s * direction
        return float(union.distance(translate(shape, float(p[0]), float(p[1]))))

    far = 2.0
    if gap_at(0.0) >= gap_m or gap_at(far) < gap_m:
        return None  # the centre is free (a hole in the cluster) or the direction never clears it
    lo, hi = 0.0, far  # gap_at(lo) is 0 (overlapping the cluster), gap_at(hi) >= gap_m
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if gap_at(mid) < gap_m:
            lo = mid
        else:
            hi = mid
    return center + hi * direction
