"""Grasps on an object's observed hull: the seen surface dropped to the belt, and the antipodal planner
on its convex hull (``grasping.hull_grasps``)."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.hull_grasps import HullGraspConfig, observed_hull, plan_hull_grasps
from beltgrasp.robot.gripper import ROBOTIQ_2F140

BELT_Z_M = 0.02
# A box 12 cm long (x), 4.5 cm thin (y) and 15 cm tall, standing on the belt at the origin.
HALF_X_M, HALF_Y_M, HEIGHT_M = 0.06, 0.0225, 0.15


def _seen_box(n: int = 2000, seed: int = 0) -> np.ndarray:
    """What an oblique view sees of the box: its top and the face toward the camera (-y)."""
    rng = np.random.default_rng(seed)
    top = np.column_stack(
        [
            rng.uniform(-HALF_X_M, HALF_X_M, n),
            rng.uniform(-HALF_Y_M, HALF_Y_M, n),
            np.full(n, BELT_Z_M + HEIGHT_M),
        ]
    )
    front = np.column_stack(
        [rng.uniform(-HALF_X_M, HALF_X_M, n), np.full(n, -HALF_Y_M), BELT_Z_M + rng.uniform(0, HEIGHT_M, n)]
    )
    return np.vstack([top, front])


def test_the_hull_of_a_box_seen_from_one_side_is_the_whole_box() -> None:
    hull = observed_hull(_seen_box(), BELT_Z_M)
    assert hull is not None and hull.is_watertight
    np.testing.assert_allclose(hull.extents, [2 * HALF_X_M, 2 * HALF_Y_M, HEIGHT_M], atol=0.002)
    assert hull.bounds[0][2] == pytest.approx(BELT_Z_M, abs=1e-9)
    assert hull.volume == pytest.approx(4 * HALF_X_M * HALF_Y_M * HEIGHT_M, rel=0.05)


def test_no_hull_from_too_few_flat_or_planar_points() -> None:
    cfg = HullGraspConfig()
    assert observed_hull(_seen_box()[: cfg.min_points - 1], BELT_Z_M, cfg) is None
    flat = _seen_box()
    flat[:, 2] = BELT_Z_M + 0.5 * cfg.min_height_m
    assert observed_hull(flat, BELT_Z_M, cfg) is None
    face = _seen_box()[2000:]  # the front face alone: one vertical plane, with its drop on it
    assert observed_hull(face, BELT_Z_M, cfg) is None
    below = _seen_box()
    below[:, 2] = BELT_Z_M - 0.01  # points under the belt are not the object
    assert observed_hull(below, BELT_Z_M, cfg) is None


def test_a_thin_box_gets_grasps_across_its_thickness_from_above() -> None:
    planned = plan_hull_grasps(_seen_box(), BELT_Z_M, ROBOTIQ_2F140, AntipodalConfig())
    assert planned is not None
    grasps, hull = planned
    assert grasps.frame == "world" and len(grasps) > 0
    assert np.all(grasps.width_m <= ROBOTIQ_2F140.stroke_m)
    approach = grasps.T_frame_grasp[:, :3, 2]
    down = approach[:, 2] < -np.cos(np.radians(20.0))
    across = down & (grasps.width_m < 2 * HALF_Y_M + 0.003)
    assert across.sum() >= 5, "top-down grasps across the 4.5 cm thickness"
    # Their contacts lie on the box's two broad faces, within its outline.
    c = grasps.contacts[across]
    np.testing.assert_allclose(np.abs(c[:, :, 1]), HALF_Y_M, atol=0.002)
    assert np.all(np.abs(c[:, :, 0]) <= HALF_X_M + 0.002)
    assert np.all((c[:, :, 2] > BELT_Z_M) & (c[:, :, 2] <= BELT_Z_M + HEIGHT_M + 0.002))
    assert hull.is_watertight


def test_no_grasps_without_a_hull() -> None:
    assert plan_hull_grasps(_seen_box()[:5], BELT_Z_M, ROBOTIQ_2F140, AntipodalConfig()) is None


@pytest.mark.parametrize(
    "overrides",
    [
        {"min_points": 3},
        {"min_points": 50, "max_points": 40},
        {"min_height_m": -0.01},
        {"surface_points": -1},
        {"below_usable": 0},
    ],
)
def test_bad_settings_are_config_errors(overrides: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        HullGraspConfig(**overrides)  # type: ignore[arg-type]
