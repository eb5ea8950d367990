"""The simulated wrist RGBD camera of a :class:`~beltgrasp.world.sim.SimWorld`.

MuJoCo's offscreen renderer plus a D435-like depth noise model, single captures and streams in
world time. One device per module, so that :mod:`beltgrasp.world.sim` holds only the world that
steps them.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import mujoco
import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.geometry.se3 import make_transform
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.world.builder import WRIST_CAMERA
from beltgrasp.world.depth_model import apply_d435_edges
from beltgrasp.world.device_host import DeviceHost
from beltgrasp.world.rendering import render_rgbd_ids
from beltgrasp.world.sim_frame import SimFrame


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
            # World time may also have passed by a wait (a frame delivered late, an idle consumer):
            # the frame slots already past are gone too, so two frames never share a stamp.
            k = max(k + 1 + skipped, math.ceil((self._w.data.time - t_start) / period - 1e-9))

    def close(self) -> None:
        """Release the renderer."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
