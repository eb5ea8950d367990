"""Footprint splitting on height maps of points sampled from shapes standing on the belt (z = 0)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from beltgrasp.errors import ConfigError
from beltgrasp.perception.footprint_segmentation import FootprintConfig, HeightMap, split_footprint
from beltgrasp.perception.watershed import h_maxima

STEP_M = 0.0015  # sample spacing of the synthetic surfaces, finer than a 4 mm cell


def _grid(x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    x, y = np.meshgrid(np.arange(x0, x1, STEP_M), np.arange(y0, y1, STEP_M), indexing="ij")
    return np.stack([x.ravel(), y.ravel()], axis=1)


def disc(cx: float, cy: float, r: float, height: float) -> np.ndarray:
    xy = _grid(cx - r, cx + r, cy - r, cy + r)
    xy = xy[np.hypot(xy[:, 0] - cx, xy[:, 1] - cy) <= r]
    return np.column_stack([xy, np.full(len(xy), height)])


def box(x0: float, x1: float, y0: float, y1: float, height: float) -> np.ndarray:
    xy = _grid(x0, x1, y0, y1)
    return np.column_stack([xy, np.full(len(xy), height)])


def labels_of(points: np.ndarray, config: FootprintConfig | None = None) -> tuple[np.ndarray, HeightMap]:
    height_map = HeightMap(points, 0.0, config or FootprintConfig())
    return height_map.labels_of_points(split_footprint(height_map)), height_map


def test_cans_of_one_height_touching_in_a_row_are_one_object_each():
    r = 0.033
    centres = [(0.0, 0.0), (2 * r, 0.0), (4 * r, 0.01)]  # each touches the next at a point
    points = np.vstack([disc(x, y, r, 0.12) for x, y in centres])
    labels, _ = labels_of(points)
    assert len(set(labels.tolist()) - {0}) == 3
    # Each can's centre region carries one label of its own.
    for x, y in centres:
        near = np.hypot(points[:, 0] - x, points[:, 1] - y) < 0.6 * r
        assert len(set(labels[near].tolist())) == 1


def test_one_box_is_one_object_and_every_point_is_labelled():
    labels, _ = labels_of(box(0.0, 0.16, 0.0, 0.10, 0.08))
    assert set(labels.tolist()) == {1}


def test_a_box_whose_outline_narrows_in_the_middle_stays_one_object():
    """A partial view leaves a box's footprint wider at its ends than in its middle: the ridge of the
    distance to the rim dips by 8 mm between two cores, more than ``neck_depth_m``. The pass is still
    0.83 of the cores, where two objects meet far lower, so the two pieces are joined."""
    points = np.vstack(
        [
            box(0.0, 0.24, 0.0, 0.072, 0.08),
            box(0.0, 0.08, -0.01, 0.082, 0.08),
            box(0.16, 0.24, -0.01, 0.082, 0.08),
        ]
    )
    split, _ = labels_of(points, FootprintConfig(wide_neck_ratio=0.0))
    assert len(set(split.tolist()) - {0}) == 2  # the watershed alone cuts it at the waist
    labels, _ = labels_of(points)
    assert set(labels.tolist()) == {1}


def test_two_boxes_of_different_heights_meeting_wide_are_not_joined():
    # The same outline, but its halves are boxes 10 and 8 cm tall: 2 cm apart, too little for a
    # step cut (3 cm), too much for one object's top (1.5 cm). Only the height rule keeps them two.
    points = np.vstack(
        [
            box(0.0, 0.12, 0.0, 0.072, 0.10),
            box(0.0, 0.08, -0.01, 0.082, 0.10),
            box(0.12, 0.24, 0.0, 0.072, 0.08),
            box(0.16, 0.24, -0.01, 0.082, 0.08),
        ]
    )
    labels, _ = labels_of(points)
    assert len(set(labels.tolist()) - {0}) == 2
    tall, low = set(labels[points[:, 0] < 0.06].tolist()), set(labels[points[:, 0] > 0.18].tolist())
    assert len(tall) == 1 and len(low) == 1 and tall != low
    one_height, _ = labels_of(points, FootprintConfig(join_height_m=0.03))
    assert set(one_height.tolist()) == {1}


def ring(cx: float, cy: float, r: float, wall: float, height: float, arc: tuple[float, float] = (0.0, 360.0)):
    """A cup's wall seen from above: the annulus (or an arc of it, degrees) at its rim's height."""
    xy = _grid(cx - r, cx + r, cy - r, cy + r)
    d = np.hypot(xy[:, 0] - cx, xy[:, 1] - cy)
    angle = np.degrees(np.arctan2(xy[:, 1] - cy, xy[:, 0] - cx)) % 360.0
    keep = (d <= r) & (d >= r - wall) & (angle >= arc[0]) & (angle <= arc[1])
    return np.column_stack([xy[keep], np.full(int(keep.sum()), height)])


def test_three_touching_cups_seen_as_rings_are_three_objects():
    r = 0.04
    centres = [(0.0, 0.0), (2 * r, 0.0), (r, 1.7 * r)]
    points = np.vstack([ring(x, y, r, 0.012, 0.10) for x, y in centres])
    labels, height_map = labels_of(points)
    assert len(set(labels.tolist()) - {0}) == 3
    # Each cup's wall (away from where it touches the others) carries, for at least 80% of it, a
    # label of its own (the watershed floods a little past the contacts along the walls).
    own = []
    for x, y in centres:
        d = np.hypot(points[:, 0] - x, points[:, 1] - y)
        rest = [(ox, oy) for ox, oy in centres if (ox, oy) != (x, y)]
        others = np.min([np.hypot(points[:, 0] - ox, points[:, 1] - oy) for ox, oy in rest], axis=0)
        wall = (d < r) & (others > r + 0.01)
        values, counts = np.unique(labels[wall], return_counts=True)
        assert counts.max() >= 0.8 * wall.sum()
        own.append(int(values[counts.argmax()]))
    assert len(set(own)) == 3
    assert height_map.occupied.sum() * 0.004**2 > 0.8 * 3 * np.pi * r**2
    rings_only, _ = labels_of(points, FootprintConfig(rim_radius_m=None))
    assert len(set(rings_only.tolist()) - {0}) < 3  # without the circles, the walls cannot be split


def test_the_arc_of_a_cup_half_hidden_is_completed():
    points = ring(0.0, 0.0, 0.045, 0.012, 0.09, arc=(150.0, 330.0))
    _, height_map = labels_of(points)
    area_m2 = height_map.occupied.sum() * 0.004**2
    assert area_m2 == pytest.approx(np.pi * 0.045**2, rel=0.25)
    _, bare = labels_of(points, FootprintConfig(rim_radius_m=None))
    assert bare.occupied.sum() * 0.004**2 < 0.3 * np.pi * 0.045**2


def test_a_fruit_beside_a_tall_box_is_cut_at_the_step():
    """The fruit's footprint joins the box's along a line as wide as the fruit: no neck, only a step."""
    points = np.vstack([box(0.0, 0.12, 0.0, 0.20, 0.20), disc(0.12 + 0.02, 0.10, 0.028, 0.055)])
    labels, _ = labels_of(points)
    assert len(set(labels.tolist()) - {0}) == 2
    in_box = points[:, 0] < 0.11
    assert len(set(labels[in_box].tolist())) == 1


def test_a_mugs_inside_goes_back_to_its_rim():
    """The inside of a cup is 7 cm lower than its rim, and enclosed by it: one object."""
    rim = disc(0.0, 0.0, 0.04, 0.09)
    rim = rim[np.hypot(rim[:, 0], rim[:, 1]) > 0.034]
    inside = disc(0.0, 0.0, 0.034, 0.02)
    labels, _ = labels_of(np.vstack([rim, inside]))
    assert set(labels.tolist()) == {1}


def test_a_bottles_shoulder_either_side_of_its_neck_stays_one_object():
    """A flat bottle seen from above: a 16 cm body, 6 cm across, whose 20 cm neck leaves strips of
    shoulder 5 mm wide on either side. Cutting both cells of the jump took the strips, and the
    shoulder fell apart in two lobes; only the jump's higher cell is cut."""
    r_neck = 0.03 - 0.005
    body = box(0.0, 0.10, 0.0, 0.06, 0.16)
    body = body[np.hypot(body[:, 0] - 0.05, body[:, 1] - 0.03) > r_neck]
    labels, _ = labels_of(np.vstack([body, disc(0.05, 0.03, r_neck, 0.20)]))
    assert set(labels.tolist()) == {1}


def test_a_partly_hidden_bottles_shoulder_stays_with_its_larger_neck():
    """Half hidden behind a neighbour, a bottle shows its 20 cm neck and cap whole (5 cm across) and
    only a crescent of its 16 cm shoulder, smaller than the neck: the neck still stands on it."""
    neck = disc(0.05, 0.03, 0.025, 0.20)
    shoulder = disc(0.05, 0.03, 0.034, 0.16)
    r = np.hypot(shoulder[:, 0] - 0.05, shoulder[:, 1] - 0.03)
    shoulder = shoulder[(r > 0.025) & (shoulder[:, 0] < 0.05)]
    labels, _ = labels_of(np.vstack([neck, shoulder]))
    assert len(shoulder) < len(neck)
    assert set(labels.tolist()) == {1}
    strict = FootprintConfig(on_top_share=0.99, enclosed_share=0.99)
    assert len(set(labels_of(np.vstack([neck, shoulder]), strict)[0].tolist())) == 2


def test_a_small_block_against_a_tall_bottle_is_an_object_of_its_own():
    """From above, a 2.2 cm block shows 4.8 cm^2 of top beside the bottle: below the 6 cm^2 a piece
    needs, above the 4 cm^2 a part cut at a step needs."""
    points = np.vstack([box(0.0, 0.08, 0.0, 0.06, 0.19), box(0.08, 0.102, 0.02, 0.042, 0.022)])
    labels, _ = labels_of(points)
    assert len(set(labels.tolist()) - {0}) == 2
    on_block = points[:, 0] > 0.084
    assert len(set(labels[on_block].tolist())) == 1
    assert not set(labels[on_block].tolist()) & set(labels[points[:, 0] < 0.07].tolist())


def test_two_tops_of_one_height_with_a_shallow_dip_between_are_one_core():
    """The h-maxima are the plateaus of the reconstruction: two peaks of exactly one height, 3 mm
    above the top between them, are one core, not two; two tops with a 4 cm valley between are two."""

    def cores(points: np.ndarray) -> int:
        height_m = HeightMap(points, 0.0, FootprintConfig()).height_m
        return int(ndimage.label(h_maxima(height_m, 0.015), structure=np.ones((3, 3)))[1])

    top = box(0.0, 0.12, 0.0, 0.08, 0.065)
    peaks = [box(0.02, 0.028, 0.036, 0.044, 0.068), box(0.092, 0.1, 0.036, 0.044, 0.068)]
    assert cores(np.vstack([top, *peaks])) == 1
    valley = [
        box(0.0, 0.05, 0.0, 0.05, 0.06),
        box(0.05, 0.07, 0.0, 0.05, 0.02),
        box(0.07, 0.12, 0.0, 0.05, 0.06),
    ]
    assert cores(np.vstack(valley)) == 2


def test_sparse_specks_are_not_objects():
    rng = np.random.default_rng(0)
    specks = np.column_stack([rng.uniform(-0.3, 0.3, (40, 2)), rng.uniform(0.01, 0.1, 40)])
    points = np.vstack([box(0.0, 0.08, 0.0, 0.08, 0.05), specks])
    labels, _ = labels_of(points)
    assert set(labels[:-40].tolist()) == {1}
    assert (labels[-40:] == 0).mean() > 0.9


@pytest.mark.parametrize("field", ["cell_m", "neck_depth_m", "step_m"])
def test_bad_settings_are_config_errors(field):
    with pytest.raises(ConfigError, match=field):
        FootprintConfig(**{field: 0.0})
