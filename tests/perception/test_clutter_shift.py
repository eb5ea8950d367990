"""The clutter's shift along the belt, fit from one view against the tracks' predicted points."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.perception.clutter_shift import ClutterShiftConfig, fit_clutter_shift


def _box_surface(
    centre_xy: tuple[float, float], size_m: tuple[float, float, float], n: int, seed: int
) -> np.ndarray:
    """Points on the top and the four sides of a box standing on z = 0."""
    rng = np.random.default_rng(seed)
    sx, sy, sz = size_m
    top = np.column_stack([rng.uniform(-sx / 2, sx / 2, n), rng.uniform(-sy / 2, sy / 2, n), np.full(n, sz)])
    side_x = np.column_stack(
        [rng.choice([-sx / 2, sx / 2], n), rng.uniform(-sy / 2, sy / 2, n), rng.uniform(0, sz, n)]
    )
    side_y = np.column_stack(
        [rng.uniform(-sx / 2, sx / 2, n), rng.choice([-sy / 2, sy / 2], n), rng.uniform(0, sz, n)]
    )
    return np.vstack([top, side_x, side_y]) + np.array([centre_xy[0], centre_xy[1], 0.0])


CLUTTER = [
    ((0.0, 0.0), (0.06, 0.10, 0.05)),
    ((0.09, 0.02), (0.07, 0.07, 0.12)),
    ((-0.02, 0.12), (0.05, 0.05, 0.09)),
]


def _clutter(seed: int, moved: dict[int, np.ndarray] | None = None) -> list[np.ndarray]:
    moved = moved or {}
    return [_box_surface(c, s, 600, seed + i) + moved.get(i, np.zeros(3)) for i, (c, s) in enumerate(CLUTTER)]


@pytest.mark.parametrize("shift_m", [-0.11, -0.045, 0.03, 0.08])
def test_the_whole_clutter_off_along_the_belt_is_found_within_2mm(shift_m: float) -> None:
    predicted = np.vstack(_clutter(0))
    rng = np.random.default_rng(5)
    # The camera sees part of it (the upper 60%), with 1.5 mm of noise, shifted along the belt.
    seen = np.vstack(_clutter(100))
    seen = seen[seen[:, 1] > -0.02]
    seen = seen + np.array([shift_m, 0.0, 0.0]) + rng.normal(0.0, 0.0015, seen.shape)
    fit = fit_clutter_shift(seen, predicted)
    assert fit.found and fit.shift_x_m == pytest.approx(shift_m, abs=0.002)
    assert fit.score > 0.8 and fit.score - fit.score_unshifted > 0.3


def test_where_the_clutter_is_where_predicted_no_shift_is_found() -> None:
    fit = fit_clutter_shift(np.vstack(_clutter(100)), np.vstack(_clutter(0)))
    assert abs(fit.shift_x_m) <= 0.002 and not fit.found


def test_one_object_slid_along_the_belt_is_not_taken_for_the_belt() -> None:
    seen = np.vstack(_clutter(100, moved={1: np.array([0.04, 0.0, 0.0])}))
    fit = fit_clutter_shift(seen, np.vstack(_clutter(0)))
    assert not fit.found or abs(fit.shift_x_m) <= 0.005


def test_too_few_points_fit_nothing() -> None:
    c = ClutterShiftConfig(min_points=150)
    fit = fit_clutter_shift(np.zeros((10, 3)), np.vstack(_clutter(0)), c)
    assert not fit.found and fit.n_points == 10
    assert not fit_clutter_shift(np.vstack(_clutter(1)), np.zeros((0, 3))).found
    with pytest.raises(ValueError, match="min_points"):
        ClutterShiftConfig(min_points=0)
