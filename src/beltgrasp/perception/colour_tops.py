"""Split a footprint piece whose two tops differ in colour: a ball against a flat can.

A ball lying against a flat can of about its height meets it at a neck too shallow for the footprint's
watershed (:mod:`.footprint_segmentation`), and in the oblique view the ball's near surface runs into
the can's far edge with no depth jump. What still tells them apart is the pair of cues together: the
height map has two tops with a valley between them, and the two sides have different colours.

Either cue alone splits too much. A watershed on height alone split partly seen cups at their floor
(the count right went from 83% to 78% on the 150 global views); colour alone cut the twin's shaded
faces and would cut a real scan's printed label. A cup's floor and rim, a label and the can it is
printed on, share either their height (no valley) or their colour, so the two together leave them whole.

So each piece's tops are its height map's h-maxima of depth ``depth_m``; the piece is flooded from
them on height, and the flooded parts of at least ``min_area_m2`` are grouped by the chroma of their
points (the a-b plane of CIELAB, which shading moves far less than it moves RGB). Two or more groups
are separate objects; smaller parts go to the nearest group.

On the 150 global views with D435 depth (``benchmarks/segmentation.py``), the count right went from
86.0% to 89.3%: the five P3-C5 views whose ball lies against the flat can, and no view lost. The views
with the count right and every instance matched at IoU >= 0.5 went from 80.0% to 82.7%. See
:class:`ColourTopsConfig` for the settings measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from beltgrasp.errors import ConfigError
from beltgrasp.perception.watershed import flood_from_markers, h_maxima


@dataclass(frozen=True)
class ColourTopsConfig:
    """When two tops of one footprint piece are two objects.

    Attributes:
        depth_m: a top stands at least this far above the valley to any higher top (h-maxima of the
            height map). On the 150 global views, before a part needed points in a quarter of its
            cells: count right 89.3% at 5 mm, 90.0% at 4 mm, 88.7% at 3 mm (cups' rims and fruit
            ripples are tops there). The 90.0% held one view whose count was right by two errors (a
            cup split, a block lost); that rule, which keeps a part whose colour rests on few points
            from splitting, ends it (89.3% at 4 mm).
        min_area_m2: a top's flooded part is an object only when at least this large (11 cm², 70 cells of
            4 mm). Smaller parts are slivers of a neighbour's colour at the rim (flying pixels carry the
            colours of both sides): at 4.5 cm² five views that were right were over-split, at 16 cm²
            three P3-C5 balls stayed merged.
        min_chroma_distance: parts whose median (a, b) differ by at least this (CIELAB units) are of
            different colours. 12 over-split one more view than 20.
    """

    depth_m: float = 0.004
    min_area_m2: float = 1.1e-3
    min_chroma_distance: float = 20.0

    def __post_init__(self) -> None:
        for name in ("depth_m", "min_area_m2", "min_chroma_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"ColourTopsConfig.{name} must be positive, got {value}")


def cell_chroma(
    cells: NDArray[np.int64], rgb: NDArray[np.uint8], shape: tuple[int, ...]
) -> NDArray[np.float32]:
    """The mean CIELAB (a, b) of the points in each cell, (rows, cols, 2); NaN where a cell has none.

    Args:
        cells: (n, 2) the cell of each point.
        rgb: (n, 3) each point's colour, 8-bit RGB.
        shape: the grid's shape.
    """
    lab = cv2.cvtColor(np.ascontiguousarray(rgb, np.uint8).reshape(-1, 1, 3), cv2.COLOR_RGB2LAB)
    ab = lab.reshape(-1, 3)[:, 1:].astype(np.float64) - 128.0
    total = np.zeros((*shape, 2))
    count = np.zeros(shape)
    np.add.at(total, (cells[:, 0], cells[:, 1]), ab)
    np.add.at(count, (cells[:, 0], cells[:, 1]), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return (total / count[..., None]).astype(np.float32)


def split_at_colour_tops(
    pieces: NDArray[np.int32],
    height_m: NDArray[np.float32],
    chroma: NDArray[np.float32],
    cell_m: float,
    config: ColourTopsConfig,
) -> NDArray[np.int32]:
    """Cell labels with every piece whose tops differ in colour split into one piece per colour.

    Args:
        pieces: (rows, cols) cell labels, 0 = empty.
        height_m: the height map (0 where nothing was seen).
        chroma: :func:`cell_chroma` of the same grid.
        cell_m: the grid's cell size.
        config: the settings.
    """
    out = pieces.copy()
    next_label = int(pieces.max()) + 1
    min_cells = config.min_area_m2 / cell_m**2
    seen = np.isfinite(chroma[..., 0])
    for label in np.unique(pieces[pieces > 0]):
        region = pieces == label
        height = np.where(region, height_m, 0.0).astype(np.float32)
        markers, n = ndimage.label(h_maxima(height, config.depth_m) & region, structure=np.ones((3, 3)))
        if n < 2:
            continue
        # Flooded over the cells that hold points (a cup's completed floor holds none), the rest going
        # to the nearest part. (Flooding the whole piece got one view fewer right before the rule on
        # observed cells below; with it, the same views.)
        flooded = flood_from_markers(height, markers.astype(np.int32), region & (seen | (markers > 0)))
        parts = _fill_from_nearest(flooded, region)
        sizes = np.bincount(parts[region], minlength=n + 1)
        # Its colour is the median over the cells that hold points, a quarter of it at least (the
        # flood also hands a part cells that hold none, such as a cup's completed floor).
        observed = np.bincount(parts[region & seen], minlength=n + 1)
        big = sorted(
            (k for k in range(1, n + 1) if sizes[k] >= min_cells and observed[k] >= min_cells / 4),
            key=lambda k: -sizes[k],
        )
        if len(big) < 2:
            continue
        groups = _group_by_chroma(big, parts, chroma, seen, config.min_chroma_distance)
        if len(groups) < 2:
            continue
        seeds = np.zeros_like(parts)
        for g, members in enumerate(groups, start=1):
            seeds[np.isin(parts, members)] = g
        seeds = _fill_from_nearest(seeds, region)
        for g in range(2, len(groups) + 1):
            out[seeds == g] = next_label
            next_label += 1
    return out


def _group_by_chroma(
    parts: list[int],
    labels: NDArray[np.int32],
    chroma: NDArray[np.float32],
    seen: NDArray[np.bool_],
    min_distance: float,
) -> list[list[int]]:
    """The parts (largest first) grouped greedily: each joins the first group whose first part's median
    chroma is nearer than ``min_distance``, or starts a group."""
    median = {k: np.median(chroma[(labels == k) & seen], axis=0) for k in parts}
    groups: list[list[int]] = []
    for k in parts:
        for group in groups:
            if float(np.linalg.norm(median[group[0]] - median[k])) < min_distance:
                group.append(k)
                break
        else:
            groups.append([k])
    return groups


def _fill_from_nearest(labels: NDArray[np.int32], region: NDArray[np.bool_]) -> NDArray[np.int32]:
    """``labels`` with the unlabelled cells of ``region`` given the nearest label."""
    if not (region & (labels == 0)).any():
        return np.where(region, labels, 0)
    _, (ni, nj) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    return np.where(region, labels[ni, nj], 0).astype(np.int32)
