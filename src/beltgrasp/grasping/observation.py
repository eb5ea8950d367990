"""The adaptive local observation pose (the paper's "Adaptive Local Detection").

The wrist camera looks straight down (image rows along the motion, see
:func:`beltgrasp.robot.camera_poses.topdown_view`), a fixed height above the clutter's highest
point, with the clutter's frontmost point (the downstream-most point of all object clouds) on the
image's vertical centreline: the camera's optical x axis is the world's +y, so the camera's y must
equal that point's y. Along the belt the camera sits upstream of ``p_0``, at a preferred x, or the
first x toward ``p_0`` where the pose is IK-solvable with the arm clear of the belt.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import Cell
from beltgrasp.errors import InputDataError
from beltgrasp.grasping.reachability import solve_ik
from beltgrasp.grasping.static_types import HOME_Q_RAD, StaticPlannerConfig
from beltgrasp.robot.camera_poses import tcp_for_camera, topdown_view
from beltgrasp.robot.kinematics import UR5eKinematics

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ObservationConfig:
    """Where the local observation pose may go.

    Attributes:
        height_above_top_m: camera height above the clutter's highest point (paper: 30 cm).
        preferred_x_m: camera x tried first (upstream of ``p_0``); the search moves from it toward
            the cell's ``p_0``, never past it.
        search_step_m: step of that search.
        motion_dir: the belt's motion direction (3,), horizontal.
    """

    height_above_top_m: float = 0.30
    preferred_x_m: float = -0.45
    search_step_m: float = 0.02
    motion_dir: tuple[float, float, float] = (1.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.height_above_top_m <= 0.0 or self.search_step_m <= 0.0:
            raise ValueError("height_above_top_m and search_step_m must be positive")


@dataclass(frozen=True, eq=False)
class LocalObservation:
    """The chosen local observation pose.

    Attributes:
        T_world_camera: camera optical frame (4, 4) in the world.
        T_world_tcp: the TCP pose (4, 4) that puts the camera there.
        q_rad: the arm configuration (6,) (IK branch nearest the reference).
        frontmost_point_world: the clutter's frontmost point (3,).
        top_z_m: the clutter's highest z.
    """

    T_world_camera: FloatArray
    T_world_tcp: FloatArray
    q_rad: FloatArray
    frontmost_point_world: FloatArray
    top_z_m: float


def local_observation_pose(
    clouds_world: Sequence[ArrayLike] | NDArray[np.float64],
    kinematics: UR5eKinematics,
    T_flange_camera: ArrayLike,
    q_ref_rad: ArrayLike = HOME_Q_RAD,
    config: ObservationConfig | None = None,
    planner_config: StaticPlannerConfig | None = None,
    *,
    cell: Cell,
    search_to_x_m: float | None = None,
) -> LocalObservation:
    """The top-down camera pose for local detection.

    Args:
        clouds_world: the objects' observed clouds, each (n_i, 3), or one stacked cloud (n, 3), world.
        kinematics: the arm (with the gripper's ``T_flange_tcp``).
        T_flange_camera: hand-eye pose (4, 4) of the camera's optical frame on the flange.
        q_ref_rad: configuration (6,) the IK branch is chosen near.
        config: placement settings.
        planner_config: the link radius of the arm's belt check.
        cell: the cell (its belt, and ``p_0``, where the search for a reachable pose ends).
        search_to_x_m: where the search ends instead of ``p_0`` (a view moved downstream).

    Raises:
        InputDataError: no points, or no IK-solvable pose between ``preferred_x_m`` and ``p_0``.
    """
    cfg = config or ObservationConfig()
    if isinstance(clouds_world, np.ndarray):
        pts = np.asarray(clouds_world, dtype=float).reshape(-1, 3)
    else:
        parts = [np.asarray(c, dtype=float).reshape(-1, 3) for c in clouds_world]
        pts = np.vstack(parts) if parts else np.zeros((0, 3))
    if len(pts) == 0:
        raise InputDataError("the local observation pose needs the clutter's points; none were given")
    motion = np.asarray(cfg.motion_dir, dtype=float)
    motion = motion / np.linalg.norm(motion)
    front = pts[int(np.argmax(pts @ motion))]
    top_z = float(pts[:, 2].max())
    z_cam = top_z + cfg.height_above_top_m
    x0 = cfg.preferred_x_m
    x1 = cell.p0_x_m if search_to_x_m is None else search_to_x_m
    n_steps = int(np.floor(abs(x1 - x0) / cfg.search_step_m + 1e-9)) + 1
    xs = x0 + np.sign(x1 - x0) * cfg.search_step_m * np.arange(n_steps)
    T_flange_camera = np.asarray(T_flange_camera, dtype=float)
    poses = [topdown_view([x, front[1], z_cam], motion) for x in xs]
    T_tcp = np.stack([tcp_for_camera(T, T_flange_camera, kinematics.T_flange_tcp) for T in poses])
    q, _, free = solve_ik(T_tcp, kinematics, q_ref_rad, planner_config, belt=cell.belt)
    ok = np.flatnonzero(free)
    if len(ok) == 0:
        raise InputDataError(
            f"no IK-solvable top-down observation pose at height {z_cam:.3f} m and y {front[1]:.3f} m "
            f"for camera x from {x0:.2f} to {x1:.2f} m; lower height_above_top_m or move preferred_x_m"
        )
    k = int(ok[0])
    if k:
        log.info("local observation pose moved from x %.3f to %.3f m to be reachable", x0, xs[k])
    return LocalObservation(poses[k], T_tcp[k], q[k], front.copy(), top_z)
