"""The shared mesh ray caster: known hits on a box, pixel rays, and agreement with the exact caster."""

from __future__ import annotations

import numpy as np
import trimesh

from beltgrasp.geometry.camera import D435_COLOR_640x480
from beltgrasp.grasping.ray_casting import MeshRayCaster
from beltgrasp.objects import open_database
from beltgrasp.perception.raycast import MeshRayScene, pixel_directions

# Single precision: an ulp at 0.5 m is 6e-8 m.
FLOAT32_TOL_M = 1e-6


def test_hits_on_a_box_give_distance_and_outward_normal() -> None:
    scene = MeshRayScene.of_mesh(trimesh.creation.box((0.2, 0.1, 0.4)))
    origins = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -2.0], [1.0, 1.0, 1.0]])
    directions = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 2.0], [1.0, 0.0, 0.0]])
    hits = scene.cast(origins, directions)
    assert hits.hit.tolist() == [True, True, False]
    np.testing.assert_allclose(hits.t_hit[:2], [0.9, (2.0 - 0.2) / 2.0], atol=FLOAT32_TOL_M)
    np.testing.assert_allclose(hits.normals[:2], [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], atol=FLOAT32_TOL_M)
    assert np.isinf(hits.t_hit[2])


def test_one_origin_broadcasts_over_a_grid_of_directions() -> None:
    scene = MeshRayScene.of_mesh(trimesh.creation.box((0.2, 0.2, 0.2)))
    window = (300, 220, 340, 260)
    dirs = pixel_directions(D435_COLOR_640x480, window)
    assert dirs.shape == (40, 40, 3)
    np.testing.assert_array_equal(dirs[..., 2], 1.0)
    hits = scene.cast(np.array([0.0, 0.0, -1.0]), dirs)
    assert hits.t_hit.shape == (40, 40) and hits.normals.shape == (40, 40, 3)
    # Unit-z directions: the ray parameter is the depth, 0.9 m to the box's near face.
    np.testing.assert_allclose(hits.t_hit[hits.hit], 0.9, atol=FLOAT32_TOL_M)
    assert pixel_directions(D435_COLOR_640x480, window, 2).shape == (20, 20, 3)


def test_agrees_with_the_exact_caster_on_a_model() -> None:
    mesh = open_database("builtin").get("025_mug").mesh
    points, faces = mesh.sample(2000, return_index=True, seed=1)
    normals = mesh.face_normals[faces]
    origins = points + 0.5 * normals
    exact_t, exact_n = MeshRayCaster(mesh).cast(origins, -normals)
    hits = MeshRayScene.of_mesh(mesh).cast(origins, -normals)
    assert np.array_equal(hits.hit, exact_t >= 0.0)
    np.testing.assert_allclose(hits.t_hit[hits.hit], exact_t[hits.hit], atol=FLOAT32_TOL_M)
    # Normals of small triangles from single-precision vertices: measured within 1.6e-4.
    np.testing.assert_allclose(hits.normals[hits.hit], exact_n[hits.hit], atol=1e-3)


def test_closest_points_on_a_box_face_and_edge() -> None:
    scene = MeshRayScene.of_mesh(trimesh.creation.box((0.2, 0.1, 0.4)))
    near = scene.closest([[0.01, 0.02, 0.5], [0.15, 0.0, 0.25], [0.0, 0.0, 0.0]])
    # Above the top face: straight down onto it, inside a triangle.
    np.testing.assert_allclose(near.points[0], [0.01, 0.02, 0.2], atol=FLOAT32_TOL_M)
    np.testing.assert_allclose(near.normals[0], [0.0, 0.0, 1.0], atol=FLOAT32_TOL_M)
    # Beyond the top +x edge: onto the edge, which is on no triangle's inside.
    np.testing.assert_allclose(near.points[1], [0.1, 0.0, 0.2], atol=FLOAT32_TOL_M)
    assert near.on_face.tolist()[:2] == [True, False]
    # From inside: the nearest face (y = ±0.05).
    assert abs(abs(near.points[2, 1]) - 0.05) < FLOAT32_TOL_M
