"""The adaptive local observation pose: height, vertical centreline, reachability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from beltgrasp.cell import Cell
from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import invert, transform_points
from beltgrasp.grasping.observation import ObservationConfig, local_observation_pose
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics

KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
T_FLANGE_CAMERA = np.eye(4)
T_FLANGE_CAMERA[:3, 3] = [0.075, 0.0, 0.125]
D435 = PinholeIntrinsics.from_fov(640, 480, math.radians(69.0), math.radians(42.0))


def clutter(rng: np.random.Generator) -> list[np.ndarray]:
    """Three blobs at the belt's start; the frontmost (max x) point is off the belt's centre line."""
    centres = [(-1.30, 0.45, 0.05), (-1.20, 0.55, 0.08), (-1.12, 0.62, 0.04)]
    return [rng.normal(c, 0.02, (200, 3)) for c in centres]


def test_pose_height_centreline_and_ik() -> None:
    clouds = clutter(np.random.default_rng(0))
    pts = np.vstack(clouds)
    obs = local_observation_pose(clouds, KIN, T_FLANGE_CAMERA, cell=Cell())
    front = pts[np.argmax(pts[:, 0])]
    np.testing.assert_allclose(obs.frontmost_point_world, front)
    # 30 cm above the highest point, looking straight down.
    assert obs.T_world_camera[2, 3] == pytest.approx(pts[:, 2].max() + 0.30, abs=1e-12)
    np.testing.assert_allclose(obs.T_world_camera[:3, 2], [0, 0, -1], atol=1e-12)
    # Image rows run along the motion (+x).
    np.testing.assert_allclose(obs.T_world_camera[:3, 1], [1, 0, 0], atol=1e-12)
    # The frontmost point projects onto the vertical centreline.
    u, v = D435.project(transform_points(invert(obs.T_world_camera), front[None]))[0]
    assert abs(u - D435.cx_px) < 1.0
    # The clutter is upstream of the camera: it appears above the horizontal centreline (enters at the top).
    assert v < D435.cy_px
    # IK-solvable: FK of the configuration puts the camera there.
    T_cam = KIN.flange_pose(obs.q_rad) @ T_FLANGE_CAMERA
    np.testing.assert_allclose(T_cam, obs.T_world_camera, atol=1e-9)
    np.testing.assert_allclose(KIN.tcp_pose(obs.q_rad), obs.T_world_tcp, atol=1e-9)
    assert obs.T_world_camera[0, 3] == pytest.approx(-0.45)


def test_unreachable_preferred_x_moves_toward_p0() -> None:
    clouds = clutter(np.random.default_rng(1))
    obs = local_observation_pose(
        clouds, KIN, T_FLANGE_CAMERA, config=ObservationConfig(preferred_x_m=-1.5), cell=Cell()
    )
    x = obs.T_world_camera[0, 3]
    assert -1.5 < x <= 0.0
    assert len(KIN.ik_all(obs.T_world_tcp)) > 0


def test_no_reachable_pose_is_a_clear_error() -> None:
    clouds = clutter(np.random.default_rng(2))
    with pytest.raises(InputDataError, match="no IK-solvable top-down observation pose"):
        local_observation_pose(
            clouds, KIN, T_FLANGE_CAMERA, config=ObservationConfig(height_above_top_m=2.0), cell=Cell()
        )
    with pytest.raises(InputDataError):
        local_observation_pose([], KIN, T_FLANGE_CAMERA, cell=Cell())
