"""Parallel-jaw gripper geometry shared by the simulator and the planners.

One :class:`GripperSpec` describes the hand; ``world`` builds its MuJoCo model from it and the grasp
planners build their collision boxes from it, so planning and physics agree on every millimetre.

The TCP frame: origin at the centre of the closed pads' contact faces, ``z`` the approach direction
(from the palm towards the fingertips, the flange's own ``z``), ``y`` the opening direction (the jaw
axis; finger 0 on ``+y``, finger 1 on ``-y``), ``x = y × z``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import translation


@dataclass(frozen=True)
class Box:
    """An oriented box in some parent frame.

    Attributes:
        name: what it is ("palm", "finger0", "pad0", ...).
        T_parent_box: pose (4, 4) of the box centre in the parent frame.
        half_extents_m: half sizes (3,) along the box's own x, y, z.
    """

    name: str
    T_parent_box: NDArray[np.float64]
    half_extents_m: NDArray[np.float64]


@dataclass(frozen=True)
class GripperSpec:
    """Dimensions of a two-finger parallel gripper, in metres.

    The hand is a palm (a box, from the flange to the finger roots) and two fingers that slide
    symmetrically along the TCP's ``y``; each finger carries a pad on its inner face at its tip.
    The TCP sits at the centre of the pads, so its distance from the flange follows from the sizes.

    Attributes:
        name: preset name.
        stroke_m: maximum opening between the pads' inner faces (the minimum is 0).
        palm_size_m: palm box size (x, y, z); it spans z from the flange to the finger roots.
        finger_length_m: finger length along z, from the palm to the fingertip.
        finger_width_m: finger size along x.
        finger_thickness_m: finger size along y, behind the pad.
        pad_length_m: pad length along z, ending at the fingertip.
        pad_thickness_m: pad size along y (the pad's inner face is the contact face).
        max_force_n: largest grip force the closing actuator applies.
        closing_speed_m_s: speed at which the jaws close (each pad moves at half of it).
        finger_mass_kg: mass of one finger with its pad.
        palm_mass_kg: mass of the palm.
        pad_friction: sliding friction coefficient of the pads.
    """

    name: str
    stroke_m: float
    palm_size_m: tuple[float, float, float]
    finger_length_m: float
    finger_width_m: float
    finger_thickness_m: float
    pad_length_m: float
    pad_thickness_m: float
    max_force_n: float = 100.0
    closing_speed_m_s: float = 0.1
    finger_mass_kg: float = 0.1
    palm_mass_kg: float = 0.9
    pad_friction: float = 1.2

    def __post_init__(self) -> None:
        if self.stroke_m <= 0.0:
            raise ValueError(f"stroke_m must be positive, got {self.stroke_m}")
        if self.pad_length_m > self.finger_length_m:
            raise ValueError("pad_length_m cannot exceed finger_length_m")

    @property
    def flange_to_tcp_m(self) -> float:
        """Distance from the flange to the TCP (the centre of the pads) along the approach axis."""
        return self.palm_size_m[2] + self.finger_length_m - self.pad_length_m / 2.0

    @property
    def palm_end_z_m(self) -> float:
        """z of the palm's end face (the finger roots) in the TCP frame (negative: behind the TCP)."""
        return -self.flange_to_tcp_m + self.palm_size_m[2]

    @property
    def fingertip_z_m(self) -> float:
        """z of the fingertips in the TCP frame."""
        return self.palm_end_z_m + self.finger_length_m

    @property
    def tcp_from_palm_end_m(self) -> float:
        """Distance from the palm's end face to the TCP along z."""
        return -self.palm_end_z_m

    @property
    def T_flange_tcp(self) -> NDArray[np.float64]:
        """Pose (4, 4) of the TCP in the robot flange frame."""
        return translation([0.0, 0.0, self.flange_to_tcp_m])

    def clamp_width(self, width_m: float) -> float:
        """An opening clipped to ``[0, stroke_m]``."""
        return float(np.clip(width_m, 0.0, self.stroke_m))

    def fits(self, width_m: float, clearance_m: float = 0.0) -> bool:
        """Whether an object ``width_m`` wide fits between the open pads with ``clearance_m`` to spare."""
        return 0.0 < width_m + clearance_m <= self.stroke_m

    def collision_boxes(self, width_m: float) -> list[Box]:
        """Palm, fingers and pads as boxes in the TCP frame, with the pads' inner faces ``width_m`` apart.

        Args:
            width_m: opening between the pads' inner faces, clipped to the stroke.
        """
        w = self.clamp_width(width_m)
        boxes = [
            Box(
                "palm",
                translation([0.0, 0.0, -self.flange_to_tcp_m + self.palm_size_m[2] / 2.0]),
                np.asarray(self.palm_size_m, dtype=float) / 2.0,
            )
        ]
        finger_half = np.array([self.finger_width_m, self.finger_thickness_m, self.finger_length_m]) / 2.0
        pad_half = np.array([self.finger_width_m, self.pad_thickness_m, self.pad_length_m]) / 2.0
        finger_z = self.palm_end_z_m + self.finger_length_m / 2.0
        pad_z = self.fingertip_z_m - self.pad_length_m / 2.0
        for i, side in enumerate((1.0, -1.0)):
            pad_y = side * (w / 2.0 + self.pad_thickness_m / 2.0)
            finger_y = side * (w / 2.0 + self.pad_thickness_m + self.finger_thickness_m / 2.0)
            boxes.append(Box(f"finger{i}", translation([0.0, finger_y, finger_z]), finger_half))
            boxes.append(Box(f"pad{i}", translation([0.0, pad_y, pad_z]), pad_half))
        return boxes

    def closing_region(self, width_m: float) -> Box:
        """The box swept by the pads' inner faces when closing from ``width_m`` (in the TCP frame)."""
        w = self.clamp_width(width_m)
        return Box(
            "closing_region",
            translation([0.0, 0.0, self.fingertip_z_m - self.pad_length_m / 2.0]),
            np.array([self.finger_width_m / 2.0, w / 2.0, self.pad_length_m / 2.0]),
        )


ROBOTIQ_2F140 = GripperSpec(
    name="robotiq_2f140",
    stroke_m=0.140,
    palm_size_m=(0.075, 0.150, 0.120),
    finger_length_m=0.100,
    finger_width_m=0.030,
    finger_thickness_m=0.012,
    pad_length_m=0.045,
    pad_thickness_m=0.006,
)
"""The Robotiq 2F-140: 140 mm stroke, 30 mm wide pads; TCP 197.5 mm from the flange."""

ROBOTIQ_2F85 = GripperSpec(
    name="robotiq_2f85",
    stroke_m=0.085,
    palm_size_m=(0.065, 0.100, 0.100),
    finger_length_m=0.075,
    finger_width_m=0.022,
    finger_thickness_m=0.010,
    pad_length_m=0.035,
    pad_thickness_m=0.005,
)
"""The Robotiq 2F-85: 85 mm stroke, 22 mm wide pads; TCP 157.5 mm from the flange."""

GRIPPER_PRESETS: dict[str, GripperSpec] = {g.name: g for g in (ROBOTIQ_2F140, ROBOTIQ_2F85)}


def gripper_preset(name: str) -> GripperSpec:
    """A gripper by preset name, with an error listing the presets on a typo."""
    try:
        return GRIPPER_PRESETS[name]
    except KeyError:
        from beltgrasp.errors import ConfigError

        raise ConfigError(f"unknown gripper '{name}'; presets: {', '.join(GRIPPER_PRESETS)}") from None
