"""Objects touching in a row on the stopped belt, seen by the twin's wrist camera from a pregrasp.

Shared by the pregrasp cut-out and re-registration tests (tests/perception, tests/matching): one world,
one renderer, a frame per pregrasp. The pregrasp is the grasp from above backed off 8 cm along the
approach, as ``WorldGraspActions.pregrasp_of`` makes it, with the hand open to the pre-close width.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import make_transform, rot_x, rot_z
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.perception.raycast import MeshRayScene
from beltgrasp.robot.gripper import GripperSpec
from beltgrasp.world.sim import SimWorld

PREGRASP_BACK_OFF_M = 0.08  # StaticPlannerConfig.pregrasp_distance_m
PRE_CLOSE_CLEARANCE_M = 0.01  # StaticPlannerConfig.pre_close_clearance_m, on each side
GRASP_BELOW_TOP_M = 0.03
CLEARANCE_M = 0.15  # how far the hand rises between pregrasps
GAP_M = 0.0015  # between touching objects when placed (they settle into contact or stay this close)


@dataclass(frozen=True)
class PregraspShot:
    """One frame from a pregrasp above one of the objects.

    Attributes:
        frame: the wrist camera's frame.
        T_world_tcp: the TCP pose (4, 4) at capture.
        width_m: the jaws' opening at capture.
        spec: the gripper.
        T_flange_camera: the camera's mount (4, 4).
    """

    frame: RGBDFrame
    T_world_tcp: NDArray[np.float64]
    width_m: float
    spec: GripperSpec
    T_flange_camera: NDArray[np.float64]


def in_a_row(
    models: list[ObjectModel], start_xy_m: tuple[float, float], yaw_rad: float
) -> list[PlacedObject]:
    """Objects standing in a row along their common +y (all yawed ``yaw_rad``), each touching the next."""
    R = rot_z(yaw_rad)
    direction = R[:, 1]
    placed = []
    offset = 0.0
    for i, m in enumerate(models):
        if i > 0:
            offset += 0.5 * (float(models[i - 1].extents_m[1]) + float(m.extents_m[1])) + GAP_M
        xyz = np.array([start_xy_m[0], start_xy_m[1], 0.001]) + offset * direction
        placed.append(PlacedObject(m, make_transform(R, xyz), f"{m.model_id}_{i}"))
    return placed


def capture_from_pregrasp(
    world: SimWorld, index: int, grasp_yaw_rad: float, grasp_width_m: float
) -> PregraspShot:
    """Move the hand to the pregrasp above object ``index`` (grasp from above, jaw axis at the yaw's -y)."""
    model = world.placed_objects[index].model
    T = world.object_pose(index)
    top_m = float(T[2, 3] + model.extents_m[2])
    T_grasp = make_transform(
        rot_z(grasp_yaw_rad) @ rot_x(np.pi), [T[0, 3], T[1, 3], top_m - GRASP_BELOW_TOP_M]
    )
    T_pre = T_grasp.copy()
    T_pre[:3, 3] -= PREGRASP_BACK_OFF_M * T_pre[:3, 2]
    # Up from where the hand is, across above everything, then down onto the pregrasp: a joint
    # motion straight between two pregrasps swept the fingers through a 17.6 cm box.
    T_up = world.tcp_pose()
    T_up[2, 3] = max(T_up[2, 3], T_pre[2, 3]) + CLEARANCE_M
    T_over = T_pre.copy()
    T_over[2, 3] = T_up[2, 3]
    for T_goal in (T_up, T_over, T_pre):
        q = world.kinematics.ik_nearest(T_goal, world.arm.joint_positions())
        assert q is not None, "pregrasp out of reach"
        world.arm.move_to(q)
    spec = world.gripper.spec
    world.gripper.open(spec.clamp_width(grasp_width_m + 2 * PRE_CLOSE_CLEARANCE_M))
    return PregraspShot(
        frame=world.camera.capture(),
        T_world_tcp=world.tcp_pose(),
        width_m=world.gripper.width_m(),
        spec=spec,
        T_flange_camera=world.camera.T_flange_camera,
    )


def posed_surface(model: ObjectModel, T_world_object: NDArray[np.float64]) -> MeshRayScene:
    """The model's mesh at its pose, world frame, for distances to its surface."""
    vertices = np.asarray(model.mesh.vertices) @ T_world_object[:3, :3].T + T_world_object[:3, 3]
    return MeshRayScene(vertices, model.mesh.faces)


def distance_to(surface: MeshRayScene, points_world: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distances (n,) of points (n, 3) to a surface."""
    if len(points_world) == 0:
        return np.zeros(0)
    return np.asarray(np.linalg.norm(surface.closest(points_world).points - points_world, axis=1))
