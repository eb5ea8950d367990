"""Registration: a known pose recovered from a simulated partial view; symmetric models; caches."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform, rot_x, rot_z, rotation_angle
from beltgrasp.matching.features import model_features
from beltgrasp.matching.registration import prepare_observation, register
from beltgrasp.matching.registration_types import RegistrationConfig
from beltgrasp.matching.scoring import canonicalize_symmetry
from beltgrasp.objects import open_database
from beltgrasp.perception.clouds import object_cloud
from beltgrasp.perception.segmentation import Detection

TRANSLATION_TOL_M = 0.01
ROTATION_TOL_DEG = 5.0


@pytest.fixture(scope="module")
def db():  # type: ignore[no-untyped-def]
    return open_database("builtin")


def test_recovers_known_pose_from_simulated_view(db) -> None:  # type: ignore[no-untyped-def]
    """The mustard bottle (no symmetry) rendered by the simulator's wrist camera in the global view."""
    from beltgrasp.objects.model import PlacedObject
    from beltgrasp.pipeline import PipelineConfig, move_camera_to
    from beltgrasp.robot.camera_poses import diagonal_view
    from beltgrasp.world.config import WorkcellConfig
    from beltgrasp.world.sim import SimWorld

    model = db.get("006_mustard_bottle")
    T_place = make_transform(rot_z(0.7), [-1.22, 0.50, 0.002])
    poses = PipelineConfig()
    with SimWorld(WorkcellConfig(), [PlacedObject(model, T_place, "bottle")]) as world:
        world.settle(0.5)
        move_camera_to(world, diagonal_view(poses.global_eye_m, poses.global_target_m), "motion")
        frame = world.camera.capture()
        T_true = world.object_pose(0)
    assert frame.instance_ids is not None
    det = Detection.from_mask(frame.instance_ids == 0, "bottle", 0.9, 0)
    obs = prepare_observation(object_cloud(frame, det), frame, belt_z_m=0.0)
    reg = register(obs, model)
    err_t = float(np.linalg.norm(reg.T_world_model[:3, 3] - T_true[:3, 3]))
    err_r = float(np.degrees(rotation_angle(reg.T_world_model[:3, :3], T_true[:3, :3])))
    assert err_t < TRANSLATION_TOL_M, err_t
    assert err_r < ROTATION_TOL_DEG, err_r
    assert reg.fitness > 0.9
    assert reg.score > 0.9
    assert set(reg.seconds) == {"features", "ransac", "icp", "score"}


def test_two_sided_score_prefers_own_model_over_larger_one(db, render_frame) -> None:  # type: ignore[no-untyped-def]
    """One-sided fitness is near 1 for a larger model too; the two-sided score is not."""
    model = db.get("005_tomato_soup_can")
    frame = render_frame(
        [(model.mesh, make_transform(translation=[-1.2, 0.5, 0.0]))], np.random.default_rng(1)
    )
    det = Detection.from_mask(frame.instance_ids == 0, "can", 0.9, 0)
    obs = prepare_observation(object_cloud(frame, det), frame, belt_z_m=0.0)
    own = register(obs, model)
    big = register(obs, db.get("002_master_chef_can"))
    assert own.score > 0.9
    assert own.score - big.score > 0.1
    assert big.fitness > 0.6  # the paper's S_f alone hardly tells them apart


def test_cylinder_and_sphere_canonicalisation(db) -> None:  # type: ignore[no-untyped-def]
    can = db.get("005_tomato_soup_can")
    T_a = make_transform(rot_z(0.3), [0.1, 0.2, 0.0])
    T_b = make_transform(rot_z(2.1), [0.1, 0.2, 0.0])
    assert np.allclose(canonicalize_symmetry(can, T_a), canonicalize_symmetry(can, T_b))
    ball = db.get("054_softball")
    T_c = make_transform(rot_x(1.0) @ rot_z(0.5), [0.0, 0.0, 0.0])
    T = canonicalize_symmetry(ball, T_c)
    assert np.allclose(T[:3, :3], np.eye(3))
    centre = ball.mesh.bounds.mean(axis=0)
    assert np.allclose(T[:3, :3] @ centre + T[:3, 3], T_c[:3, :3] @ centre + T_c[:3, 3])
    box = db.get("004_sugar_box")
    assert np.allclose(canonicalize_symmetry(box, T_a), T_a)


def test_model_features_disk_cache(db, isolated_cache) -> None:  # type: ignore[no-untyped-def]
    from beltgrasp.matching import features

    cfg = RegistrationConfig(voxel_m=0.0061)  # a voxel size no other test uses
    model = db.get("009_gelatin_box")
    a = model_features(model, cfg)
    assert a.fpfh.shape == (33, len(a.points))
    assert list(isolated_cache.rglob("*.npz"))
    features._MEMORY_FEATURES.clear()
    b = model_features(model, cfg)
    assert np.array_equal(a.fpfh, b.fpfh)


def test_registers_a_model_at_another_scale(db, render_frame) -> None:  # type: ignore[no-untyped-def]
    """The sugar box scaled by 1.3 (no symmetry) is found at scale 1.3 with its pose, and fits better so."""
    model = db.get("004_sugar_box")
    scale = 1.3
    T_true = make_transform(rot_z(0.6), [-1.21, 0.52, 0.0])
    big = model.mesh.copy()
    big.apply_scale(scale)
    frame = render_frame([(big, T_true)], np.random.default_rng(2))
    det = Detection.from_mask(frame.instance_ids == 0, "box", 0.9, 0)
    obs = prepare_observation(object_cloud(frame, det), frame, belt_z_m=0.0)
    scaled = register(obs, model, scale=scale)
    plain = register(obs, model)
    assert scaled.scale == pytest.approx(scale)
    # A point of the model lands where the scaled object's point is: T @ (scale * p).
    corners = np.asarray(model.mesh.bounding_box.vertices)
    want = corners * scale @ T_true[:3, :3].T + T_true[:3, 3]
    got = corners * scale @ scaled.T_world_model[:3, :3].T + scaled.T_world_model[:3, 3]
    sym_err = min(  # the box is unchanged by a half turn about z
        float(np.abs(got - want).max()),
        float(np.abs(got - (corners * scale @ (T_true[:3, :3] @ rot_z(np.pi)).T + T_true[:3, 3])).max()),
    )
    assert sym_err < 2 * TRANSLATION_TOL_M, sym_err
    assert scaled.score > 0.85
    assert scaled.score - plain.score > 0.1
    assert scaled.bottom_gap_m < 0.01
