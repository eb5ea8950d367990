"""The simulated workcell at run time: a :class:`SimWorld` implementing ``beltgrasp.interfaces.World``.

Physics runs only when the world clock advances: motions, waits, sensing and charged computation.
The arm follows its joint trajectory kinematically (the UR5e's position controller tracks to well
under a millimetre, and nothing on the belt can push it), while the fingers are simulated dynamics
under a force-limited position servo, so grasps hold through contact and friction alone.

The devices it steps live in their own modules: :mod:`~beltgrasp.world.sim_belt`,
:mod:`~beltgrasp.world.sim_arm`, :mod:`~beltgrasp.world.sim_gripper` and
:mod:`~beltgrasp.world.sim_camera`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.cell import Cell
from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import invert, make_transform
from beltgrasp.objects.model import PlacedObject
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.world.builder import (
    ARM_PREFIX,
    BELT_GEOM,
    VIEW_CAMERA,
    build_cell,
)
from beltgrasp.world.calibration_board import CalibrationBoard
from beltgrasp.world.clock import WorldClock
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.gripper_model import GripperController
from beltgrasp.world.sim_arm import SimArm
from beltgrasp.world.sim_belt import SimBelt
from beltgrasp.world.sim_camera import SimCamera
from beltgrasp.world.sim_gripper import SimGripper
from beltgrasp.world.truth import RobotContacts

FORCE_CHECK_EVERY_STEPS = 2
"""Physics steps between checks of the protective stop's contact forces (4 ms at the 2 ms step)."""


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

    def __init__(
        self,
        config: WorkcellConfig | None = None,
        objects: Sequence[PlacedObject] = (),
        board: CalibrationBoard | None = None,
    ) -> None:
        self.config = config or WorkcellConfig()
        cell = build_cell(self.config, list(objects), board)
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
        limits = self.config.arm.joint_limits()
        self.belt = SimBelt(self, self.config.belt.ramp_s)
        arm_kinematics = UR5eKinematics(calibration=self.config.arm.dh_calibration)
        self.arm = SimArm(self, limits, arm_kinematics, self.config.arm.protective_stop_force_n)
        assert cell.gripper_handles is not None
        controller = GripperController(self.model, self.data, cell.gripper_handles, cell.gripper)
        self.gripper = SimGripper(self, controller, cell.gripper)
        self.kinematics = replace(arm_kinematics, T_flange_tcp=cell.gripper.T_flange_tcp)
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
        """Stop the arm and release the renderers (as the real cell's World stops its arm)."""
        self.arm.stop()
        self.camera.close()
        self.stop_video()

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
