"""The simulated wrist RGBD camera of a :class:`~beltgrasp.world.sim.SimWorld`.

MuJoCo's offscreen renderer plus a D435-like depth noise model, single captures and streams in
world time. One device per module, so that :mod:`beltgrasp.world.sim` holds only the world that
steps them.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.geometry.se3 import make_transform
from beltgrasp.interfaces import RGBDFrame, check_keep_frames
from beltgrasp.world.builder import WRIST_CAMERA
from beltgrasp.world.depth_model import apply_d435_edges
from beltgrasp.world.device_host import DeviceHost
from beltgrasp.world.rendering import render_rgbd_ids
from beltgrasp.world.sim_frame import SimFrame

log = logging.getLogger(__name__)


@dataclass
class _KeptFrames:
    """The frames a camera thread would have buffered: depth only, at ``period_s`` from ``next_s``."""

    period_s: float
    next_s: float
    until_s: float
    max_frames: int
    frames: deque[SimFrame] = field(default_factory=deque)
    overflowed: int = 0


class SimCamera:
    """The wrist RGBD camera: MuJoCo's offscreen renderer plus a D435-like depth noise model."""

    def __init__(self, world: DeviceHost) -> None:
        self._w = world
        c = world.config.camera
        self._cfg = c
        self._intrinsics = PinholeIntrinsics.from_fov(
            c.width_px, c.height_px, math.radians(c.fov_x_deg), math.radians(c.fov_y_deg)
        )
        self._rng = np.random.default_rng(c.seed)
        self._renderer: mujoco.Renderer | None = None
        self._cam_id = world.model.camera(WRIST_CAMERA).id
        self._kept: _KeptFrames | None = None
        self._keep_hooked = False

    @property
    def intrinsics(self) -> PinholeIntrinsics:
        """Colour-stream intrinsics."""
        return self._intrinsics

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        """The optical frame at the configured mount point, turned by the mount's rotation (default none)."""
        return PoseConfig(self._cfg.mount_xyz_m, self._cfg.mount_rotvec_rad).matrix()

    def _get_renderer(self) -> mujoco.Renderer:
        if self._renderer is None:
            self._renderer = self._w.make_renderer(self._cfg.height_px, self._cfg.width_px)
        return self._renderer

    def T_world_camera(self) -> NDArray[np.float64]:
        """Pose (4, 4) of the optical frame (x right, y down, z forward) now."""
        d = self._w.data
        R = d.cam_xmat[self._cam_id].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        return make_transform(R, d.cam_xpos[self._cam_id])

    def capture(self, with_ids: bool = True, with_rgb: bool = True) -> SimFrame:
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
        return SimFrame(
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
        if c.depth_model == "d435":
            noisy = apply_d435_edges(noisy, self._intrinsics.fx_px, self._rng, c.d435_edges)
        return noisy

    def keep_frames(self, fps: float, from_s: float, for_s: float, max_frames: int = 600) -> None:
        """Keep depth frames at ``fps`` from world time ``from_s`` until ``from_s + for_s``, for the
        next :meth:`stream` to deliver first, at their own stamps.

        A camera thread's buffer: the program is still computing (matching, planning) while the arm
        already looks at the belt, and the frames of that time are not lost. In the twin the world
        advances a compute charge in one go, so the frames are rendered from a physics step hook,
        each at the time its step's kinematics show. The oldest go past ``max_frames``.
        """
        check_keep_frames(fps, for_s, max_frames)
        self._kept = _KeptFrames(1.0 / fps, from_s, from_s + for_s, max_frames)
        if not self._keep_hooked:
            self._w.add_step_hook(self._keep_frame)
            self._keep_hooked = True

    def _keep_frame(self) -> None:
        kept = self._kept
        if kept is None:
            return
        # After mj_step the kinematics (cam_xpos, geom poses) are those at the step's start.
        shown_s = float(self._w.data.time) - float(self._w.model.opt.timestep)
        if shown_s + 1e-9 < kept.next_s or kept.next_s > kept.until_s + 1e-9:
            return
        frame = dataclasses.replace(self.capture(with_ids=False, with_rgb=False), stamp_s=shown_s)
        if len(kept.frames) == kept.max_frames:
            kept.frames.popleft()
            kept.overflowed += 1
        kept.frames.append(frame)
        while kept.next_s <= shown_s + 1e-9:
            kept.next_s += kept.period_s

    def stream(
        self, duration_s: float, fps: float, with_ids: bool = True, with_rgb: bool = True
    ) -> Iterator[RGBDFrame]:
        """Frames at ``fps`` for ``duration_s`` of world time.

        Frames kept since :meth:`keep_frames` come first (depth only, whatever ``with_rgb`` asks):
        the consumer's time on each is charged to the world, while the camera keeps buffering, until
        it has caught up. Then the live stream: between frames the world advances to the next frame
        time. If the consumer's processing of a live frame (timed on the world clock's measure, in
        charged seconds) takes longer than a frame period, the frames that a real stream would have
        delivered meanwhile are dropped.
        """
        if fps <= 0.0:
            raise ValueError(f"fps must be positive, got {fps}")
        period = 1.0 / fps
        clock = self._w.clock
        end_s = self._w.data.time + duration_s
        last_stamp_s: float | None = None
        try:
            kept = self._kept
            if kept is not None and kept.overflowed:
                log.warning("the camera's buffer overflowed: its %d oldest frames are lost", kept.overflowed)
            if kept is not None and kept.frames:
                # The camera streamed while the program computed: the timeline shows it beside the
                # compute it overlapped (as a motion that ran meanwhile), charging nothing.
                first_s = kept.frames[0].stamp_s
                clock.record("sense:stream", first_s, self._w.data.time - first_s, "sense")
            while kept is not None and kept.frames:
                frame = kept.frames.popleft()
                last_stamp_s = frame.stamp_s
                t_yield = clock.measure()
                yield frame
                clock.advance(clock.measure() - t_yield, "sense:kept_frames", "compute")
        finally:
            self._kept = None
        t_start = self._w.data.time if last_stamp_s is None else last_stamp_s + period
        duration_s = end_s - t_start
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
            # World time may also have passed by a wait (a frame delivered late, an idle consumer):
            # the frame slots already past are gone too, so two frames never share a stamp.
            k = max(k + 1 + skipped, math.ceil((self._w.data.time - t_start) / period - 1e-9))

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
