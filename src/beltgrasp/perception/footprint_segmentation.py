"""Instances from the clutter's footprint on the belt: a top-down height map, split at necks and steps.

The global view looks at the clutter obliquely, so in the image two touching objects of one colour and
one height overlap with no edge between them. Seen from straight above they do not: every object stands
on the belt on a footprint of its own, and two footprints that touch meet at a neck (two cans touch at a
point; a can beside a box along a line shorter than either is wide). So the points above the belt are
dropped onto a grid on the belt's plane, keeping the highest at each cell, and the occupied cells are
split there:

1. **At necks.** A watershed on the distance to the footprint's rim, from its *h-maxima*: cores that
   stand at least ``neck_depth_m`` above the pass to any higher core (Soille, *Morphological Image
   Analysis*, 2003, ch. 6; two peaks of one height with a shallow dip between are one core). One
   convex footprint has one core; two joined by a neck have two.
   A split that cut one elongated footprint in two (its ridge dips more than ``neck_depth_m`` where
   a partial view narrowed its outline) is undone: neighbouring pieces of one height whose pass is
   at least ``wide_neck_ratio`` of the smaller core are joined, since two objects meet far lower.
2. **At steps.** Within each piece, cells atop a height jump of more than ``step_m`` cut it apart
   (a fruit by a tall box, a can leaning on one). A part mostly enclosed by another one (the inside of
   a mug within its rim) goes back to it, and so does a higher part lying partly against a lower one
   (a bottle's neck on its shoulder, however little of the shoulder the view shows).

Before both, circles are completed: a hollow object's floor lies at the belt, below the foreground,
so a cup leaves only a ring one wall thick (or the arc of it the view shows), with no core to split
at. Circles found by RANSAC on the thin cells are filled at their rim's height. On the 150 global
views this took the count right from 65% to 77% (median IoU 0.905 to 0.917, p10 0.25 to 0.57).

Each pixel then takes the label of its point's cell. What it cannot do: two boxes of one height side by
side with flush faces have one footprint with no neck and no step, and stay one instance; three cans
of one height in a tight triangle leave a pocket between them smaller than a cell, so their footprint
is one blob whose single core is its middle; an object lying on another is cut from it only where
their heights differ. A ball against a flat can of about its height meets it at a neck too shallow
to split; when the frame's colours are known, a piece whose height map has two tops of two colours
is split last (:mod:`.colour_tops`), which parts them. Over the 150 global views (D435 depth) the
count is right in 89% of views (86% without the colour split): 7% are under-split (mostly objects
hidden behind a taller one but for a sliver, the smallest blocks, flush boxes) and 4% over-split.

Tried and not kept: a watershed on the height alone, splitting pieces with two tops standing 10-15 mm
above the valley between them. It separated balls from cans, but split partly seen cups at their
floor as often (83% -> 78%, or no change when restricted to cuts at necks); the colour split asks for
both cues. Joining parts whose common
border has no height jump (one surface cut apart by another's step ring) joined touching objects as
often as it mended shoulders (81% -> 79%).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from beltgrasp.errors import ConfigError
from beltgrasp.perception.colour_tops import ColourTopsConfig, cell_chroma, split_at_colour_tops
from beltgrasp.perception.watershed import flood_from_markers, h_maxima


@dataclass(frozen=True)
class FootprintConfig:
    """The height map and its splitting.

    Attributes:
        cell_m: the height map's cell size on the belt.
        min_points_per_cell: cells with fewer points are empty (flying pixels and depth noise are sparse).
        min_area_m2: pieces of footprint smaller than this are not objects (noise, slivers).
        neck_depth_m: two cores are separate objects when each stands this far (distance to the rim)
            above the neck between them; smaller dips are the ripples of one footprint's outline.
        min_core_m: a core at least this far from the rim (an object at least twice as wide).
        step_m: a height jump between neighbouring cells larger than this cuts a piece, at the
            jump's higher cell. Set above a bottle's rise from shoulder to neck (25 mm on the
            built-in bottles). On the 150 global views the count was right in 83% at 25 mm, 86% at
            30-35 mm, 85% at 40 mm.
        min_step_part_m2: a part cut off at a step is an object when at least this large. It is below
            ``min_area_m2`` because a part beside a taller object shows only its top (a 2 cm block by
            a bottle). On the same views: 83% at 3 cm^2 (slivers of walls come back as objects),
            86% at 4, 85% at 6.
        enclosed_share: a part cut off at a step whose rim lies this much against one other part goes
            back to it.
        on_top_share: ... and so does a part that stands higher than the part its rim lies this much
            against (a bottle's neck on its shoulder). Two objects meet at a step along less of the
            taller one's rim (a fruit by a tall box). On 36 global views of the real-scan family the
            count was right in 78% against 69% when the higher part also had to be the smaller
            (the 150 built-in views unchanged, 89%); at 0.2 the built-in views gained two bottles
            (91%) and the real-scan views lost two blocks to the bottles beside them (75%).
        wide_neck_ratio: two watershed pieces whose pass (the rim distance where they meet) is at
            least this share of the smaller one's core are one object: the ridge of an elongated
            footprint (a box, a bottle) dips more than ``neck_depth_m`` along its length, while two
            objects meet at a pass far below either core. 0 keeps every piece.
        join_height_m: ... and only pieces whose tops (90th percentile of height) differ by at most
            this, or by ``join_height_share`` of the taller one, are joined (two halves of one box
            have one height; a cup beside a box does not).
        join_height_share: see ``join_height_m``.
        join_min_core_m: ... and only pieces whose cores lie at least this far from the rim: the thin
            arcs of a cup's rim (all the height map sees of a hollow object) meet at passes as wide as
            themselves.
        rim_radius_m: (smallest, largest) radius of the circles completed from thin arcs (a cup's
            wall, the visible crescent of a ball's or a fruit's outline); None completes none.
        rim_open_m: cells an opening by a disc of this radius removes are the thin ones searched.
        rim_min_cells: a circle needs at least this many thin cells on it (within one cell).
        rim_min_arc_share: ... spread over at least this share of its circumference (of 36 sectors).
        rim_max_circles: at most this many circles per frame.
        rim_wall_m: the thin cells this near a circle found are its wall, and are not searched again.
        rim_ransac_iterations: three-cell samples drawn per circle.
        colour_tops: a piece with two tops of different colours is split in two
            (:mod:`.colour_tops`; needs the points' colours); None never splits so.
    """

    cell_m: float = 0.004
    min_points_per_cell: int = 2
    min_area_m2: float = 6e-4
    neck_depth_m: float = 0.005
    min_core_m: float = 0.012
    step_m: float = 0.03
    enclosed_share: float = 0.6
    on_top_share: float = 0.3
    wide_neck_ratio: float = 0.8
    join_height_m: float = 0.015
    join_height_share: float = 0.1
    join_min_core_m: float = 0.02
    rim_radius_m: tuple[float, float] | None = (0.02, 0.07)
    rim_open_m: float = 0.008
    rim_min_cells: int = 25
    rim_min_arc_share: float = 0.3
    rim_max_circles: int = 8
    rim_wall_m: float = 0.012
    rim_ransac_iterations: int = 300
    min_step_part_m2: float = 4e-4
    colour_tops: ColourTopsConfig | None = field(default_factory=ColourTopsConfig)

    def __post_init__(self) -> None:
        for name in ("cell_m", "min_area_m2", "neck_depth_m", "min_core_m", "step_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"FootprintConfig.{name} must be positive, got {value}")
        if self.min_points_per_cell < 1 or not 0.0 < self.enclosed_share <= 1.0:
            raise ConfigError("FootprintConfig: min_points_per_cell >= 1 and enclosed_share in (0, 1]")


_K3 = np.ones((3, 3), np.uint8)


class HeightMap:
    """The highest point above the belt in each cell of a grid on the belt's plane (world x, y).

    Args:
        points_world: (n, 3) points in the world frame.
        belt_top_z_m: the belt's top surface.
        config: the grid.
        rgb: (n, 3) the points' colours (8-bit RGB), if known: the cells' chroma (``chroma``, NaN
            where a cell holds no point; computed when ``config.colour_tops`` is set) lets
            :func:`split_footprint` split two tops of two colours.
    """

    def __init__(
        self,
        points_world: NDArray[np.float64],
        belt_top_z_m: float,
        config: FootprintConfig,
        rgb: NDArray[np.uint8] | None = None,
    ) -> None:
        c = config
        self.config = config
        self.origin_xy_m = points_world[:, :2].min(axis=0) - 3 * c.cell_m
        self.cells = np.floor((points_world[:, :2] - self.origin_xy_m) / c.cell_m).astype(np.int64)
        shape = tuple(int(v) for v in self.cells.max(axis=0) + 4)
        height = np.zeros(shape, np.float32)
        np.maximum.at(height, (self.cells[:, 0], self.cells[:, 1]), (points_world[:, 2] - belt_top_z_m))
        count = np.zeros(shape, np.int32)
        np.add.at(count, (self.cells[:, 0], self.cells[:, 1]), 1)
        seen = count >= c.min_points_per_cell
        # Close the sampling gaps of a surface seen at a slant, then drop specks and small pieces.
        occupied = cv2.morphologyEx(seen.astype(np.uint8), cv2.MORPH_CLOSE, _K3)
        occupied = cv2.morphologyEx(occupied, cv2.MORPH_OPEN, _K3)
        n, found = cv2.connectedComponents(occupied, connectivity=4)
        pieces = np.asarray(found, dtype=np.int32)
        area = np.bincount(pieces.ravel(), minlength=n) * c.cell_m**2
        self.occupied: NDArray[np.bool_] = (pieces > 0) & (area[pieces] >= c.min_area_m2)
        self.height_m: NDArray[np.float32] = np.where(seen, height, 0.0).astype(np.float32)
        self.chroma: NDArray[np.float32] | None = None
        if rgb is not None:
            if np.shape(rgb) != (len(points_world), 3):
                raise ValueError(
                    "HeightMap: rgb must give one 8-bit RGB colour per point, shape "
                    f"({len(points_world)}, 3); got {np.shape(rgb)}"
                )
            if c.colour_tops is not None:  # only the colour split reads it
                self.chroma = cell_chroma(self.cells, rgb, shape)
        if c.rim_radius_m is not None:
            self._complete_rims(*c.rim_radius_m)

    def _complete_rims(self, r_min_m: float, r_max_m: float) -> None:
        """Fill the discs that thin circular arcs outline: a hollow object's footprint.

        A cup's floor lies at the belt, below the foreground, so the height map sees only its wall:
        a ring one wall thick, or the arc of it the view shows. With no core, the watershed cannot
        split touching cups, and an arc alone is dropped. The arcs are found by RANSAC on the thin
        cells (what an opening by a disc removes), and each circle found is filled at its rim's height.
        """
        c = self.config
        occ = self.occupied.astype(np.uint8)
        k = round(c.rim_open_m / c.cell_m)
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
        thin = self.occupied & ~cv2.morphologyEx(occ, cv2.MORPH_OPEN, disc).astype(bool)
        ij = np.argwhere(thin).astype(np.float64)
        rng = np.random.default_rng(0)
        r_min, r_max = r_min_m / c.cell_m, r_max_m / c.cell_m
        ii, jj = np.indices(self.occupied.shape)
        for _ in range(c.rim_max_circles):
            if len(ij) < c.rim_min_cells:
                break
            # The best circle covers most of its circumference (a circle through parts of three cups
            # gathers as many cells as one cup's, spread over less of itself), then has most cells.
            best: tuple[float, int, NDArray[np.float64], float, NDArray[np.bool_]] | None = None
            for _ in range(c.rim_ransac_iterations):
                p1, p2, p3 = ij[rng.choice(len(ij), 3, replace=False)]
                circle = _circle_through(p1, p2, p3)
                if circle is None or not r_min <= circle[1] <= r_max:
                    continue
                centre, radius = circle
                near = np.abs(np.hypot(*(ij - centre).T) - radius) <= 1.0
                n = int(near.sum())
                if n < c.rim_min_cells:
                    continue
                angles = np.arctan2(ij[near, 1] - centre[1], ij[near, 0] - centre[0])
                covered = len(np.unique(np.floor((angles + np.pi) / (2 * np.pi) * 36))) / 36.0
                if best is None or (covered, n) > (best[0], best[1]):
                    best = (covered, n, centre, radius, near)
            if best is None or best[0] < c.rim_min_arc_share:
                break
            _, _, centre, radius, near = best
            rim_height = float(np.median(self.height_m[ij[near, 0].astype(int), ij[near, 1].astype(int)]))
            inside = np.hypot(ii - centre[0], jj - centre[1]) <= radius
            fill = inside & (self.height_m < 0.5 * rim_height)
            self.height_m[fill] = rim_height
            self.occupied |= inside
            # The whole wall goes, not only the cells on the circle: its other cells would be found
            # again as circles of about the same radius.
            ij = ij[np.abs(np.hypot(*(ij - centre).T) - radius) > c.rim_wall_m / c.cell_m]

    def labels_of_points(self, cell_labels: NDArray[np.int32]) -> NDArray[np.int32]:
        """Each point's label: its cell's, or the nearest labelled cell's within two cells (0 if none)."""
        if not (cell_labels > 0).any():
            return np.zeros(len(self.cells), np.int32)
        distance, (ni, nj) = ndimage.distance_transform_edt(cell_labels == 0, return_indices=True)
        nearest = np.where(distance <= 2.0, cell_labels[ni, nj], 0)
        return np.asarray(nearest[self.cells[:, 0], self.cells[:, 1]], dtype=np.int32)


def _circle_through(
    p1: NDArray[np.float64], p2: NDArray[np.float64], p3: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float] | None:
    """The circle (centre, radius) through three points, or None when they are nearly collinear."""
    (ax, ay), (bx, by), (cx, cy) = p1, p2, p3
    d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
    if abs(d) < 1e-9:
        return None
    a2, b2, c2 = ax * ax + ay * ay, bx * bx + by * by, cx * cx + cy * cy
    ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / d
    uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / d
    centre = np.array([ux, uy])
    return centre, float(np.hypot(ax - ux, ay - uy))


def split_footprint(height_map: HeightMap) -> NDArray[np.int32]:
    """Labels (per cell, 0 = empty) of the objects in the height map: split at necks, then at steps,
    then where two tops differ in colour (when the height map knows its points' colours)."""
    c = height_map.config
    occupied = height_map.occupied
    rim_distance_m = cv2.distanceTransform(occupied.astype(np.uint8), cv2.DIST_L2, 5) * c.cell_m
    cores = h_maxima(rim_distance_m, c.neck_depth_m) & (rim_distance_m >= c.min_core_m)
    markers, n = ndimage.label(cores, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros(occupied.shape, np.int32)
    pieces = flood_from_markers(rim_distance_m, markers.astype(np.int32), occupied)
    if c.wide_neck_ratio > 0.0:
        pieces = _join_at_wide_necks(pieces, rim_distance_m, height_map.height_m, c)
    pieces = _split_at_steps(pieces, height_map)
    if c.colour_tops is None or height_map.chroma is None:
        return pieces
    return split_at_colour_tops(pieces, height_map.height_m, height_map.chroma, c.cell_m, c.colour_tops)


def _join_at_wide_necks(
    pieces: NDArray[np.int32],
    rim_distance_m: NDArray[np.float32],
    height_m: NDArray[np.float32],
    c: FootprintConfig,
) -> NDArray[np.int32]:
    """Join neighbouring pieces of one height whose pass is at least ``c.wide_neck_ratio`` of the
    smaller piece's core."""
    n = int(pieces.max())
    if n < 2:
        return pieces
    core = ndimage.maximum(rim_distance_m, pieces, index=np.arange(n + 1))
    top = np.zeros(n + 1)
    for i in range(1, n + 1):
        seen = height_m[(pieces == i) & (height_m > 0)]
        top[i] = float(np.percentile(seen, 90)) if seen.size else 0.0
    passes: dict[tuple[int, int], float] = {}
    for axis in (0, 1):
        a = pieces if axis == 0 else pieces.T
        r = rim_distance_m if axis == 0 else rim_distance_m.T
        la, lb = a[:-1], a[1:]
        meet = (la > 0) & (lb > 0) & (la != lb)
        if not meet.any():
            continue
        low = np.minimum(r[:-1][meet], r[1:][meet])
        for x, y, v in zip(la[meet].tolist(), lb[meet].tolist(), low.tolist(), strict=True):
            key = (min(x, y), max(x, y))
            passes[key] = max(passes.get(key, 0.0), v)
    root = list(range(n + 1))
    for (x, y), pass_m in sorted(passes.items(), key=lambda kv: -kv[1]):
        same_height = abs(top[x] - top[y]) <= max(c.join_height_m, c.join_height_share * max(top[x], top[y]))
        solid = min(core[x], core[y]) >= c.join_min_core_m
        if solid and same_height and pass_m >= c.wide_neck_ratio * min(core[x], core[y]):
            root[_root_of(root, x)] = _root_of(root, y)
    relabel = np.array([_root_of(root, i) for i in range(n + 1)], dtype=np.int32)
    return relabel[pieces]


def _split_at_steps(pieces: NDArray[np.int32], height_map: HeightMap) -> NDArray[np.int32]:
    c = height_map.config
    h = height_map.height_m
    filled = np.where(h > 0, h, cv2.dilate(h, _K3))  # sampling holes take their neighbours' height
    step = np.zeros(h.shape, bool)
    for axis in (0, 1):
        rise = np.diff(filled, axis=axis, append=np.take(filled, [-1], axis=axis))
        # Only the higher cell of each jump is cut: the top edge of the wall. Cutting both sides
        # closed the narrow strip of a bottle's shoulder beside its neck, leaving a piece of shoulder
        # as an object of its own (on the 150 global views, the count right 77% -> 81%).
        step |= np.roll(rise > c.step_m, 1, axis=axis) | (rise < -c.step_m)
    min_cells = c.min_step_part_m2 / c.cell_m**2
    out = np.zeros_like(pieces)
    next_label = 1
    for label in np.unique(pieces[pieces > 0]):
        region = pieces == label
        n, parts = cv2.connectedComponents((region & ~step).astype(np.uint8), connectivity=4)
        sizes = np.bincount(parts[region], minlength=n)
        big = [k for k in range(1, n) if sizes[k] >= min_cells]
        if len(big) < 2:
            out[region] = next_label
            next_label += 1
            continue
        seeds = np.zeros_like(pieces)
        for i, k in enumerate(big, start=1):
            seeds[parts == k] = i
        # The cut cells and slivers go to the nearest big part.
        _, (ni, nj) = ndimage.distance_transform_edt(seeds == 0, return_indices=True)
        grown = np.where(region, seeds[ni, nj], 0)
        root = list(range(len(big) + 1))
        for i in range(1, len(big) + 1):
            part = grown == i
            rim = cv2.dilate(part.astype(np.uint8), _K3).astype(bool) & ~part
            if not rim.any():
                continue
            against = np.bincount(grown[rim], minlength=len(big) + 1)
            other = int(np.argmax(against[1:])) + 1
            if other == i:
                continue
            share = against[other] / rim.sum()
            # Higher and lying this much against it: what stands on it (a bottle's neck and cap on
            # its shoulder), whichever is larger. Seen obliquely, a partly hidden bottle's shoulder
            # shows as a crescent smaller than its top, and asking the higher part to be the smaller
            # cut it off.
            on_top = share >= c.on_top_share and np.median(filled[part]) > np.median(filled[grown == other])
            if share >= c.enclosed_share or on_top:
                root[_root_of(root, i)] = _root_of(root, other)
        new_label: dict[int, int] = {}
        for i in range(1, len(big) + 1):
            r = _root_of(root, i)
            if r not in new_label:
                new_label[r] = next_label
                next_label += 1
            out[grown == i] = new_label[r]
    return out


def _root_of(root: list[int], a: int) -> int:
    """The representative of ``a`` in a union-find forest."""
    while root[a] != a:
        a = root[a]
    return a
