"""The real cell as a :class:`~beltgrasp.interfaces.World`: the UR5e, the 2F-140, the D435 and the belt.

``with RealWorld(cell, config) as world:`` connects every device (camera, arm, gripper, belt) and, on the
way out, stops the arm and closes them all, also after an error. A device that fails to connect closes
the ones already open before the error goes on.

A dry run (``dry_run=True``) connects only the camera (or its recording): the arm and gripper are
:class:`DryRunArm` and :class:`DryRunGripper`, which send nothing, take every motion at once and keep
what would have been sent, so the task cycle's front (global detection, matching, static planning) and
its plans can be looked at before the first real motion.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import Cell
from beltgrasp.errors import ArmStoppedError, ConfigError
from beltgrasp.hardware.belt_drive import BeltDriveConfig, FixedBelt, ModbusBelt
from beltgrasp.hardware.realsense import RealSenseCamera, RealSenseConfig
from beltgrasp.hardware.robotiq import RobotiqConfig, RobotiqGripper
from beltgrasp.hardware.ur_arm import Connector, URArm, URConfig
from beltgrasp.hardware.wall_clock import WallClock
from beltgrasp.interfaces import Belt, Camera, Clock, Gripper
from beltgrasp.robot.gripper import GripperSpec, gripper_preset
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.safety import check_trajectory
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RealCellConfig:
    """The devices of the real cell (``[real]`` in the cell's TOML). The layout is ``[cell]``'s.

    Attributes:
        arm: the UR5e (its address, limits, base pose and safety envelope).
        gripper: the Robotiq URCap socket; its host defaults to the arm's (the URCap runs there).
        camera: the D435, or a recording of one.
        belt: the conveyor.

    The arm's motion limits and home configuration are ``[arm]``'s, which the twin uses too.
    """

    arm: URConfig = field(default_factory=URConfig)
    gripper: RobotiqConfig = field(default_factory=RobotiqConfig)
    camera: RealSenseConfig = field(default_factory=RealSenseConfig)
    belt: BeltDriveConfig = field(default_factory=BeltDriveConfig)


class DryRunArm:
    """An arm that sends nothing: each motion is checked against the envelope, kept, and done at once."""

    def __init__(
        self,
        q_rad: NDArray[np.float64],
        limits: JointLimits,
        kinematics: UR5eKinematics,
        check: Callable[[JointTrajectory], None],
    ) -> None:
        self._q = np.asarray(q_rad, dtype=float).copy()
        self.limits = limits
        self.kinematics = kinematics
        self._check = check
        self.sent: list[tuple[str, JointTrajectory]] = []  # (stage, motion) that a real arm would run
        self.fault: ArmStoppedError | None = None

    @property
    def T_world_base(self) -> NDArray[np.float64]:
        return self.kinematics.T_world_base.copy()

    def joint_positions(self) -> NDArray[np.float64]:
        return self._q.copy()

    def joint_positions_at(self, t_s: float) -> NDArray[np.float64]:
        return self._q.copy()  # it stands wherever it was last put

    def _take(self, trajectory: JointTrajectory, stage: str) -> None:
        if np.max(np.abs(trajectory.start - self._q)) > 1e-3:
            raise ValueError("trajectory does not start at the arm's current configuration")
        self._check(trajectory)
        self.sent.append((stage, trajectory))
        self._q = trajectory.end.copy()
        log.info("dry run: %s not sent (%.2f s)", stage, trajectory.duration_s)

    def start(self, trajectory: JointTrajectory, stage: str = "motion") -> float:
        self._take(trajectory, stage)
        return 0.0

    def move(self, trajectory: JointTrajectory, stage: str = "motion") -> None:
        self._take(trajectory, stage)

    def is_moving(self) -> bool:
        return False

    def stop(self) -> None:
        pass

    def clear_fault(self) -> None:
        pass


class DryRunGripper:
    """A gripper that moves nothing; it reports the width it was last asked for."""

    def __init__(self, spec: GripperSpec) -> None:
        self._spec = spec
        self._width = spec.stroke_m
        self.commands: list[tuple[str, float]] = []

    @property
    def spec(self) -> GripperSpec:
        return self._spec

    def open(self, width_m: float | None = None, blocking: bool = True) -> None:
        self._width = self._spec.stroke_m if width_m is None else self._spec.clamp_width(width_m)
        self.commands.append(("open", self._width))

    def close(self) -> float:
        self.commands.append(("close", 0.0))
        return self._width

    def width_m(self) -> float:
        return self._width

    def object_detected(self) -> bool:
        # Consistent with the width it reports: a close keeps the opening, as if an object held it.
        return bool(self.commands) and self.commands[-1][0] == "close"


class RealWorld:
    """The real cell. Use as a context manager (see the module's docstring).

    Args:
        cell: the layout (belt, box, ``p_0``, gripper), the same description the twin is built from.
        config: the devices.
        limits: the joint limits every plan keeps (``[arm]``'s).
        home_q_rad: where a dry run's arm starts (``[arm]``'s home; no arm is read in a dry run).
        dry_run: connect only the camera; the arm and gripper send nothing.
        ur_connector: makes ur_rtde's interfaces (a test passes a stand-in's).
    """

    def __init__(
        self,
        cell: Cell,
        config: RealCellConfig,
        limits: JointLimits,
        home_q_rad: tuple[float, ...],
        dry_run: bool = False,
        ur_connector: Connector | None = None,
    ) -> None:
        self._cell = cell
        self.config = config
        self.dry_run = dry_run
        self._clock = WallClock()
        spec = gripper_preset(cell.gripper)
        self.kinematics = UR5eKinematics(
            T_flange_tcp=spec.T_flange_tcp,
            T_world_base=config.arm.T_world_base.matrix(),
            calibration=config.arm.dh_calibration,
        )
        self._arm: Any
        self._gripper: Any
        if dry_run:
            self._arm = DryRunArm(
                np.asarray(home_q_rad, dtype=float),
                limits,
                self.kinematics,
                lambda t: check_trajectory(t, self.kinematics, cell.belt, config.arm.envelope),
            )
            self._gripper = DryRunGripper(spec)
        else:
            if not config.arm.host:
                raise ConfigError(
                    "[real.arm] host is empty: set it to the UR controller's address (or --dry-run)"
                )
            kwargs = {} if ur_connector is None else {"connector": ur_connector}
            self._arm = URArm(config.arm, self.kinematics, cell.belt, self._clock, limits, **kwargs)
            gripper_cfg = (
                config.gripper if config.gripper.host else replace(config.gripper, host=config.arm.host)
            )
            self._gripper = RobotiqGripper(gripper_cfg, spec)
        self._camera = RealSenseCamera(config.camera, self._clock, self._camera_pose_at)
        belt_cfg = config.belt
        self._belt: Any = (
            ModbusBelt(belt_cfg) if belt_cfg.kind == "modbus" and not dry_run else FixedBelt(belt_cfg)
        )
        self._open: list[Callable[[], None]] = []

    def _camera_pose_at(self, stamp_s: float) -> NDArray[np.float64]:
        # The arm's pose at the frame's exposure, from the arm's readings around it.
        q = self._arm.joint_positions_at(stamp_s)
        return self.kinematics.flange_pose(q) @ self._camera.T_flange_camera

    # -- lifecycle --------------------------------------------------------------------------------
    def connect(self) -> None:
        """Connect every device, camera first (it is the one a dry run needs)."""
        steps: list[tuple[Any, str, str]] = [(self._camera, "connect", "close")]
        if not self.dry_run:
            steps += [(self._arm, "connect", "close"), (self._gripper, "connect", "disconnect")]
        if isinstance(self._belt, ModbusBelt):
            steps.append((self._belt, "connect", "close"))
        try:
            for device, up, down in steps:
                getattr(device, up)()
                self._open.append(getattr(device, down))
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop the arm and close every device that is open (newest first). Safe to call twice."""
        try:
            self._arm.stop()
        except Exception as exc:
            log.error("could not stop the arm on closing: %s", exc)
        while self._open:
            down = self._open.pop()
            try:
                down()
            except Exception as exc:  # closing the rest matters more than this one's trouble
                log.error("closing a device failed: %s", exc)

    def __enter__(self) -> RealWorld:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- the World protocol -----------------------------------------------------------------------
    @property
    def cell(self) -> Cell:
        return self._cell

    @property
    def camera(self) -> Camera:
        return self._camera

    @property
    def arm(self) -> Any:
        return self._arm

    @property
    def gripper(self) -> Gripper:
        return self._gripper

    @property
    def belt(self) -> Belt:
        return self._belt

    @property
    def clock(self) -> Clock:
        return self._clock
