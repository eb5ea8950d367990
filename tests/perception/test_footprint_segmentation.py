"""Footprint splitting on height maps of points sampled from shapes standing on the belt (z = 0)."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.perception.footprint_segmentation import FootprintConfig, HeightMap, split_footprint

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
