"""Antipodal pre-planning: contacts on the surface, normals in the friction cone, no gripper collision."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from beltgrasp.grasping.antipodal import plan_antipodal_grasps
from beltgrasp.grasping.antipodal_types import REJECTION_REASONS, AntipodalConfig, PlanResult
from beltgrasp.grasping.facets import segment_facets
from beltgrasp.grasping.gripper_mesh import GripperMeshChecker, triangles_overlap_box
from beltgrasp.grasping.ray_casting import MeshRayCaster
from beltgrasp.objects import open_database
from beltgrasp.robot.gripper import ROBOTIQ_2F140

SURFACE_TOL_M = 1e-3


@pytest.fixture(scope="module")
def builtin():
    return open_database("builtin")


@pytest.fixture(scope="module")
def plans(builtin) -> dict[str, PlanResult]:
    ids = (
        "005_tomato_soup_can",
        "004_sugar_box",
        "006_mustard_bottle",
        "002_master_chef_can",
        "008_pudding_box",
    )
    return {i: plan_antipodal_grasps(builtin.get(i)) for i in ids}


def test_facets_of_a_box_are_its_six_sides() -> None:
    box = trimesh.creation.box((0.1, 0.06, 0.2))
    facets = segment_facets(box, 15.0)
    assert len(facets) == 6
    np.testing.assert_allclose(np.sort(facets.areas_m2), np.sort([0.006, 0.006, 0.012, 0.012, 0.02, 0.02]))
    # Every boundary point lies on an edge of the box.
    p = np.abs(facets.boundary_points)
    on_edges = np.sum(np.isclose(p, [0.05, 0.03, 0.1], atol=1e-9), axis=1) >= 2
    assert np.all(on_edges)


def test_facets_threshold_splits_a_cylinder_into_strips() -> None:
    can = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=48)
    coarse, fine = segment_facets(can, 30.0), segment_facets(can, 5.0)
    assert len(fine) > len(coarse) >= 2 + 360 // 60


@pytest.mark.parametrize("model_id", ["005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle"])
def test_at_least_100_grasps_with_contacts_on_the_surface_in_the_friction_cone(
    plans, builtin, model_id
) -> None:
    result = plans[model_id]
    grasps = result.grasps
    assert len(grasps) >= 100, result.report.to_dict()
    assert result.report.shortfall is None
    mesh = builtin.get(model_id).mesh
    _, dist, _ = trimesh.proximity.closest_point(mesh, grasps.contacts.reshape(-1, 3))
    assert np.max(dist) < SURFACE_TOL_M
    cone = AntipodalConfig().friction_cone_rad
    jaw = grasps.jaw_axes
    cos0 = np.sum(grasps.normals[:, 0] * jaw, axis=1)
    cos1 = np.sum(grasps.normals[:, 1] * -jaw, axis=1)
    assert np.all(cos0 >= math.cos(cone) - 1e-9) and np.all(cos1 >= math.cos(cone) - 1e-9)
    # Finger 0 on +y: the contacts sit along the jaw axis, 0 on the + side; width = their distance.
    along = np.sum((grasps.contacts[:, 0] - grasps.contacts[:, 1]) * jaw, axis=1)
    np.testing.assert_allclose(along, grasps.width_m, atol=1e-9)
    assert np.all(grasps.width_m + AntipodalConfig().min_open_clearance_m <= ROBOTIQ_2F140.stroke_m)
    # TCP at the contacts' midpoint (depth offset 0), poses orthonormal, quality sorted in [0, 1].
    np.testing.assert_allclose(grasps.centers, grasps.contacts.mean(axis=1), atol=1e-9)
    R = grasps.T_frame_grasp[:, :3, :3]
    np.testing.assert_allclose(
        np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert np.all(np.diff(grasps.quality) <= 1e-12)
    assert np.all((grasps.quality >= 0.0) & (grasps.quality <= 1.0))


@pytest.mark.parametrize(
    "model_id", ["005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle", "002_master_chef_can"]
)
def test_no_kept_grasp_intersects_the_mesh(plans, builtin, model_id) -> None:
    """Checked per box against every triangle (no pruning) and for boxes wholly inside."""
    grasps = plans[model_id].grasps
    mesh = builtin.get(model_id).mesh
    tri = np.asarray(mesh.triangles)
    sample = np.linspace(0, len(grasps) - 1, 60).astype(int)
    for i in sample:
        T = grasps.T_frame_grasp[i]
        open_w = min(grasps.width_m[i] + AntipodalConfig().open_clearance_m, ROBOTIQ_2F140.stroke_m)
        for box in ROBOTIQ_2F140.collision_boxes(open_w):
            T_obj_box = T @ box.T_parent_box
            local = (tri - T_obj_box[:3, 3]) @ T_obj_box[:3, :3]
            assert not triangles_overlap_box(local, box.half_extents_m).any(), (i, box.name)
            assert not mesh.contains(T_obj_box[None, :3, 3])[0], (i, box.name)


def test_collision_check_agrees_with_trimesh_containment_on_random_poses(builtin) -> None:
    """Poses whose boxes hold a vertex, or whose box corners lie inside the mesh, are never free."""
    mesh = builtin.get("025_mug").mesh
    checker = GripperMeshChecker(mesh, ROBOTIQ_2F140, MeshRayCaster(mesh))
    rng = np.random.default_rng(3)
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
    for _ in range(60):
        R = trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3]
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = mesh.centroid + rng.normal(scale=0.06, size=3)
        free = checker.free_poses(T[None], 0.08)[0]
        hits = False
        for box in ROBOTIQ_2F140.collision_boxes(0.08):
            Tb = T @ box.T_parent_box
            local = (np.asarray(mesh.vertices) - Tb[:3, 3]) @ Tb[:3, :3]
            hits |= bool(np.any(np.all(np.abs(local) < box.half_extents_m, axis=1)))
            corners = (signs * box.half_extents_m) @ Tb[:3, :3].T + Tb[:3, 3]
            hits |= bool(mesh.contains(corners).any())
        if hits:
            assert not free


@settings(max_examples=60, deadline=None)
@given(
    center=st.tuples(*[st.floats(-0.3, 0.3)] * 3),
    half=st.tuples(*[st.floats(0.01, 0.2)] * 3),
)
def test_triangle_box_test_matches_dense_sampling(center, half) -> None:
    """A triangle with a sampled point inside the box must be reported as overlapping; a reported
    overlap must have some point of the triangle within the box (up to the sampling resolution)."""
    rng = np.random.default_rng(abs(hash((center, half))) % 2**32)
    tri = rng.uniform(-0.3, 0.3, size=(1, 3, 3)) - np.asarray(center)
    h = np.asarray(half)
    overlap = bool(triangles_overlap_box(tri, h)[0])
    uv = rng.random((4000, 2))
    uv[uv.sum(axis=1) > 1] = 1 - uv[uv.sum(axis=1) > 1]
    t = tri[0]
    pts = t[0] + uv[:, :1] * (t[1] - t[0]) + uv[:, 1:] * (t[2] - t[0])
    inside = np.all(np.abs(pts) <= h, axis=1).any()
    if inside:
        assert overlap
    if overlap:
        # Distance of the sampled points to the box (0 inside) is small.
        gap = np.linalg.norm(np.maximum(np.abs(pts) - h, 0.0), axis=1).min()
        assert gap < 0.02


def test_models_too_wide_for_the_stroke_are_reported() -> None:
    big = trimesh.creation.box((0.3, 0.3, 0.3))
    result = plan_antipodal_grasps(big, config=AntipodalConfig(max_sampling_rounds=1))
    assert len(result.grasps) == 0
    assert result.report.shortfall is not None and "stroke" in result.report.shortfall
    assert result.report.rejected["too_wide"] > 0
    assert set(result.report.rejected) == set(REJECTION_REASONS)


def test_planning_is_deterministic_and_settings_matter(builtin) -> None:
    model = builtin.get("009_gelatin_box")
    a = plan_antipodal_grasps(model)
    b = plan_antipodal_grasps(model)
    np.testing.assert_array_equal(a.grasps.T_frame_grasp, b.grasps.T_frame_grasp)
    narrow = plan_antipodal_grasps(model, config=AntipodalConfig(friction_cone_deg=2.0))
    cos = np.sum(narrow.grasps.normals[:, 1] * -narrow.grasps.jaw_axes, axis=1)
    assert np.all(cos >= math.cos(math.radians(2.0)) - 1e-9)


def test_depth_offsets_move_the_tcp_along_the_approach(builtin) -> None:
    model = builtin.get("005_tomato_soup_can")
    cfg = AntipodalConfig(depth_offsets_m=(0.01,), max_grasps=100)
    grasps = plan_antipodal_grasps(model, config=cfg).grasps
    shift = grasps.centers - grasps.contacts.mean(axis=1)
    np.testing.assert_allclose(shift, 0.01 * grasps.approach_dirs, atol=1e-9)


def test_every_builtin_model_that_fits_gets_100_grasps(builtin) -> None:
    short = {}
    for model in builtin:
        if np.min(model.extents_m) + 0.006 > ROBOTIQ_2F140.stroke_m:
            continue
        r = plan_antipodal_grasps(model, config=AntipodalConfig(max_grasps=150))
        if len(r.grasps) < 100:
            short[model.model_id] = r.report.shortfall
    assert not short, short
