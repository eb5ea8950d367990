"""The shape classifier on every built-in model, seen as the pipeline sees it, and on shapes fitting no row.

Each model stands on the belt at the global view's target, turned by three yaws, and is ray-cast into
the wrist camera with D435-like depth (``shape_views``). The paper's categories are the classifier's
vocabulary; models of other categories (bowl, plate, sponge, marker, tool) should come out as a related
category (the pre-screen's table, :func:`~beltgrasp.matching.prescreen_categories.category_distance`)
or "unknown".

Measured on this set (global view, three yaws each): 68% of the paper-category models' views named
exactly, 92% exactly or by a related category (the YCB apple, lemon, orange, peach and plum are spheres
within 4-13% and read as balls, their relation), 80% of the other models' views related or unknown;
from straight above, 73% and 93%.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from shape_views import global_view, object_points, topdown_at

from beltgrasp.errors import ConfigError
from beltgrasp.matching.prescreen_categories import category_distance
from beltgrasp.objects.builtin import build_builtin, builtin_ids
from beltgrasp.perception.shape_category import (
    SHAPE_CATEGORIES,
    UNKNOWN,
    ShapeCategory,
    ShapeCategoryConfig,
    classify_shape,
)

YAWS_RAD = (0.0, 0.9, 2.1)


def _related(said: str, true: str) -> bool:
    return said == true or category_distance(said, true) <= 0.5


def _classify_all(T_world_camera: np.ndarray, target: np.ndarray) -> list[tuple[str, str, ShapeCategory]]:
    """(model id, its category, what the classifier says) for every built-in model at every yaw."""
    out = []
    for model_id in builtin_ids():
        model = build_builtin(model_id)
        for k, yaw in enumerate(YAWS_RAD):
            points = object_points(model.mesh, target[:2], yaw, T_world_camera, np.random.default_rng(k))
            out.append((model_id, model.category, classify_shape(points, belt_top_z_m=0.0)))
    return out


def _shares(results: list[tuple[str, str, ShapeCategory]]) -> tuple[float, float, float]:
    paper = [(c, s.category) for _, c, s in results if c in SHAPE_CATEGORIES]
    other = [(c, s.category) for _, c, s in results if c not in SHAPE_CATEGORIES]
    exact = float(np.mean([said == true for true, said in paper]))
    related = float(np.mean([_related(said, true) for true, said in paper]))
    other_ok = float(np.mean([said == UNKNOWN or _related(said, true) for true, said in other]))
    return exact, related, other_ok


def test_builtin_models_in_the_global_view_read_as_their_category() -> None:
    T_world_camera, target = global_view()
    results = _classify_all(T_world_camera, target)
    exact, related, other_ok = _shares(results)
    assert exact >= 0.62, f"exact share {exact:.2f}"
    assert related >= 0.88, f"related share {related:.2f}"
    assert other_ok >= 0.75, f"other models: related or unknown share {other_ok:.2f}"
    by_model = {}
    for model_id, true, said in results:
        by_model.setdefault((model_id, true), []).append(said)
    # Categories whose every model has its own shape (not the round fruit): named exactly, each view.
    for (model_id, true), said in by_model.items():
        if model_id in ("006_mustard_bottle", "021_bleach_cleanser", "025_mug", "036_wood_block"):
            assert [s.category for s in said] == [true] * len(YAWS_RAD), model_id
    for _, _, s in results:
        assert 0.0 <= s.confidence <= 1.0
        if s.category != UNKNOWN:
            assert s.primitive != "none" and np.all(s.size_m > 0.0)


def test_builtin_models_seen_from_straight_above_read_as_their_category() -> None:
    _, target = global_view()
    exact, related, other_ok = _shares(_classify_all(topdown_at(target), target))
    assert exact >= 0.66 and related >= 0.88 and other_ok >= 0.75, (exact, related, other_ok)


def test_dimensions_come_with_the_category() -> None:
    """A tomato soup can (6.8 cm across, 10.2 cm tall) and the cracker box (16.4 x 7.2 x 21.3 cm)."""
    T_world_camera, target = global_view()
    can = classify_shape(
        object_points(
            build_builtin("005_tomato_soup_can").mesh,
            target[:2],
            0.3,
            T_world_camera,
            np.random.default_rng(1),
        ),
        0.0,
    )
    assert can.category == "can" and can.primitive == "cylinder"
    np.testing.assert_allclose(can.size_m, [0.0676, 0.0676, 0.1019], atol=0.008)
    box = classify_shape(
        object_points(
            build_builtin("003_cracker_box").mesh, target[:2], 0.3, T_world_camera, np.random.default_rng(1)
        ),
        0.0,
    )
    assert box.category == "box" and box.primitive == "box"
    np.testing.assert_allclose(sorted(box.size_m[:2]), [0.0718, 0.1640], atol=0.012)
    assert abs(box.size_m[2] - 0.2134) < 0.004


def _blob(rng: np.random.Generator) -> trimesh.Trimesh:
    """A lumpy stone: an icosphere whose radius rises or falls by half in twelve sharp lobes."""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.04)
    v = np.asarray(sphere.vertices)
    directions = rng.normal(size=(12, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    lobes = np.exp(20.0 * ((v / np.linalg.norm(v, axis=1, keepdims=True)) @ directions.T - 1.0))
    scale = np.clip(1.0 + 0.5 * (lobes @ rng.choice([-1.0, 1.0], size=12)), 0.3, None)
    mesh = trimesh.Trimesh(v * scale[:, None], sphere.faces)
    mesh.apply_translation([0.0, 0.0, -mesh.bounds[0, 2]])
    return mesh


@pytest.mark.parametrize("shape", ["torus", "star"])
def test_shapes_that_fit_no_row_are_unknown(shape: str) -> None:
    """A ring lying flat (its top is open but it is no cup) and a five-pointed star prism (no primitive
    holds its points): unknown from every side."""
    T_world_camera, target = global_view()
    if shape == "torus":
        mesh = trimesh.creation.torus(major_radius=0.045, minor_radius=0.014)
        mesh.apply_translation([0.0, 0.0, 0.014])
    else:
        angles = np.linspace(0.0, 2.0 * np.pi, 10, endpoint=False)
        radii = np.where(np.arange(10) % 2 == 0, 0.06, 0.025)
        star = trimesh.path.polygons.Polygon(
            np.column_stack([radii * np.cos(angles), radii * np.sin(angles)])
        )
        mesh = trimesh.creation.extrude_polygon(star, 0.05)
    said = [
        classify_shape(object_points(mesh, target[:2], yaw, T_world_camera, np.random.default_rng(k)), 0.0)
        for k, yaw in enumerate(YAWS_RAD)
    ]
    assert [s.category for s in said] == [UNKNOWN] * len(YAWS_RAD), [(s.category, s.rule) for s in said]


def test_lumpy_stones_are_mostly_unknown() -> None:
    """Six lumpy stones from three sides: no primitive holds 80% of their points in 12 of the 18 views
    (measured); a stone seen from its smoother side passes for a fruit."""
    T_world_camera, target = global_view()
    said = [
        classify_shape(
            object_points(
                _blob(np.random.default_rng(seed)), target[:2], yaw, T_world_camera, np.random.default_rng(k)
            ),
            0.0,
        ).category
        for seed in range(6)
        for k, yaw in enumerate(YAWS_RAD)
    ]
    assert np.mean([c == UNKNOWN for c in said]) >= 0.6, said


def test_too_few_points_and_low_confidence_give_unknown() -> None:
    assert classify_shape(np.zeros((5, 3)), 0.0).category == UNKNOWN
    assert classify_shape(np.zeros((0, 3)), 0.0).rule == "too few points"
    T_world_camera, target = global_view()
    points = object_points(
        build_builtin("005_tomato_soup_can").mesh, target[:2], 0.0, T_world_camera, np.random.default_rng(0)
    )
    sure = classify_shape(points, 0.0)
    assert sure.category == "can"
    unsure = classify_shape(points, 0.0, ShapeCategoryConfig(min_confidence=min(1.0, sure.confidence + 1e-6)))
    assert unsure.category == UNKNOWN and unsure.rule.endswith("unsure")
    # The belt's height is taken from the caller: the same points 1 m up, on a belt 1 m up, read the same.
    lifted = classify_shape(points + np.array([0.0, 0.0, 1.0]), 1.0)
    assert lifted.category == "can"
    np.testing.assert_allclose(lifted.size_m, sure.size_m, atol=1e-6)


def test_bad_configs_are_refused() -> None:
    with pytest.raises(ConfigError, match="voxel_m"):
        ShapeCategoryConfig(voxel_m=0.0)
    with pytest.raises(ConfigError, match="can_diameter_m"):
        ShapeCategoryConfig(can_diameter_m=(0.1, 0.05))
    with pytest.raises(ConfigError, match="min_confidence"):
        ShapeCategoryConfig(min_confidence=1.5)
