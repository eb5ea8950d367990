"""The World: the small protocols the pipeline talks to, and their value types.

The simulator (``beltgrasp.world``) and the real cell (``beltgrasp.hardware``) each implement these.
Nothing below ``pipeline`` knows which one it is talking to.

Time: every world has one :class:`Clock`. Motions and waits advance it; computation run under
``clock.compute(stage)`` advances it by the measured compute time (in the simulator) or simply takes
that long (on hardware). So the belt keeps moving while the program thinks, in both worlds.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import Cell
from beltgrasp.errors import ArmStoppedError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.robot.gripper import GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory


@dataclass(frozen=True)
class RGBDFrame:
    """One aligned colour + depth frame: what a camera gives, and nothing a simulator alone knows.

    The twin's frames are :class:`beltgrasp.world.sim_frame.SimFrame`, which adds its ground truth.

    Attributes:
        rgb: colour image (h, w, 3), uint8.
        depth_m: metric depth (h, w), float32, aligned to colour; 0 where the sensor has no depth.
        T_world_camera: pose (4, 4) of the optical frame (x right, y down, z forward) at capture.
        intrinsics: the colour camera's pinhole intrinsics.
        stamp_s: capture time on the world clock, seconds.
        device_stamp_s: the camera's own timestamp of the exposure, seconds on the device's clock
            (a real camera's; None in the twin, whose ``stamp_s`` is exact).
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    T_world_camera: NDArray[np.float64]
    intrinsics: PinholeIntrinsics
    stamp_s: float
    device_stamp_s: float | None = None


@dataclass(frozen=True)
class TimelineEntry:
    """One charge on the world clock.

    Attributes:
        stage: what took the time ("segmentation", "motion:to_pregrasp", "wait", ...).
        start_s: world time when it began, seconds.
        duration_s: world time it took, seconds.
        kind: "compute" (measured), "latency" (configured stand-in), "motion", "wait" or "sense".
    """

    stage: str
    start_s: float
    duration_s: float
    kind: str


class Timeline:
    """The charges on a clock, in order: both worlds' clocks keep one, so their timelines read alike."""

    def __init__(self) -> None:
        self._entries: list[TimelineEntry] = []

    @property
    def timeline(self) -> list[TimelineEntry]:
        """Every charge so far, in order."""
        return list(self._entries)

    def timeline_since(self, start: int) -> list[TimelineEntry]:
        """The charges from index ``start`` on (for monitors that read the timeline as it grows)."""
        return self._entries[start:]

    def record(self, stage: str, start_s: float, duration_s: float, kind: str) -> None:
        """Add an entry (for charges made by the world itself: motions, frames)."""
        self._entries.append(TimelineEntry(stage, start_s, duration_s, kind))

    def totals_s(self) -> dict[str, float]:
        """Seconds charged per stage (top-level charges only)."""
        out: dict[str, float] = {}
        for e in self._entries:
            if e.kind != "compute-detail":
                out[e.stage] = out.get(e.stage, 0.0) + e.duration_s
        return out


@runtime_checkable
class Clock(Protocol):
    """World time, and the charge for computing in it."""

    def now_s(self) -> float:
        """Current world time in seconds."""
        ...

    def compute(self, stage: str) -> AbstractContextManager[None]:
        """Context manager: the enclosed computation costs world time (measured × compute_time_scale)."""
        ...

    def measure(self) -> float:
        """The compute-time measure now, in the seconds :meth:`compute` charges the world (scaled
        as it scales them): a stage's own time budget counts the same seconds the world is charged."""
        ...

    def charge_latency(self, stage: str, seconds: float) -> None:
        """Charge a configured latency (a stand-in for a model this machine does not run)."""
        ...

    def wait(self, seconds: float, stage: str = "wait") -> None:
        """Let ``seconds`` of world time pass (the robot idles, the belt moves)."""
        ...

    def wait_until(self, time_s: float, stage: str = "wait") -> None:
        """Let world time pass until ``time_s`` (no-op if already past)."""
        ...

    def record(self, stage: str, start_s: float, duration_s: float, kind: str) -> None:
        """Add a timeline entry without charging time (a motion that ran while the program computed)."""
        ...

    @property
    def timeline(self) -> list[TimelineEntry]:
        """Everything charged so far, in order."""
        ...


@runtime_checkable
class Camera(Protocol):
    """The wrist RGBD camera."""

    @property
    def intrinsics(self) -> PinholeIntrinsics:
        """Colour-stream intrinsics."""
        ...

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        """Hand-eye calibration: pose (4, 4) of the optical frame in the robot flange frame."""
        ...

    def capture(self) -> RGBDFrame:
        """One frame at the current world time."""
        ...

    def stream(self, duration_s: float, fps: float) -> Iterator[RGBDFrame]:
        """Frames at ``fps`` for ``duration_s`` of world time; world time advances with the stream."""
        ...


@runtime_checkable
class FrameKeepingCamera(Protocol):
    """A camera that can buffer frames while the program computes (optional: a camera without it
    streams only from when it is read)."""

    def keep_frames(self, fps: float, from_s: float, for_s: float, max_frames: int = 600) -> None:
        """Keep frames at ``fps`` from world time ``from_s`` for ``for_s``; the next ``stream()``
        delivers them first, at their own stamps (depth is enough: they may lack colour)."""
        ...


def check_keep_frames(fps: float, for_s: float, max_frames: int) -> None:
    """The arguments of :meth:`FrameKeepingCamera.keep_frames`, checked alike by every camera.

    Raises:
        ValueError: ``fps`` or ``for_s`` is not positive, or ``max_frames`` is below 1.
    """
    if fps <= 0.0 or for_s <= 0.0 or max_frames < 1:
        raise ValueError(
            f"keep_frames needs fps > 0, for_s > 0 and max_frames >= 1, got {fps}, {for_s}, {max_frames}"
        )


@runtime_checkable
class Arm(Protocol):
    """A six-joint arm under joint-trajectory control."""

    @property
    def T_world_base(self) -> NDArray[np.float64]:
        """Pose (4, 4) of the robot base in the world frame."""
        ...

    @property
    def limits(self) -> JointLimits:
        """The joint speed and acceleration limits every planned motion must keep (the arm's own)."""
        ...

    @property
    def kinematics(self) -> UR5eKinematics:
        """The arm's own kinematic model: its base pose, its factory DH calibration, its joint ranges.
        Its tool may be the flange (the twin's) or a tool it was given (the real arm's, for its safety
        envelope): ``pipeline.stages.kinematics_for`` always sets the gripper's."""
        ...

    def joint_positions(self) -> NDArray[np.float64]:
        """Current joint angles (6,), radians."""
        ...

    def start(self, trajectory: JointTrajectory, stage: str = "motion") -> float:
        """Begin executing ``trajectory`` (non-blocking); returns the world time it will end.
        ``stage`` names the motion where an arm keeps a record (the dry run's)."""
        ...

    def is_moving(self) -> bool:
        """Whether a trajectory is still running."""
        ...

    def move(self, trajectory: JointTrajectory, stage: str = "motion") -> None:
        """Execute ``trajectory`` and return when it is done (world time advances by its duration).

        Raises:
            ArmStoppedError: the arm stopped on its own (a protective stop) before or during it.
        """
        ...

    def stop(self) -> None:
        """Stop any motion now and hold still."""
        ...

    def clear_fault(self) -> None:
        """Unlock a protective stop so the arm accepts motions again."""
        ...

    @property
    def fault(self) -> ArmStoppedError | None:
        """The protective stop that holds the arm (it may come while the arm stands still, pushed
        by what the belt brings), or None."""
        ...


@runtime_checkable
class Gripper(Protocol):
    """A parallel-jaw gripper."""

    @property
    def spec(self) -> GripperSpec:
        """Its geometry."""
        ...

    def open(self, width_m: float | None = None, blocking: bool = True) -> None:
        """Open to ``width_m`` (default: full stroke); return when done unless ``blocking`` is False."""
        ...

    def close(self) -> float:
        """Close under force control until the fingers stop; returns the final opening in metres."""
        ...

    def width_m(self) -> float:
        """Current opening between the pads, metres."""
        ...

    def object_detected(self) -> bool:
        """Whether the last motion stopped on something: the gripper's own detection (a Robotiq's
        ``OBJ``), from fingers that stopped short of the request. It cannot tell an object from debris,
        so the pipeline reads it beside the closed width, not instead of it."""
        ...


@runtime_checkable
class Belt(Protocol):
    """The conveyor."""

    def speed_m_s(self) -> float:
        """Commanded surface speed along +x, m/s."""
        ...

    def set_speed(self, speed_m_s: float) -> None:
        """Set the surface speed along +x, m/s (0 stops it)."""
        ...


@runtime_checkable
class World(Protocol):
    """A workcell: what the pipeline is given.

    ``cell`` is the layout the world was built or measured with (belt, box, ``p_0``, gripper): the
    pipeline plans against it, so the stages and the world cannot disagree about the cell.

    A world is a context manager: ``with`` it, and on the way out (also after an error) the arm is
    stopped and every device released (``close``).
    """

    def close(self) -> None:
        """Stop the arm and release every device. Safe to call twice."""
        ...

    def __enter__(self) -> World: ...

    def __exit__(self, *exc_info: object) -> None: ...

    @property
    def cell(self) -> Cell: ...

    @property
    def camera(self) -> Camera: ...

    @property
    def arm(self) -> Arm: ...

    @property
    def gripper(self) -> Gripper: ...

    @property
    def belt(self) -> Belt: ...

    @property
    def clock(self) -> Clock: ...
