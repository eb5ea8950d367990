"""The simulated workcell at run time: a :class:`SimWorld` implementing ``beltgrasp.interfaces.World``.

Physics runs only when the world clock advances: motions, waits, sensing and charged computation.
The arm follows its joint trajectory kinematically (the UR5e's position controller tracks to well
under a millimetre, and nothing on the belt can push it), while the fingers are simulated dynamics
under a force-limited position servo, so grasps hold through contact and friction alone.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import Cell
from beltgrasp.errors import ArmStoppedError, InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import invert, make_transform, translation
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects.model import PlacedObject
from beltgrasp.robot.gripper import GripperSpec
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point
from beltgrasp.world.builder import (
    ARM_PREFIX,
    BELT_GEOM,
    VIEW_CAMERA,
    WRIST_CAMERA,
    build_cell,
)
from beltgrasp.world.clock import WorldClock
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.gripper_model import GripperController
from beltgrasp.world.rendering import render_rgbd_ids
from beltgrasp.world.truth import RobotContacts

log = logging.getLogger(__name__)

ARM_JOINTS = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)

SpeedProfile = Callable[[float], float]
"""Belt speed (m/s) as a function of world time (s)."""


class SimBelt:
    """The belt: surface velocity along +x, ramped between commanded speeds."""

    def __init__(self, world: SimWorld, ramp_s: float) -> None:
        self._w = world
        self._ramp_s = ramp_s
        self._target = 0.0
        self._current = 0.0
        self._profile: SpeedProfile | None = None
        self._ramp_from = 0.0
        self._ramp_target = 0.0

    def speed_m_s(self) -> float:
        """Commanded speed, m/s."""
        return self._profile(self._w.data.time) if self._profile else self._target

    def actual_speed_m_s(self) -> float:
        """Surface speed right now (during a ramp it differs from the command)."""
        return self._current

    def set_speed(self, speed_m_s: float) -> None:
        """Run the belt at ``speed_m_s`` along +x (reached after the configured ramp)."""
        if not math.isfinite(speed_m_s):
            raise ValueError(f"belt speed must be finite, got {speed_m_s}")
        self._profile = None
        self._target = float(speed_m_s)

    def set_profile(self, profile: SpeedProfile) -> None:
        """Drive the belt by a speed profile ``v(t)`` in m/s of world time (ramp still applies)."""
        self._profile = profile

    def _before_step(self, dt: float) -> None:
        target = self.speed_m_s()
        if target != self._ramp_target:
            self._ramp_from, self._ramp_target = self._current, target
        if self._ramp_s <= 0.0:
            self._current = target
        else:
            # Any speed change takes ramp_s (at least 0.05 m/s per ramp_s): a fixed fast slope knocked
            # tall clutter over at start (measured: a 32 cm bottle tipped at 1.5 m/s², felling a box).
            max_change = dt * max(abs(target - self._ramp_from), 0.05) / self._ramp_s
            self._current += float(np.clip(target - self._current, -max_change, max_change))
        self._w.model.geom_surfacevel[self._w.belt_geom_id, 0] = self._current


FORCE_CHECK_EVERY_STEPS = 2
"""Physics steps between checks of the protective stop's contact forces (4 ms at the 2 ms step)."""


RECOVERY_GRACE_S = 0.5
"""Seconds after a protective stop is unlocked during which contact forces do not stop the arm again."""


class SimArm:
    """The UR5e, following joint trajectories in world time."""

    def __init__(self, world: SimWorld, limits: JointLimits, protective_stop_force_n: float = 0.0) -> None:
        self._w = world
        self.limits = limits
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
        return np.eye(4)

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

    def start(self, trajectory: JointTrajectory) -> float:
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
        the arm's force sensing would feel.
        """
        if self._contacts is None or self._fault is not None or self.protective_stop_force_n <= 0.0:
            return
        if self._w.data.time < self._grace_until_s:
            return
        squeezing = self._w.gripper.is_squeezing()
        held = set(self._w.held_instances()) if squeezing else set()
        contacts = [c for c in self._contacts.current(not squeezing) if c[0] not in held]
        worst = max(contacts, key=lambda c: c[2], default=None)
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


class SimGripper:
    """The parallel gripper: force-limited position servo, closing ramped at the spec's speed."""

    def __init__(self, world: SimWorld, controller: GripperController, spec: GripperSpec) -> None:
        self._w = world
        self._ctl = controller
        self._spec = spec

    @property
    def spec(self) -> GripperSpec:
        """The gripper geometry."""
        return self._spec

    def width_m(self) -> float:
        """Current opening between the pads, metres."""
        return float(self._ctl.width_m())

    def _move_until_settled(self, width_m: float, stage: str, timeout_s: float | None = None) -> None:
        if timeout_s is None:  # a full stroke at the closing speed, plus time to settle
            timeout_s = self._spec.stroke_m / self._spec.closing_speed_m_s + 0.5
        self._ctl.command_width(width_m)
        t_start = self._w.data.time
        t_end = t_start + timeout_s
        still_s = 0.0
        chunk = 0.01
        try:
            while self._w.data.time < t_end:
                self._w._advance(chunk)  # one timeline entry for the whole motion, below
                if self._ctl.is_settled():
                    still_s += chunk
                    if still_s >= 0.05:
                        return
                else:
                    still_s = 0.0
            log.warning("gripper did not settle within %.1f s (commanded %.3f m)", timeout_s, width_m)
        finally:
            self._w.clock.record(stage, t_start, self._w.data.time - t_start, "motion")

    def open(self, width_m: float | None = None, blocking: bool = True) -> None:
        """Open to ``width_m`` (default: the full stroke).

        Args:
            width_m: target opening, metres.
            blocking: wait until the fingers stop; otherwise they move while the world advances
                (e.g. pre-shaping the hand during an arm motion).
        """
        w = self._spec.stroke_m if width_m is None else self._spec.clamp_width(width_m)
        if blocking:
            self._move_until_settled(w, "motion:gripper_open")
        else:
            self._ctl.command_width(w)

    def close(self) -> float:
        """Close under force control until the fingers stop; returns the final opening, metres."""
        self._move_until_settled(0.0, "motion:gripper_close")
        return self.width_m()

    def set_width(self, width_m: float) -> None:
        """Set the opening instantly (set-up only: no time passes)."""
        self._ctl.reset_width(width_m)

    def is_grasping(self) -> bool:
        """Whether both pads touch something that is not the gripper."""
        return bool(self._ctl.is_grasping())

    def is_squeezing(self) -> bool:
        """Whether the jaws are closing past where they are, or hold something between them."""
        return self._ctl.target_width_m < self.width_m() - 1e-3 or self.is_grasping()

    def _before_step(self, dt: float) -> None:
        self._ctl.step_ramp(dt)


class SimCamera:
    """The wrist RGBD camera: MuJoCo's offscreen renderer plus a D435-like depth noise model."""

    def __init__(self, world: SimWorld) -> None:
        self._w = world
        c = world.config.camera
        self._cfg = c
        self._intrinsics = PinholeIntrinsics.from_fov(
            c.width_px, c.height_px, math.radians(c.fov_x_deg), math.radians(c.fov_y_deg)
        )
        self._rng = np.random.default_rng(c.seed)
        self._renderer: mujoco.Renderer | None = None
        self._cam_id = world.model.camera(WRIST_CAMERA).id

    @property
    def intrinsics(self) -> PinholeIntrinsics:
        """Colour-stream intrinsics."""
        return self._intrinsics

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        """The optical frame's axes are the flange's; it sits at the configured mount point."""
        return translation(self._cfg.mount_xyz_m)

    def _get_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = self._w.make_renderer(self._cfg.height_px, self._cfg.width_px)
        return self._renderer

    def T_world_camera(self) -> NDArray[np.float64]:
        """Pose (4, 4) of the optical frame (x right, y down, z forward) now."""
        d = self._w.data
        R = d.cam_xmat[self._cam_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        return make_transform(R, d.cam_xpos[self._cam_id])

    def capture(self, with_ids: bool = True, with_rgb: bool = True) -> RGBDFrame:
        """Render RGB, metric depth (noisy, with holes) and instance ids at the current world time.

        Args:
            with_ids: also produce per-pixel instance ids (skip for streams that do not need them).
            with_rgb: also render colour (a black image otherwise; for depth-only consumers).
        """
        r = self._get_renderer()
        d = self._w.data
        rgb, z_buffer, seg = render_rgbd_ids(r, d, WRIST_CAMERA, self._w.scene_option(), with_ids, with_rgb)
        depth = self._noisy_depth(z_buffer)
        ids = self._w.instance_ids_from_segmentation(seg) if seg is not None else None
        return RGBDFrame(
            rgb=rgb,
            depth_m=depth,
            T_world_camera=self.T_world_camera(),
            intrinsics=self._intrinsics,
            stamp_s=float(d.time),
            instance_ids=ids,
        )

    def _noisy_depth(self, z: NDArray[np.float32]) -> NDArray[np.float32]:
        c = self._cfg
        z = np.asarray(z, dtype=np.float32)
        noisy = z + self._rng.standard_normal(z.shape, dtype=np.float32) * (
            np.float32(c.depth_noise_per_m) * z * z
        )
        invalid = (z < c.depth_min_m) | (z > c.depth_max_m) | ~np.isfinite(z)
        if c.hole_fraction > 0.0:
            invalid |= self._rng.random(z.shape, dtype=np.float32) < c.hole_fraction
        noisy[invalid] = 0.0
        return noisy

    def stream(
        self, duration_s: float, fps: float, with_ids: bool = True, with_rgb: bool = True
    ) -> Iterator[RGBDFrame]:
        """Frames at ``fps`` for ``duration_s`` of world time.

        Between frames the world advances to the next frame time. If the consumer's processing of a
        frame (timed on the world clock's measure, in charged seconds) takes longer than a
        frame period, the frames that a real stream would have delivered meanwhile are dropped.
        """
        if fps <= 0.0:
            raise ValueError(f"fps must be positive, got {fps}")
        period = 1.0 / fps
        clock = self._w.clock
        t_start = self._w.data.time
        k = 0
        while k * period <= duration_s + 1e-9:
            clock.advance(t_start + k * period - self._w.data.time, "sense:stream", "sense")
            frame = self.capture(with_ids=with_ids, with_rgb=with_rgb)
            t_yield = clock.measure()
            yield frame
            busy = clock.measure() - t_yield  # already in charged seconds
            skipped = int(busy // period)
            if skipped:
                clock.record("sense:frames_dropped", self._w.data.time, skipped * period, "compute")
            k += 1 + skipped

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


@dataclass
class VideoRecorder:
    """Frames of the overview camera at a fixed rate of simulated time."""

    fps: float
    frames: list[NDArray[np.uint8]]
    next_time_s: float = 0.0


class SimWorld:
    """The simulated workcell: arm, gripper, belt, wrist camera and clock over one MuJoCo model.

    Args:
        config: the workcell configuration.
        objects: objects to place, each at its pose in the world frame.
    """

    def __init__(self, config: WorkcellConfig | None = None, objects: Sequence[PlacedObject] = ()) -> None:
        self.config = config or WorkcellConfig()
        cell = build_cell(self.config, list(objects))
        self.spec = cell.spec
        try:
            self.model = cell.spec.compile()
        except ValueError as exc:
            raise InputDataError(f"the workcell model did not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self.object_names = list(cell.object_names)
        self.placed_objects = list(objects)
        self.belt_geom_id = self.model.geom(BELT_GEOM).id
        self.model.geom_surfacevel[self.belt_geom_id, :] = 0.0
        self._object_body_ids = np.array([self.model.body(n).id for n in self.object_names], dtype=int)
        self._geom_to_instance = self._geom_instance_table()
        self.clock = WorldClock(lambda: float(self.data.time), self._advance, self.config.clock)
        limits = JointLimits().scaled(self.config.arm.speed_fraction)
        limits = JointLimits(limits.max_speed_rad_s, tuple([self.config.arm.accel_rad_s2] * 6))
        self.belt = SimBelt(self, self.config.belt.ramp_s)
        self.arm = SimArm(self, limits, self.config.arm.protective_stop_force_n)
        assert cell.gripper_handles is not None
        controller = GripperController(self.model, self.data, cell.gripper_handles, cell.gripper)
        self.gripper = SimGripper(self, controller, cell.gripper)
        self.kinematics = UR5eKinematics(T_flange_tcp=cell.gripper.T_flange_tcp)
        self.arm.set_joint_positions(self.config.arm.home_q_rad)
        self.gripper.set_width(cell.gripper.stroke_m)
        self.camera = SimCamera(self)
        self.robot_contacts = RobotContacts(
            self.model,
            self.data,
            cell.gripper_handles.resolve(self.model).pad_geom_ids,
            controller._gripper_geoms,
            ARM_PREFIX,
            self._geom_to_instance,
        )
        self.arm._contacts = self.robot_contacts
        self._video: VideoRecorder | None = None
        self._video_camera = VIEW_CAMERA
        self._video_renderer: mujoco.Renderer | None = None
        self._step_hooks: list[Callable[[], None]] = []
        self._steps = 0
        mujoco.mj_forward(self.model, self.data)

    # -- time ---------------------------------------------------------------------------------
    def _advance(self, seconds: float) -> None:
        """Step the physics for ``seconds`` of world time."""
        if not math.isfinite(seconds) or seconds < 0.0:
            raise ValueError(f"cannot advance the world by {seconds} s")
        dt = self.model.opt.timestep
        t_end = self.data.time + seconds
        while self.data.time < t_end - 0.5 * dt:
            self.belt._before_step(dt)
            self.arm._before_step()
            self.gripper._before_step(dt)
            mujoco.mj_step(self.model, self.data)
            self._steps += 1
            if self._steps % FORCE_CHECK_EVERY_STEPS == 0:
                self.arm._check_forces()
            for hook in self._step_hooks:
                hook()
            if self._video is not None and self.data.time >= self._video.next_time_s:
                self._record_video_frame()
        self.arm._before_step()
        mujoco.mj_forward(self.model, self.data)

    @property
    def cell(self) -> Cell:
        """The layout this world was built with."""
        return self.config.cell

    def add_step_hook(self, hook: Callable[[], None]) -> None:
        """Call ``hook()`` after every physics step (for monitors such as drop detection)."""
        self._step_hooks.append(hook)

    def settle(self, seconds: float = 1.0) -> None:
        """Let the objects come to rest (belt stopped, not charged to any stage but 'settle')."""
        self.clock.advance(seconds, "settle", "wait")

    # -- state --------------------------------------------------------------------------------
    def shift_object(self, index: int, delta_xyz_m: ArrayLike) -> None:
        """Move an object by ``delta_xyz_m`` (3,) at once, its velocity kept (a disturbance: a push,
        a slide on the belt). No time passes."""
        body = self.model.body(int(self._object_body_ids[index]))
        jnt = int(body.jntadr[0])
        adr = int(self.model.jnt_qposadr[jnt])
        self.data.qpos[adr : adr + 3] += np.asarray(delta_xyz_m, dtype=float).reshape(3)
        mujoco.mj_forward(self.model, self.data)

    def object_pose(self, index_or_name: int | str) -> NDArray[np.float64]:
        """``T_world_object`` (4, 4) of an object now."""
        i = self.object_names.index(index_or_name) if isinstance(index_or_name, str) else index_or_name
        bid = self._object_body_ids[i]
        return make_transform(self.data.xmat[bid].reshape(3, 3), self.data.xpos[bid])

    def held_instances(self) -> list[int]:
        """Indices of the objects both pads touch now (held between the jaws): ground truth."""
        held = self.gripper._ctl.touched_bodies()
        return [i for i, b in enumerate(self._object_body_ids) if int(b) in held]

    def object_positions(self) -> NDArray[np.float64]:
        """Canonical-frame origins (n, 3) of all objects, world frame."""
        return self.data.xpos[self._object_body_ids].copy()

    def max_object_penetration_m(self) -> float:
        """Deepest penetration (m, ≥ 0) between two objects' collision geoms in the current contacts."""
        deepest = 0.0
        is_object = self._geom_to_instance >= 0
        for k in range(self.data.ncon):
            c = self.data.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            if is_object[g1] and is_object[g2] and self._geom_to_instance[g1] != self._geom_to_instance[g2]:
                deepest = max(deepest, -float(c.dist))
        return deepest

    def tcp_pose(self) -> NDArray[np.float64]:
        """``T_world_tcp`` (4, 4) from the simulator's own kinematics."""
        site = self.model.site("gripper/tcp").id
        return make_transform(self.data.site_xmat[site].reshape(3, 3), self.data.site_xpos[site])

    def flange_pose(self) -> NDArray[np.float64]:
        """``T_world_flange`` (4, 4) from the simulator's own kinematics."""
        site = self.model.site(ARM_PREFIX + "attachment_site").id
        return make_transform(self.data.site_xmat[site].reshape(3, 3), self.data.site_xpos[site])

    def T_flange_camera(self) -> NDArray[np.float64]:
        """Pose (4, 4) of the camera's optical frame in the flange frame."""
        return invert(self.flange_pose()) @ self.camera.T_world_camera()

    # -- rendering ----------------------------------------------------------------------------
    def make_renderer(self, height_px: int, width_px: int) -> mujoco.Renderer:
        """An offscreen renderer for this model (close it when done)."""
        return mujoco.Renderer(self.model, height_px, width_px)

    def scene_option(self) -> mujoco.MjvOption:
        """Render visual geoms only (groups 0-2), not the collision hulls (group 3)."""
        opt = mujoco.MjvOption()
        opt.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        return opt

    def _geom_instance_table(self) -> NDArray[np.int32]:
        table = np.full(self.model.ngeom, -1, dtype=np.int32)
        body_to_instance = {int(b): i for i, b in enumerate(self._object_body_ids)}
        for g in range(self.model.ngeom):
            table[g] = body_to_instance.get(int(self.model.geom_bodyid[g]), -1)
        return table

    def instance_ids_from_segmentation(self, seg: NDArray[np.int32]) -> NDArray[np.int32]:
        """Object index per pixel (h, w), -1 elsewhere, from a segmentation render (ids, types)."""
        geom_ids = seg[..., 0]
        is_geom = (seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)) & (geom_ids >= 0)
        out = np.full(geom_ids.shape, -1, dtype=np.int32)
        out[is_geom] = self._geom_to_instance[geom_ids[is_geom]]
        return out

    def render_view(
        self, camera: str = VIEW_CAMERA, size_px: tuple[int, int] | None = None
    ) -> NDArray[np.uint8]:
        """An RGB picture (h, w, 3) from a named camera (the fixed overview by default)."""
        w, h = size_px or self.config.sim.video_size_px
        r = self.make_renderer(h, w)
        try:
            r.update_scene(self.data, camera=camera, scene_option=self.scene_option())
            return r.render().copy()
        finally:
            r.close()

    def render_lookat(
        self,
        lookat_m: ArrayLike,
        distance_m: float,
        azimuth_deg: float = 90.0,
        elevation_deg: float = -50.0,
        size_px: tuple[int, int] = (640, 480),
    ) -> NDArray[np.uint8]:
        """An RGB picture (h, w, 3) from a free camera orbiting ``lookat_m``."""
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = np.asarray(lookat_m, dtype=float)
        cam.distance = distance_m
        cam.azimuth = azimuth_deg
        cam.elevation = elevation_deg
        r = self.make_renderer(size_px[1], size_px[0])
        try:
            r.update_scene(self.data, camera=cam, scene_option=self.scene_option())
            return r.render().copy()
        finally:
            r.close()

    def start_video(self, fps: float | None = None, camera: str = VIEW_CAMERA) -> None:
        """Record a fixed camera at ``fps`` of simulated time from now on."""
        fps = fps or self.config.sim.video_fps
        self._video_camera = camera
        w, h = self.config.sim.video_size_px
        self._video_renderer = self.make_renderer(h, w)
        self._video = VideoRecorder(fps=fps, frames=[], next_time_s=float(self.data.time))
        self._record_video_frame()

    def _record_video_frame(self) -> None:
        assert self._video is not None and self._video_renderer is not None
        self._video_renderer.update_scene(
            self.data, camera=self._video_camera, scene_option=self.scene_option()
        )
        self._video.frames.append(self._video_renderer.render().copy())
        self._video.next_time_s += 1.0 / self._video.fps

    def stop_video(self) -> list[NDArray[np.uint8]]:
        """Stop recording and return the frames."""
        frames = self._video.frames if self._video else []
        self._video = None
        if self._video_renderer is not None:
            self._video_renderer.close()
            self._video_renderer = None
        return frames

    def close(self) -> None:
        """Release renderers."""
        self.camera.close()
        self.stop_video()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
