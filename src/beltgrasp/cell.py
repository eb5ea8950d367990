"""The cell: one frozen description of the workcell's layout, read from the config, handed to every stage.

Everything the simulator builds and every stage plans against comes from here: the belt's surface,
centre line, width and ends, where the clutter starts, the box, the fixed planning position ``p_0``
and the gripper fitted to the arm. The world frame is at the UR5e's base, z up, the belt running
along +x past the robot (DESIGN.md, "Defaults for the workcell").

A fact about the cell lives here once. The simulator (``beltgrasp.world``) builds its belt and box from
it; the pipeline reads it from ``world.cell``; a real cell is measured once and written into the same
tables (``[cell.belt]``, ``[cell.box]``, ``[cell]`` in the TOML config).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v}")


@dataclass(frozen=True)
class BeltConfig:
    """The conveyor's top surface and its drive.

    Attributes:
        upstream_x_m: x of the belt's upstream end (where the clutter is placed), out of the arm's reach.
        downstream_x_m: x of the belt's downstream end, where objects fall off.
        center_y_m: y of the belt's centre line (in front of the robot).
        width_m: belt width along y.
        top_z_m: height of the belt's top surface (the robot base's height by default).
        clutter_start_x_m: x where the clutter's centre starts (near the upstream end).
        speed_m_s: running speed along +x: what a command runs the belt at when it is not given one
            (``--speed-cm-s``); the paper's slower mode by default.
        ramp_s: time to ramp between speeds (avoids rocking objects at start).
    """

    upstream_x_m: float = -1.55
    downstream_x_m: float = 0.85
    center_y_m: float = 0.50
    width_m: float = 0.40
    top_z_m: float = 0.0
    clutter_start_x_m: float = -1.25
    speed_m_s: float = 0.055
    ramp_s: float = 0.1

    def __post_init__(self) -> None:
        _finite(
            "belt geometry",
            self.upstream_x_m,
            self.downstream_x_m,
            self.center_y_m,
            self.width_m,
            self.top_z_m,
            self.clutter_start_x_m,
            self.speed_m_s,
            self.ramp_s,
        )
        if self.downstream_x_m <= self.upstream_x_m:
            raise ValueError("belt downstream_x_m must exceed upstream_x_m")
        if self.width_m <= 0:
            raise ValueError("belt width_m must be positive")
        if not self.upstream_x_m < self.clutter_start_x_m < self.downstream_x_m:
            raise ValueError("clutter_start_x_m must lie on the belt")
        if self.ramp_s < 0.0:
            raise ValueError("belt ramp_s must be non-negative")
        if self.speed_m_s <= 0.0:
            raise ValueError("belt speed_m_s (the running speed) must be above 0")

    @property
    def length_m(self) -> float:
        """Belt length along x."""
        return self.downstream_x_m - self.upstream_x_m

    @property
    def half_width_m(self) -> float:
        """Half the belt's width."""
        return self.width_m / 2.0

    def contains_xy(self, points_world: NDArray[np.float64], margin_m: float = 0.0) -> NDArray[np.bool_]:
        """Mask (n,) of points (n, 3) whose x, y lie over the belt (grown by ``margin_m``)."""
        p = np.asarray(points_world, dtype=float).reshape(-1, 3)
        return np.asarray(
            (p[:, 0] >= self.upstream_x_m - margin_m)
            & (p[:, 0] <= self.downstream_x_m + margin_m)
            & (np.abs(p[:, 1] - self.center_y_m) <= self.half_width_m + margin_m)
        )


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

    def __post_init__(self) -> None:
        _finite(
            "box geometry", self.center_x_m, self.center_y_m, self.floor_z_m, self.wall_m, *self.inner_size_m
        )
        if min(self.inner_size_m) <= 0.0 or self.wall_m <= 0.0:
            raise ValueError("box inner_size_m and wall_m must be positive")

    @property
    def rim_z_m(self) -> float:
        """Height of the top of the box's walls."""
        return self.floor_z_m + self.inner_size_m[2]

    @property
    def floor_center_world(self) -> NDArray[np.float64]:
        """Centre (3,) of the box's inner floor."""
        return np.array([self.center_x_m, self.center_y_m, self.floor_z_m])

    def contains(self, point_world: NDArray[np.float64], floor_tolerance_m: float = 0.01) -> bool:
        """Whether a point (3,) lies inside the box's inner volume (its floor lowered by the tolerance)."""
        p = np.asarray(point_world, dtype=float).reshape(3)
        sx, sy, sz = self.inner_size_m
        return bool(
            abs(p[0] - self.center_x_m) <= sx / 2.0
            and abs(p[1] - self.center_y_m) <= sy / 2.0
            and self.floor_z_m - floor_tolerance_m <= p[2] <= self.floor_z_m + sz
        )


@dataclass(frozen=True)
class Cell:
    """The workcell's layout: belt, box, the fixed planning position and the gripper.

    Attributes:
        belt: the conveyor.
        box: the box objects are placed in.
        p0_x_m: x of ``p_0``, the fixed position in front of the robot where static planning assumes
            the clutter's centre (its y is the belt's centre line, its z the belt's surface).
        gripper: the gripper's preset name ("robotiq_2f140", the paper's; or "robotiq_2f85").
        roi_height_m: detections whose points rise more than this above the belt are outside the
            belt's region of interest.
    """

    belt: BeltConfig = field(default_factory=BeltConfig)
    box: BoxConfig = field(default_factory=BoxConfig)
    p0_x_m: float = 0.0
    gripper: str = "robotiq_2f140"
    roi_height_m: float = 0.5

    def __post_init__(self) -> None:
        _finite("p0_x_m", self.p0_x_m)
        if not self.belt.upstream_x_m < self.p0_x_m < self.belt.downstream_x_m:
            raise ValueError("p0_x_m must lie on the belt, between its upstream and downstream ends")
        if self.roi_height_m <= 0.0:
            raise ValueError("roi_height_m must be positive")

    @property
    def p0_world(self) -> NDArray[np.float64]:
        """``p_0`` (3,): on the belt's centre line and surface."""
        return np.array([self.p0_x_m, self.belt.center_y_m, self.belt.top_z_m])

    def belt_roi(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """The belt's region of interest as (lo, hi) world corners: over the belt, up to ``roi_height_m``."""
        b = self.belt
        lo = (b.upstream_x_m, b.center_y_m - b.half_width_m, b.top_z_m - 0.02)
        hi = (b.downstream_x_m, b.center_y_m + b.half_width_m, b.top_z_m + self.roi_height_m)
        return lo, hi
