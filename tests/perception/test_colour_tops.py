"""Two tops of two colours in one footprint piece: split only when both cues are there."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.perception.colour_tops import ColourTopsConfig, cell_chroma
from beltgrasp.perception.footprint_segmentation import FootprintConfig, HeightMap, split_footprint

STEP_M = 0.0015
GREEN = (40, 160, 60)
YELLOW = (220, 200, 30)


def _slab_and_dome(valley_m: float) -> np.ndarray:
    """A 16 x 6 cm rectangle on the belt: a flat slab 4 cm high on x < 8 cm, and on x >= 8 cm a
    dome peaking at 4.5 cm that falls to ``4 cm - valley_m`` where it meets the slab.

    The footprint is one convex rectangle, so the neck watershed sees one object; only the height
    map's two tops (when ``valley_m`` > 0) tell two."""
    x, y = np.meshgrid(np.arange(0.0, 0.16, STEP_M), np.arange(0.0, 0.06, STEP_M), indexing="ij")
    x, y = x.ravel(), y.ravel()
    dome = 0.045 - (0.045 - (0.04 - valley_m)) * ((x - 0.12) / 0.04) ** 2
    z = np.where(x < 0.08, 0.04, dome)
    return np.column_stack([x, y, z])


def _colours(points: np.ndarray, left, right) -> np.ndarray:
    return np.where((points[:, 0] < 0.08)[:, None], np.array(left), np.array(right)).astype(np.uint8)


def _count(points: np.ndarray, rgb: np.ndarray | None, config: FootprintConfig | None = None) -> int:
    height_map = HeightMap(points, 0.0, config or FootprintConfig(), rgb)
    labels = height_map.labels_of_points(split_footprint(height_map))
    return len(set(labels.tolist()) - {0})


def test_two_tops_of_two_colours_are_two_objects():
    points = _slab_and_dome(valley_m=0.01)
    assert _count(points, _colours(points, GREEN, YELLOW)) == 2


def test_each_object_keeps_its_own_side():
    points = _slab_and_dome(valley_m=0.01)
    height_map = HeightMap(points, 0.0, FootprintConfig(), _colours(points, GREEN, YELLOW))
    labels = height_map.labels_of_points(split_footprint(height_map))
    slab = labels[points[:, 0] < 0.07]
    dome = labels[points[:, 0] > 0.09]
    assert len(set(slab.tolist())) == 1 and len(set(dome.tolist())) == 1
    assert slab[0] != dome[0]


@pytest.mark.parametrize(
    ("valley_m", "left", "right", "why"),
    [
        (0.01, GREEN, GREEN, "two tops of one colour (a cup's rim and floor)"),
        (0.0, GREEN, YELLOW, "two colours with no valley between (a printed label)"),
        (0.002, GREEN, YELLOW, "a valley shallower than depth_m (a ripple of one surface)"),
    ],
)
def test_one_cue_alone_does_not_split(valley_m, left, right, why):
    points = _slab_and_dome(valley_m)
    assert _count(points, _colours(points, left, right)) == 1, why


def test_without_colours_or_with_the_split_off_the_piece_is_one():
    points = _slab_and_dome(valley_m=0.01)
    assert _count(points, None) == 1
    off = FootprintConfig(colour_tops=None)
    assert _count(points, _colours(points, GREEN, YELLOW), off) == 1


def test_a_top_smaller_than_min_area_is_not_an_object():
    points = _slab_and_dome(valley_m=0.01)
    rgb = _colours(points, GREEN, YELLOW)
    big = FootprintConfig(colour_tops=ColourTopsConfig(min_area_m2=0.006))  # each top floods ~48 cm²
    assert _count(points, rgb, big) == 1


def test_cell_chroma_is_the_mean_ab_and_nan_where_empty():
    cells = np.array([[0, 0], [0, 0], [1, 1]])
    rgb = np.array([GREEN, GREEN, YELLOW], np.uint8)
    chroma = cell_chroma(cells, rgb, (2, 2))
    assert chroma.shape == (2, 2, 2)
    assert np.isnan(chroma[0, 1]).all() and np.isnan(chroma[1, 0]).all()
    assert chroma[0, 0, 0] < -20  # green: negative a
    assert chroma[1, 1, 1] > 40  # yellow: strongly positive b


def test_colours_that_do_not_match_the_points_are_refused():
    points = _slab_and_dome(valley_m=0.01)
    with pytest.raises(ValueError, match="one 8-bit RGB colour per point"):
        HeightMap(points, 0.0, FootprintConfig(), np.zeros((len(points) - 1, 3), np.uint8))


@pytest.mark.parametrize("field", ["depth_m", "min_area_m2", "min_chroma_distance"])
def test_bad_settings_are_config_errors(field):
    with pytest.raises(ConfigError, match=field):
        ColourTopsConfig(**{field: 0.0})
