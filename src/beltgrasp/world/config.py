"""Configuration of the simulated workcell (all lengths in metres, world frame at the UR5e base, z up).

The layout (belt, box, ``p_0``, gripper) is the shared :class:`beltgrasp.cell.Cell`; what is here is
the twin's own: the camera's noise model, the arm's motion settings, physics and the world clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from beltgrasp.cell import BeltConfig, BoxConfig, Cell
from beltgrasp.robot.trajectory import JointLimits
from beltgrasp.robot.ur5e_dh import NOMINAL, DHCalibration
from beltgrasp.world.clock import ClockConfig
from beltgrasp.world.depth_model import D435EdgeConfig


@dataclass(frozen=True)
class CameraConfig:
    """The wrist RGBD camera (RealSense D435 colour stream, depth aligned to colour).

    Attributes:
        width_px: image width.
        height_px: image height.
        fov_x_deg: horizontal field of view.
        fov_y_deg: vertical field of view.
        mount_xyz_m: camera centre in the robot flange frame; its optical axis is the flange's z
            (the approach axis), image x along the flange's x, image y along the flange's y.
        mount_rotvec_rad: a rotation of the camera on its mount (a rotation vector in the flange
            frame; zero by default). A real mount is never exact: hand-eye calibration is tested on
            a twin whose camera is turned by this.
        depth_min_m: closest measurable depth; nearer pixels read 0 (a hole).
        depth_max_m: farthest measurable depth; farther pixels read 0.
        depth_noise_per_m: depth noise standard deviation grows as ``depth_noise_per_m · z²``
            (stereo error ∝ z²; 0.0037/m is the D435's z²·subpixel/(focal·baseline)).
        hole_fraction: share of pixels dropped at random to zero depth (sensor dropouts).
        seed: seed of the noise generator.
        depth_model: "simple" (the noise and holes above) or "d435", which adds what a D435 does at
            edges: occlusion shadows, flying pixels and 1 mm quantisation
            (:mod:`beltgrasp.world.depth_model`, with ``d435_edges``'s parameters).
        d435_edges: the edge model's parameters.
    """

    width_px: int = 640
    height_px: int = 480
    fov_x_deg: float = 69.0
    fov_y_deg: float = 42.0
    mount_xyz_m: tuple[float, float, float] = (0.075, 0.0, 0.125)
    mount_rotvec_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    depth_min_m: float = 0.105
    depth_max_m: float = 3.0
    depth_noise_per_m: float = 0.0037
    hole_fraction: float = 0.002
    seed: int = 0
    depth_model: Literal["simple", "d435"] = "simple"
    d435_edges: D435EdgeConfig = field(default_factory=D435EdgeConfig)


@dataclass(frozen=True)
class ArmConfig:
    """The UR5e and its motions.

    Attributes:
        home_q_rad: configuration at start, radians.
        speed_fraction: share of the joint speed limit (180°/s) used by point-to-point motions.
        accel_rad_s2: joint acceleration used by point-to-point motions.
        protective_stop_force_n: a contact force between the robot and an object above this stops
            the arm, as the UR5e's protective stop does at its safety force limit (150 N by default
            in its normal safety mode); 0 disables it (the twin then pushes through what it meets).
        dh_calibration: corrections to the nominal DH model the twin builds its arm with, so that
            the twin can be a robot whose geometry is not nominal (link lengths only: ``delta_a_m``
            and ``delta_d_m`` where Menagerie's model has the length); every stage then plans with
            them. The real arm's factory calibration is ``[real.arm] dh_calibration``.
    """

    home_q_rad: tuple[float, ...] = (
        -math.pi / 2,
        -math.pi / 2,
        math.pi / 2,
        -math.pi / 2,
        -math.pi / 2,
        0.0,
    )
    speed_fraction: float = 1.0
    accel_rad_s2: float = 8.0
    protective_stop_force_n: float = 150.0
    dh_calibration: DHCalibration = NOMINAL

    def joint_limits(self) -> JointLimits:
        """The limits every planned motion keeps, in the twin and on the real arm alike."""
        speeds = JointLimits().scaled(self.speed_fraction).max_speed_rad_s
        return JointLimits(speeds, tuple([self.accel_rad_s2] * 6))

    def __post_init__(self) -> None:
        if self.protective_stop_force_n < 0.0:
            raise ValueError("protective_stop_force_n must be 0 (off) or positive")
        if len(self.home_q_rad) != 6:
            raise ValueError("home_q_rad needs 6 joint angles")
        if not 0.0 < self.speed_fraction <= 1.0:
            raise ValueError("speed_fraction must lie in (0, 1]")


@dataclass(frozen=True)
class SimConfig:
    """Physics settings (measured to hold grasps: see DESIGN.md).

    Attributes:
        timestep_s: physics step.
        belt_thickness_m: thickness of the belt's box (its top is the cell's belt surface).
        belt_friction: sliding friction of the belt surface.
        max_hulls_per_object: cap on convex pieces per object (collision cost grows with them).
        video_fps: frame rate of recorded videos (simulated time).
        video_size_px: (width, height) of recorded videos.
        textures: draw scanned objects with their textures (else their mean colour; faster).
    """

    timestep_s: float = 0.002
    belt_thickness_m: float = 0.04
    belt_friction: float = 1.0
    max_hulls_per_object: int = 16
    video_fps: float = 10.0
    video_size_px: tuple[int, int] = (480, 360)
    textures: bool = True

    def __post_init__(self) -> None:
        if self.timestep_s <= 0.0 or self.belt_thickness_m <= 0.0 or self.belt_friction < 0.0:
            raise ValueError("timestep_s and belt_thickness_m must be positive, belt_friction non-negative")


@dataclass(frozen=True)
class WorkcellConfig:
    """Everything about the simulated cell: the shared layout plus the twin's own settings.

    Attributes:
        cell: the layout every stage plans against (belt, box, ``p_0``, gripper).
        camera: the wrist camera and its depth model.
        arm: the UR5e's home pose and motion limits.
        sim: physics settings.
        clock: the world clock (compute-time coupling).
    """

    cell: Cell = field(default_factory=Cell)
    camera: CameraConfig = field(default_factory=CameraConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)

    @property
    def belt(self) -> BeltConfig:
        """The cell's belt."""
        return self.cell.belt

    @property
    def box(self) -> BoxConfig:
        """The cell's box."""
        return self.cell.box
