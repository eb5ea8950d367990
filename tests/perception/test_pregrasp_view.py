"""The target cut out of a real twin frame from its pregrasp: the sugar box with a soup can touching it.

One world, one frame (the twin's D435-like noise and holes are on). The camera's nearest depth is
lowered from 10.5 cm to 5 cm so that the pads' tips, 9.5 cm in front of it, are measured and the
gripper self-filter has something to remove.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import depth_to_world_points
from beltgrasp.geometry.se3 import invert, make_transform, rot_z
from beltgrasp.objects import open_database
from beltgrasp.perception.pregrasp_view import (
    PregraspView,
    PregraspViewConfig,
    cut_out_target,
    predicted_box,
    tcp_at_capture,
)
from beltgrasp.world.config import CameraConfig, WorkcellConfig
from beltgrasp.world.sim import SimWorld
from pregrasp_scene import capture_from_pregrasp, distance_to, in_a_row, posed_surface

ON_SURFACE_M = 0.005  # a point this near a true surface is on it
MIN_ON_TARGET = 0.95  # share of the cut-out on the true target
MAX_ON_GRIPPER = 0.01  # share of the cut-out inside the gripper's boxes
MIN_NEIGHBOUR_IN_OTHER = 0.90  # share of the neighbour's points kept as other points
TCP_TOL_M = 1e-6
# Predicted pose = truth moved by (dx, dy) m and turned by dyaw rad.
PERTURBATIONS = [
    (0.0, 0.0, 0.0),
    (0.02, 0.0, 0.0),
    (0.0, -0.02, 0.2),
    (-0.015, 0.015, -0.2),
    (0.02, 0.02, 0.1),
]


@pytest.fixture(scope="module")
def scene() -> dict[str, Any]:
    db = open_database("builtin")
    box, can = db.get("004_sugar_box"), db.get("005_tomato_soup_can")
    config = WorkcellConfig(camera=dataclasses.replace(CameraConfig(), depth_min_m=0.05))
    with SimWorld(config, in_a_row([box, can], (-0.40, 0.45), 0.3)) as world:
        world.settle(0.3)
        shot = capture_from_pregrasp(world, 0, 0.3, float(box.extents_m[1]))
        T_box, T_can = world.object_pose(0), world.object_pose(1)
    return {
        "shot": shot,
        "box": box,
        "T_box": T_box,
        "box_surface": posed_surface(box, T_box),
        "can_surface": posed_surface(can, T_can),
        "belt_z_m": config.belt.top_z_m,
    }


def perturbed(T: NDArray[np.float64], dx: float, dy: float, dyaw: float) -> NDArray[np.float64]:
    return make_transform(rot_z(dyaw) @ T[:3, :3], T[:3, 3] + [dx, dy, 0.0])


def cut(scene: dict[str, Any], T_pred: NDArray[np.float64], **kw: Any) -> PregraspView:
    shot = scene["shot"]
    frame = kw.pop("frame", shot.frame)
    box = predicted_box(T_pred, scene["box"].mesh.bounds)
    return cut_out_target(
        frame, shot.T_world_tcp, shot.spec, shot.width_m, box, scene["belt_z_m"], PregraspViewConfig(**kw)
    )


def share_on_gripper(scene: dict[str, Any], points_world: NDArray[np.float64]) -> float:
    shot = scene["shot"]
    inside = np.zeros(len(points_world), dtype=bool)
    for b in shot.spec.collision_boxes(shot.width_m):
        local = (points_world - (shot.T_world_tcp @ b.T_parent_box)[:3, 3]) @ (
            shot.T_world_tcp @ b.T_parent_box
        )[:3, :3]
        inside |= np.all(np.abs(local) <= b.half_extents_m, axis=1)
    return float(inside.mean()) if len(inside) else 0.0


@pytest.mark.parametrize(("dx", "dy", "dyaw"), PERTURBATIONS)
def test_cut_out_is_the_target_not_its_neighbour_or_the_gripper(
    scene: dict[str, Any], dx: float, dy: float, dyaw: float
) -> None:
    view = cut(scene, perturbed(scene["T_box"], dx, dy, dyaw))
    assert view.usable and view.n_target >= 100, view.n_target
    on_target = distance_to(scene["box_surface"], view.target_points_world) < ON_SURFACE_M
    assert on_target.mean() >= MIN_ON_TARGET, on_target.mean()
    assert share_on_gripper(scene, view.target_points_world) < MAX_ON_GRIPPER
    # The neighbour's visible points (away from the contact, where a point is near both) are "other".
    points = np.vstack([view.target_points_world, view.other_points_world])
    in_other = np.r_[np.zeros(view.n_target, dtype=bool), np.ones(view.n_other, dtype=bool)]
    near_can = distance_to(scene["can_surface"], points) < ON_SURFACE_M
    near_box = distance_to(scene["box_surface"], points) < ON_SURFACE_M
    neighbour = near_can & ~near_box
    assert neighbour.sum() >= 100, "the neighbour is not in view"
    assert in_other[neighbour].mean() >= MIN_NEIGHBOUR_IN_OTHER, in_other[neighbour].mean()
    # Normals: unit length, toward the camera.
    normals = view.target_normals_world
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    to_camera = view.T_world_camera[:3, 3] - view.target_points_world
    assert np.all(np.einsum("ij,ij->i", normals, to_camera) > 0.0)


def test_the_gripper_is_seen_and_removed(scene: dict[str, Any]) -> None:
    view = cut(scene, scene["T_box"])
    assert view.n_gripper_px > 0, "the pads are not in view: the self-filter test would be vacuous"
    assert share_on_gripper(scene, view.other_points_world) == 0.0
    # The frame itself has points on the pads.
    frame = scene["shot"].frame
    raw = depth_to_world_points(frame.depth_m, frame.intrinsics, frame.T_world_camera)
    assert share_on_gripper(scene, raw) > 0.0


def test_nothing_on_or_below_the_belt(scene: dict[str, Any]) -> None:
    view = cut(scene, scene["T_box"])
    floor = scene["belt_z_m"] + PregraspViewConfig().min_height_m
    assert view.target_points_world[:, 2].min() > floor
    assert view.other_points_world[:, 2].min() > floor


def test_tcp_at_capture_from_the_frame_and_mount(scene: dict[str, Any]) -> None:
    shot = scene["shot"]
    T = tcp_at_capture(shot.frame, shot.T_flange_camera, shot.spec)
    np.testing.assert_allclose(T, shot.T_world_tcp, atol=TCP_TOL_M)
    # The camera is behind the TCP along the approach and off to the side: at the pregrasp the
    # target's centre is near the image's edge.
    T_camera_tcp = invert(shot.frame.T_world_camera) @ shot.T_world_tcp
    assert T_camera_tcp[2, 3] > 0.0


def test_through_more_noise_than_the_twin_makes(scene: dict[str, Any]) -> None:
    """1 mm of extra depth noise (the twin's is 0.05-0.3 mm at 12-30 cm) keeps the cut-out clean."""
    frame = scene["shot"].frame
    rng = np.random.default_rng(0)
    depth = frame.depth_m.copy()
    valid = depth > 0
    depth[valid] += (rng.standard_normal(int(valid.sum())) * 0.001).astype(np.float32)
    noisy = dataclasses.replace(frame, depth_m=depth)
    view = cut(scene, perturbed(scene["T_box"], 0.015, -0.01, 0.15), frame=noisy)
    on_target = distance_to(scene["box_surface"], view.target_points_world) < ON_SURFACE_M
    assert view.usable and on_target.mean() >= MIN_ON_TARGET, on_target.mean()


def test_a_target_not_where_predicted_is_not_usable(scene: dict[str, Any]) -> None:
    view = cut(scene, perturbed(scene["T_box"], 0.0, -0.15, 0.0))
    assert not view.usable
    assert view.n_other > 0


def test_a_frame_without_depth_is_an_input_error(scene: dict[str, Any]) -> None:
    frame = scene["shot"].frame
    with pytest.raises(InputDataError, match="no usable depth"):
        cut(scene, scene["T_box"], frame=dataclasses.replace(frame, depth_m=frame.depth_m[:10]))


def test_a_frame_of_holes_only_is_a_view_with_nothing_in_it(scene: dict[str, Any]) -> None:
    """All depth nearer than the minimum range: nothing to use, and no error to end the cycle."""
    frame = scene["shot"].frame
    view = cut(scene, scene["T_box"], frame=dataclasses.replace(frame, depth_m=np.zeros_like(frame.depth_m)))
    assert not view.usable and view.n_target == 0 and view.n_other == 0


def test_config_rejects_nonsense() -> None:
    with pytest.raises(ValueError):
        PregraspViewConfig(voxel_m=0.0)
    with pytest.raises(ValueError):
        PregraspViewConfig(max_points=10, min_points=20)


def test_depth_scattered_into_no_smooth_piece_gives_an_unusable_view(scene: dict[str, Any]) -> None:
    """Every gate pixel on a jump (alternate pixels 3 cm nearer, as a glare scatters depth): no
    piece, nothing cut out, and no crash (the soak met this: an IndexError)."""
    frame = scene["shot"].frame
    depth = frame.depth_m.copy()
    v, u = np.indices(depth.shape)
    depth[((u + v) % 2 == 0) & (depth > 0)] -= np.float32(0.03)
    view = cut(scene, scene["T_box"], frame=dataclasses.replace(frame, depth_m=depth))
    assert not view.usable and view.n_target == 0
