"""Re-registration from real twin frames at the pregrasp: a box and a can, predictions off by 2 cm.

One world: a sugar box, a soup can touching it and a second can touching that one, in a row on the
stopped belt. A frame from the box's pregrasp and one from the first can's (the camera toward the
second can). Each prediction is the true pose moved by a seeded random (dx, dy, dyaw); the target is
cut out around the prediction and re-registered from it, as the closed loop will.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.matching.reregistration import Reregistration, ReregistrationConfig, reregister
from beltgrasp.objects import open_database
from beltgrasp.objects.model import ObjectModel
from beltgrasp.perception.pregrasp_view import PregraspView, cut_out_target, predicted_box
from beltgrasp.world.sim import SimWorld
from pregrasp_scene import PregraspShot, capture_from_pregrasp, in_a_row

N_PERTURBATIONS = 10
MAX_SHIFT_M = 0.02  # per axis
MAX_TURN_RAD = 0.2
MEDIAN_CENTRE_TOL_M = 0.005
WORST_CENTRE_TOL_M = 0.008
YAW_TOL_RAD = 0.05
SLOW_CALL_S = 0.1  # a loose bound: timing belongs in benchmarks


@pytest.fixture(scope="module")
def scene() -> dict[str, Any]:
    db = open_database("builtin")
    box, can = db.get("004_sugar_box"), db.get("005_tomato_soup_can")
    yaw = 0.3
    with SimWorld(objects=in_a_row([box, can, can], (-0.40, 0.45), yaw)) as world:
        world.settle(0.3)
        truth = [world.object_pose(i) for i in range(3)]
        box_shot = capture_from_pregrasp(world, 0, yaw, float(box.extents_m[1]))
        # The camera sits off the TCP along its x: turned a quarter, it looks toward the second can.
        can_shot = capture_from_pregrasp(world, 1, yaw + math.pi / 2, float(can.extents_m[0]))
    return {"box": (box, truth[0], box_shot), "can": (can, truth[1], can_shot), "belt_z_m": 0.0}


def perturbed(T: NDArray[np.float64], dx: float, dy: float, dyaw: float) -> NDArray[np.float64]:
    return make_transform(rot_z(dyaw) @ T[:3, :3], T[:3, 3] + [dx, dy, 0.0])


def view_around(model: ObjectModel, T_pred: NDArray[np.float64], shot: PregraspShot) -> PregraspView:
    box = predicted_box(T_pred, model.mesh.bounds)
    return cut_out_target(shot.frame, shot.T_world_tcp, shot.spec, shot.width_m, box, 0.0)


def centre(model: ObjectModel, T: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.asarray(T[:3, :3] @ model.mesh.bounds.mean(axis=0) + T[:3, 3])


def yaw_between(T_a: NDArray[np.float64], T_b: NDArray[np.float64]) -> float:
    R = T_a[:3, :3] @ T_b[:3, :3].T
    return abs(math.atan2(R[1, 0], R[0, 0]))


def run(
    scene: dict[str, Any], which: str, seed: int, config: ReregistrationConfig | None = None
) -> tuple[list[Reregistration], list[float], list[NDArray[np.float64]]]:
    model, T_true, shot = scene[which]
    rng = np.random.default_rng(seed)
    results, errors, predictions = [], [], []
    for _ in range(N_PERTURBATIONS):
        dx, dy = rng.uniform(-MAX_SHIFT_M, MAX_SHIFT_M, 2)
        dyaw = rng.uniform(-MAX_TURN_RAD, MAX_TURN_RAD) if model.symmetry == "none" else 0.0
        T_pred = perturbed(T_true, dx, dy, dyaw)
        r = reregister(model, 1.0, T_pred, view_around(model, T_pred, shot), config)
        results.append(r)
        errors.append(float(np.linalg.norm((centre(model, r.T_world_model) - centre(model, T_true))[:2])))
        predictions.append(T_pred)
    return results, errors, predictions


def summary(results: list[Reregistration], errors: list[float]) -> str:
    ms = [1000 * r.seconds for r in results]
    return (
        f"centre error median {1000 * np.median(errors):.2f} mm, worst {1000 * max(errors):.2f} mm; "
        f"{np.median(ms):.1f} ms per call (worst {max(ms):.1f}); "
        f"reasons {[r.reason for r in results if not r.ok]}"
    )


def test_box_centre_and_yaw_recovered(scene: dict[str, Any]) -> None:
    _, T_true, _ = scene["box"]
    results, errors, _ = run(scene, "box", seed=1)
    msg = summary(results, errors)
    assert all(r.ok for r in results), msg
    assert np.median(errors) <= MEDIAN_CENTRE_TOL_M, msg
    assert max(errors) <= WORST_CENTRE_TOL_M, msg
    assert max(yaw_between(r.T_world_model, T_true) for r in results) <= YAW_TOL_RAD, msg
    assert all(r.fitness > 0.9 for r in results), msg
    assert all(r.seconds < SLOW_CALL_S for r in results), msg


def test_can_centre_recovered_and_its_yaw_kept(scene: dict[str, Any]) -> None:
    model, _, _ = scene["can"]
    assert model.symmetry == "cylinder"
    results, errors, predictions = run(scene, "can", seed=2)
    msg = summary(results, errors)
    assert all(r.ok for r in results), msg
    assert np.median(errors) <= MEDIAN_CENTRE_TOL_M, msg
    assert max(errors) <= WORST_CENTRE_TOL_M, msg
    for r, T_pred in zip(results, predictions, strict=True):
        np.testing.assert_allclose(r.T_world_model[:3, :3], T_pred[:3, :3], atol=1e-12)
        assert r.correction.dyaw_rad == pytest.approx(0.0, abs=1e-12)
    assert all(r.seconds < SLOW_CALL_S for r in results), msg


def test_planar_keeps_height_roll_and_pitch(scene: dict[str, Any]) -> None:
    model, T_true, shot = scene["box"]
    T_pred = perturbed(T_true, 0.012, -0.015, 0.12)
    T_pred[2, 3] += 0.004  # a prediction 4 mm too high stays 4 mm too high
    r = reregister(model, 1.0, T_pred, view_around(model, T_pred, shot))
    assert r.T_world_model[2, 3] == pytest.approx(T_pred[2, 3], abs=1e-12)
    # A turn about the world's z leaves the rotation's last row (its tilt) as it was.
    np.testing.assert_allclose(r.T_world_model[2, :3], T_pred[2, :3], atol=1e-12)
    assert r.ok and r.correction.distance_m > 0.01


def test_six_degrees_of_freedom_on_request(scene: dict[str, Any]) -> None:
    model, T_true, shot = scene["box"]
    T_pred = perturbed(T_true, 0.012, -0.015, 0.12)
    r = reregister(model, 1.0, T_pred, view_around(model, T_pred, shot), ReregistrationConfig(planar=False))
    assert r.ok, r.reason
    assert np.linalg.norm(r.T_world_model[:3, 3] - T_true[:3, 3]) <= MEDIAN_CENTRE_TOL_M
    assert yaw_between(r.T_world_model, T_true) <= YAW_TOL_RAD


def test_a_correction_beyond_the_limit_is_rejected(scene: dict[str, Any]) -> None:
    model, T_true, shot = scene["box"]
    T_pred = perturbed(T_true, 0.02, 0.0, 0.0)
    view = view_around(model, T_pred, shot)
    r = reregister(model, 1.0, T_pred, view, ReregistrationConfig(max_correction_m=0.01))
    assert not r.ok and r.reason.startswith("implausible correction"), r.reason
    assert r.correction.distance_m == pytest.approx(0.02, abs=0.002)  # it found the truth, 2 cm away
    turned = perturbed(T_true, 0.0, 0.0, 0.15)
    r = reregister(
        model, 1.0, turned, view_around(model, turned, shot), ReregistrationConfig(max_correction_rad=0.1)
    )
    assert not r.ok and "turned" in r.reason, r.reason


@pytest.mark.parametrize(("dx", "dy", "dyaw"), [(0.05, 0.0, 0.3), (-0.04, 0.03, -0.3), (0.0, 0.06, 0.0)])
def test_a_prediction_far_off_is_not_accepted(
    scene: dict[str, Any], dx: float, dy: float, dyaw: float
) -> None:
    """Beyond what the cut-out and the first stage reach, the answer is a rejection, not a wrong pose."""
    model, T_true, shot = scene["box"]
    T_pred = perturbed(T_true, dx, dy, dyaw)
    r = reregister(model, 1.0, T_pred, view_around(model, T_pred, shot))
    assert not r.ok and r.reason, r


def test_through_more_noise_than_the_twin_makes(scene: dict[str, Any]) -> None:
    """1 mm of extra depth noise (the twin's is 0.05-0.3 mm at 12-30 cm)."""
    model, T_true, shot = scene["box"]
    rng = np.random.default_rng(3)
    depth = shot.frame.depth_m.copy()
    valid = depth > 0
    depth[valid] += (rng.standard_normal(int(valid.sum())) * 0.001).astype(np.float32)
    noisy = dataclasses.replace(shot, frame=dataclasses.replace(shot.frame, depth_m=depth))
    T_pred = perturbed(T_true, -0.015, 0.01, -0.15)
    r = reregister(model, 1.0, T_pred, view_around(model, T_pred, noisy))
    assert r.ok, r.reason
    assert np.linalg.norm((centre(model, r.T_world_model) - centre(model, T_true))[:2]) <= MEDIAN_CENTRE_TOL_M
    assert yaw_between(r.T_world_model, T_true) <= YAW_TOL_RAD


def test_too_few_points_is_a_reason_not_an_error(scene: dict[str, Any]) -> None:
    model, T_true, shot = scene["box"]
    view = view_around(model, T_true, shot)
    empty = dataclasses.replace(
        view, target_points_world=np.zeros((0, 3)), target_normals_world=np.zeros((0, 3))
    )
    r = reregister(model, 1.0, T_true, empty)
    assert not r.ok and r.reason.startswith("too few target points")
    np.testing.assert_array_equal(r.T_world_model, T_true)


def test_scale_is_applied_about_the_canonical_origin(scene: dict[str, Any]) -> None:
    """The box registered as a model half its size scaled by 2 lands where the box itself does."""
    model, T_true, shot = scene["box"]
    half = dataclasses.replace(model, mesh=model.mesh.copy().apply_scale(0.5))
    T_pred = perturbed(T_true, 0.01, 0.01, 0.05)
    view = view_around(model, T_pred, shot)
    r = reregister(half, 2.0, T_pred, view)
    assert r.ok, r.reason
    assert np.linalg.norm(r.T_world_model[:3, 3] - T_true[:3, 3]) <= MEDIAN_CENTRE_TOL_M


def test_config_rejects_nonsense() -> None:
    with pytest.raises(ValueError):
        ReregistrationConfig(fine_distance_m=0.05, coarse_distance_m=0.03)
    with pytest.raises(ValueError):
        ReregistrationConfig(max_correction_m=0.0)
