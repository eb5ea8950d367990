"""Upright primitives fitted to one view of a known shape: sizes recovered, Jacobians exact."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from shape_views import global_view, object_points

from beltgrasp.objects.shapes import box_parts, can_parts, ellipsoid_parts, sphere_parts
from beltgrasp.perception.primitive_fit import (
    PRIMITIVES,
    box_distance,
    cylinder_distance,
    ellipsoid_distance,
    fit_primitive,
    sphere_distance,
)
from beltgrasp.perception.shape_category_config import ShapeCategoryConfig
from beltgrasp.perception.shape_cues import clean_points

DISTANCES = {
    "cylinder": (cylinder_distance, [0.01, -0.01, 0.04, 0.08]),
    "box": (box_distance, [0.01, -0.01, 0.3, 0.07, 0.05, 0.09]),
    "sphere": (sphere_distance, [0.01, 0.0, 0.04]),
    "ellipsoid": (ellipsoid_distance, [0.01, -0.01, 0.3, 0.05, 0.035, 0.04]),
}


@pytest.mark.parametrize("primitive", PRIMITIVES)
def test_jacobians_match_central_differences(primitive: str) -> None:
    distance, params = DISTANCES[primitive]
    x = np.array(params)
    points = np.random.default_rng(0).uniform([-0.06, -0.06, 0.0], [0.06, 0.06, 0.12], (300, 3))
    _, jac = distance(points, x)
    step = 1e-7
    numeric = np.column_stack(
        [
            (distance(points, x + e)[0] - distance(points, x - e)[0]) / (2 * step)
            for e in np.eye(len(x)) * step
        ]
    )
    np.testing.assert_allclose(jac, numeric, atol=1e-6)


def test_distances_are_zero_on_the_surface_and_signed() -> None:
    on_side = np.array([[0.05, 0.0, 0.03], [0.0, 0.0, 0.08]])  # a side point, the top's centre
    d, _ = cylinder_distance(on_side, np.array([0.0, 0.0, 0.05, 0.08]))
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    d, _ = box_distance(np.array([[0.0, 0.0, 0.04], [0.1, 0.0, 0.04]]), np.array([0, 0, 0, 0.1, 0.06, 0.08]))
    np.testing.assert_allclose(d, [-0.03, 0.05], atol=1e-12)  # inside: to the nearest face
    d, _ = sphere_distance(np.array([[0.0, 0.0, 0.08]]), np.array([0.0, 0.0, 0.04]))
    np.testing.assert_allclose(d, 0.0, atol=1e-12)


# (primitive, parts, true full extents [m]) for shapes the twin builds its objects from.
SHAPES = [
    ("cylinder", can_parts(0.035, 0.11), (0.07, 0.07, 0.11)),
    ("box", box_parts(0.12, 0.06, 0.16), (0.12, 0.06, 0.16)),
    ("sphere", sphere_parts(0.07), (0.07, 0.07, 0.07)),
    ("ellipsoid", ellipsoid_parts(0.09, 0.06, 0.05), (0.09, 0.06, 0.05)),
]


@pytest.mark.parametrize(("primitive", "parts", "extents"), SHAPES, ids=[s[0] for s in SHAPES])
def test_one_view_recovers_the_sizes(primitive: str, parts: list[trimesh.Trimesh], extents: tuple) -> None:
    """The global view's D435-like depth: height within 3 mm, footprint within 8 mm (measured 3-6 mm
    small: the mask is eroded by a pixel, 1.5 mm a side at this range, and the unseen far side is only
    bounded by the pull on the sizes)."""
    T_world_camera, target = global_view()
    mesh = trimesh.util.concatenate(parts)
    yaw = 0.4
    points = object_points(mesh, target[:2], yaw, T_world_camera, np.random.default_rng(3))
    cloud = clean_points(points, 0.0, ShapeCategoryConfig())
    fit = fit_primitive(primitive, cloud, loss_scale_m=0.003, inlier_m=0.006)
    true = np.asarray(extents)
    size = fit.size_m.copy()
    if primitive in ("box", "ellipsoid"):  # its axes may come out in either order, a quarter turn apart
        size[:2] = size[:2] if abs(size[0] - true[0]) < abs(size[1] - true[0]) else size[1::-1]
    assert abs(size[2] - true[2]) < 0.003
    np.testing.assert_allclose(size[:2], true[:2], atol=0.008)
    np.testing.assert_allclose(fit.center_xy_m, target[:2], atol=0.006)
    assert fit.residual_m < 0.003 and fit.inlier_share > 0.9


def test_bad_calls_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown primitive"):
        fit_primitive("torus", np.zeros((20, 3)), 0.003, 0.006)
    with pytest.raises(ValueError, match="at least 10 points"):
        fit_primitive("box", np.zeros((5, 3)), 0.003, 0.006)
