"""The simulated UR5e of a :class:`~beltgrasp.world.sim.SimWorld`, with its protective stop.

The arm follows joint trajectories kinematically in world time, and stops when a robot-object
contact force exceeds its limit. One device per module, so that :mod:`beltgrasp.world.sim` holds
only the world that steps them.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import ArmStoppedError
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point
from beltgrasp.world.builder import ARM_PREFIX
from beltgrasp.world.device_host import DeviceHost
from beltgrasp.world.truth import RobotContacts

ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)


RECOVERY_GRACE_S = 0.5
"""Seconds after a protective stop is unlocked during which contact forces do not stop the arm again."""


class SimArm:
    """The UR5e, following joint trajectories in world time."""

    def __init__(
        self,
        world: DeviceHost,
        limits: JointLimits,
        kinematics: UR5eKinematics,
        protective_stop_force_n: float = 0.0,
    ) -> None:
        self._w = world
        self.limits = limits
        self.kinematics = kinematics
        self.protective_stop_force_n = protective_stop_force_n
        self._fault: ArmStoppedError | None = None
        self._contacts: RobotContacts | None = None
        self._grace_until_s = -1.0
        m = world.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(ARM_PREFIX + j).id] for j in ARM_JOINTS])
        self._dadr = np.array([m.jnt_dofadr[m.joint(ARM_PREFIX + j).id] for j in ARM_JOINTS])
        self._traj: JointTrajectory | None = None
        self._t0 = 0.0
        self._hold = np.zeros(6)

    @property
    def T_world_base(self) -> NDArray[np.float64]:
        """The base sits at the world origin."""
        return self.kinematics.T_world_base.copy()

    def joint_positions(self) -> NDArray[np.float64]:
        """Current joint angles (6,), radians."""
        return self._w.data.qpos[self._qadr].copy()

    def set_joint_positions(self, q_rad: ArrayLike) -> None:
        """Teleport the arm (set-up only: no time passes)."""
        q = np.asarray(q_rad, dtype=float).reshape(6)
        self._traj = None
        self._hold = q.copy()
        self._w.data.qpos[self._qadr] = q
        self._w.data.qvel[self._dadr] = 0.0
        mujoco.mj_forward(self._w.model, self._w.data)

    def start(self, trajectory: JointTrajectory, stage: str = "motion") -> float:
        """Begin ``trajectory`` now; returns its end time. It must start at the current configuration.

        Raises:
            ArmStoppedError: the arm is in a protective stop (clear it with :meth:`clear_fault`).
        """
        if self._fault is not None:
            raise self._fault
        q = self.joint_positions()
        if np.max(np.abs(trajectory.start - q)) > 1e-3:
            raise ValueError(
                "trajectory does not start at the arm's current configuration "
                f"(off by {np.max(np.abs(trajectory.start - q)):.4f} rad)"
            )
        self._traj = trajectory
        self._t0 = self._w.data.time
        return self._t0 + trajectory.duration_s

    def is_moving(self) -> bool:
        """Whether a trajectory is still running."""
        return self._traj is not None and self._w.data.time < self._t0 + self._traj.duration_s

    def move(self, trajectory: JointTrajectory, stage: str = "motion") -> None:
        """Execute ``trajectory`` to its end (world time advances by its duration).

        Raises:
            ArmStoppedError: a protective stop before or during the motion (the arm holds where it
                stopped; world time still advanced by the motion's duration).
        """
        end = self.start(trajectory)
        self._w.clock.advance(end - self._w.data.time, stage, "motion")
        if self._fault is not None:
            raise self._fault

    def stop(self) -> None:
        """Stop now and hold the current configuration (a real arm decelerates within its limits)."""
        self._traj = None
        self._hold = self.joint_positions()

    @property
    def fault(self) -> ArmStoppedError | None:
        """The protective stop that holds the arm, or None."""
        return self._fault

    def clear_fault(self) -> None:
        """Unlock a protective stop: the arm accepts motions again.

        The force check then rests for ``RECOVERY_GRACE_S``: the arm stopped in contact, and the
        move that backs it away starts against what it hit.
        """
        self._fault = None
        self._grace_until_s = float(self._w.data.time) + RECOVERY_GRACE_S

    def _check_forces(self) -> None:
        """The protective stop: a robot-object contact force above the limit stops the arm.

        The pads' contacts do not count while the jaws squeeze, nor any contact with an object they
        hold: that force is the grip and the held load, internal to the hand, not an external push
        the arm's force sensing would feel. Nor do the contacts of an object the robot bears alone
        (:meth:`~beltgrasp.world.truth.RobotContacts.carried`): a held box turned in the jaws and
        pressed against the wrist stopped the arm at 151 N in the README's demo (box1 of P1-C2-A1,
        in the carry, d961365), a force no joint of a real arm feels.
        """
        if self._contacts is None or self._fault is not None or self.protective_stop_force_n <= 0.0:
            return
        if self._w.data.time < self._grace_until_s:
            return
        squeezing = self._w.gripper.is_squeezing()
        held = set(self._w.held_instances()) if squeezing else set()
        contacts = [c for c in self._contacts.current(not squeezing) if c[0] not in held]
        if max((c[2] for c in contacts), default=0.0) <= self.protective_stop_force_n:
            return  # the common case: nothing near the limit, no need to ask what the robot carries
        carried = self._contacts.carried()
        worst = max((c for c in contacts if c[0] not in carried), key=lambda c: c[2], default=None)
        if worst is None or worst[2] <= self.protective_stop_force_n:
            return
        instance, part, force = worst
        t = float(self._w.data.time)
        self.stop()
        self._fault = ArmStoppedError(
            f"protective stop at t = {t:.2f} s: {force:.0f} N on the {part} "
            f"(limit {self.protective_stop_force_n:.0f} N)",
            "protective_stop",
            {"time_s": round(t, 4), "force_n": round(force, 1), "part": part, "instance": instance},
        )

    def move_to(self, q_goal_rad: ArrayLike, stage: str = "motion") -> JointTrajectory:
        """Point-to-point motion to ``q_goal_rad`` under the arm's limits; returns the trajectory."""
        traj = plan_point_to_point(self.joint_positions(), q_goal_rad, self.limits)
        self.move(traj, stage)
        return traj

    def _before_step(self) -> None:
        d = self._w.data
        if self._traj is not None:
            t = d.time - self._t0
            q = self._traj.position(t)
            qd = self._traj.velocity(t)
            if t >= self._traj.duration_s:
                self._hold = self._traj.end.copy()
                self._traj = None
        else:
            q, qd = self._hold, np.zeros(6)
        d.qpos[self._qadr] = q
        d.qvel[self._dadr] = qd
