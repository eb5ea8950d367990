"""Configuration of the simulated workcell (all lengths in metres, world frame at the UR5e base, z up)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from beltgrasp.world.clock import ClockConfig


@dataclass(frozen=True)
class BeltConfig:
    """The conveyor: a static box whose top surface moves along +x by surface velocity.

    Attributes:
        upstream_x_m: x of the belt's upstream end (where the clutter is placed), out of the arm's reach.
        downstream_x_m: x of the belt's downstream end, where objects fall off.
        center_y_m: y of the belt's centre line (in front of the robot).
        width_m: belt width along y.
        top_z_m: height of the belt's top surface (the robot base's height by default).
        thickness_m: belt thickness.
        speed_m_s: surface speed along +x once running.
        ramp_s: time to ramp between speeds (avoids rocking objects at start).
        friction: sliding friction of the belt surface.
        clutter_start_x_m: x where the clutter's centre starts (near the upstream end).
    """

    upstream_x_m: float = -1.55
    downstream_x_m: float = 0.85
    center_y_m: float = 0.50
    width_m: float = 0.40
    top_z_m: float = 0.0
    thickness_m: float = 0.04
    speed_m_s: float = 0.055
    ramp_s: float = 0.1
    friction: float = 1.0
    clutter_start_x_m: float = -1.25

    def __post_init__(self) -> None:
        if self.downstream_x_m <= self.upstream_x_m:
            raise ValueError("belt downstream_x_m must exceed upstream_x_m")
        if self.width_m <= 0 or self.thickness_m <= 0:
            raise ValueError("belt width_m and thickness_m must be positive")
        if not self.upstream_x_m < self.clutter_start_x_m < self.downstream_x_m:
            raise ValueError("clutter_start_x_m must lie on the belt")

    @property
    def length_m(self) -> float:
        """Belt length along x."""
        return self.downstream_x_m - self.upstream_x_m


@dataclass(frozen=True)
class BoxConfig:
    """The open box beside the robot that objects are placed in.

    Attributes:
        center_x_m: x of the box centre.
        center_y_m: y of the box centre.
        floor_z_m: height of the box's inner floor.
        inner_size_m: inner size (x, y, z) of the box.
        wall_m: wall thickness.
    """

    center_x_m: float = 0.0
    center_y_m: float = -0.50
    floor_z_m: float = 0.0
    inner_size_m: tuple[float, float, float] = (0.36, 0.36, 0.15)
    wall_m: float = 0.01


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
        depth_min_m: closest measurable depth; nearer pixels read 0 (a hole).
        depth_max_m: farthest measurable depth; farther pixels read 0.
        depth_noise_per_m: depth noise standard deviation grows as ``depth_noise_per_m · z²``
            (stereo error ∝ z²; 0.0037/m is the D435's z²·subpixel/(focal·baseline)).
        hole_fraction: share of pixels dropped at random to zero depth (sensor dropouts).
        seed: seed of the noise generator.
    """

    width_px: int = 640
    height_px: int = 480
    fov_x_deg: float = 69.0
    fov_y_deg: float = 42.0
    mount_xyz_m: tuple[float, float, float] = (0.075, 0.0, 0.125)
    depth_min_m: float = 0.105
    depth_max_m: float = 3.0
    depth_noise_per_m: float = 0.0037
    hole_fraction: float = 0.002
    seed: int = 0


@dataclass(frozen=True)
class ArmConfig:
    """The UR5e and its motions.

    Attributes:
        home_q_rad: configuration at start, radians.
        speed_fraction: share of the joint speed limit (180°/s) used by point-to-point motions.
        accel_rad_s2: joint acceleration used by point-to-point motions.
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

    def __post_init__(self) -> None:
        if len(self.home_q_rad) != 6:
            raise ValueError("home_q_rad needs 6 joint angles")
        if not 0.0 < self.speed_fraction <= 1.0:
            raise ValueError("speed_fraction must lie in (0, 1]")


@dataclass(frozen=True)
class SimConfig:
    """Physics settings (measured to hold grasps: see DESIGN.md).

    Attributes:
        timestep_s: physics step.
        gripper: gripper preset name ("robotiq_2f140" or "robotiq_2f85").
        max_hulls_per_object: cap on convex pieces per object (collision cost grows with them).
        video_fps: frame rate of recorded videos (simulated time).
        video_size_px: (width, height) of recorded videos.
        textures: draw scanned objects with their textures (else their mean colour; faster).
    """

    timestep_s: float = 0.002
    gripper: str = "robotiq_2f140"
    max_hulls_per_object: int = 16
    video_fps: float = 10.0
    video_size_px: tuple[int, int] = (480, 360)
    textures: bool = True


@dataclass(frozen=True)
class WorkcellConfig:
    """Everything about the simulated cell; one TOML table per field overrides it."""

    belt: BeltConfig = field(default_factory=BeltConfig)
    box: BoxConfig = field(default_factory=BoxConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    arm: ArmConfig = field(default_factory=ArmConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
