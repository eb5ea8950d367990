"""Synthetic top-down RGBD sequences of boxes riding a textured belt, rendered by ray casting.

World: belt surface ``z = 0`` moving along +x; axis-aligned boxes standing on it move with it. The
camera looks straight down from ``camera_xyz_m``; by default its image rows (v) run along +x, so the
clutter enters at the top edge (``entry="bottom"`` turns the camera 180° about its optical axis).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.interfaces import RGBDFrame


@dataclass(frozen=True)
class Box:
    """A box on the belt at time 0: front face at ``front_x_m``, extending back by ``length_m``."""

    front_x_m: float
    length_m: float
    center_y_m: float
    width_m: float
    height_m: float
    rgb: tuple[int, int, int] = (200, 60, 40)


@dataclass(frozen=True)
class BeltScene:
    """A belt moving at ``speed_m_s`` with boxes, seen by a top-down camera."""

    speed_m_s: float
    boxes: tuple[Box, ...]
    intrinsics: PinholeIntrinsics
    camera_xyz_m: tuple[float, float, float] = (0.0, 0.0, 0.35)
    entry: str = "top"
    depth_sigma_at_half_m: float = 0.001
    rgb_sigma: float = 4.0
    hole_fraction: float = 0.005
    texture_m: float = 0.002
    texture: NDArray[np.uint8] = field(
        default_factory=lambda: np.random.default_rng(7).integers(0, 256, (256, 256, 3), dtype=np.uint8)
    )

    @property
    def T_world_camera(self) -> NDArray[np.float64]:
        """Top-down optical frame: y (rows) along +x for entry "top", along -x for "bottom"."""
        if self.entry == "top":
            R = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        else:
            R = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = self.camera_xyz_m
        return T

    def front_x_m(self, t_s: float) -> float:
        """World x of the frontmost box face at time ``t_s``."""
        return max(b.front_x_m for b in self.boxes) + self.speed_m_s * t_s

    def t_entry_s(self, min_height_m: float) -> float:
        """When the front face, at ``min_height_m`` above the belt, reaches the first pixel row's centre ray.

        (The image's edge ray is half a row further out; a pixel sees the face only from its centre ray.)
        """
        zc = self.camera_xyz_m[2]
        K = self.intrinsics
        x_line = self.camera_xyz_m[0] - K.cy_px / K.fy_px * (zc - min_height_m)
        return (x_line - max(b.front_x_m for b in self.boxes)) / self.speed_m_s

    def t_centre_s(self) -> float:
        """When the front face crosses the horizontal centreline (the vertical ray below the camera)."""
        return (self.camera_xyz_m[0] - max(b.front_x_m for b in self.boxes)) / self.speed_m_s

    def render(self, t_s: float, rng: np.random.Generator) -> RGBDFrame:
        """One noisy RGBD frame at time ``t_s``."""
        K = self.intrinsics
        T = self.T_world_camera
        d = _rays_world(K, self.entry)
        o = np.asarray(self.camera_xyz_m, dtype=np.float32)
        dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
        shift = self.speed_m_s * t_s
        depth = (0.0 - o[2]) / dz
        hit = np.full(depth.shape, -1, dtype=np.int8)
        with np.errstate(divide="ignore", invalid="ignore"):
            ix, iy, iz = 1.0 / dx, 1.0 / dy, 1.0 / dz
            for k, b in enumerate(self.boxes):
                ax = (b.front_x_m - b.length_m + shift - o[0]) * ix
                bx = (b.front_x_m + shift - o[0]) * ix
                ay = (b.center_y_m - b.width_m / 2 - o[1]) * iy
                by = (b.center_y_m + b.width_m / 2 - o[1]) * iy
                az = (0.0 - o[2]) * iz
                bz = (b.height_m - o[2]) * iz
                t_near = np.fmax(np.fmax(np.fmin(ax, bx), np.fmin(ay, by)), np.fmin(az, bz))
                t_far = np.fmin(np.fmin(np.fmax(ax, bx), np.fmax(ay, by)), np.fmax(az, bz))
                box_hit = (t_near <= t_far) & (t_far > 0) & (t_near < depth)
                depth = np.where(box_hit, t_near, depth)
                hit[box_hit] = k
        px = o[0] + dx * depth
        py = o[1] + dy * depth
        # Belt texture moves with the belt; box colour is flat with a faint texture of its own.
        tex_i = np.floor((px - shift) / self.texture_m).astype(np.int64) % self.texture.shape[0]
        tex_j = np.floor(py / self.texture_m).astype(np.int64) % self.texture.shape[1]
        rgb = self.texture[tex_i, tex_j].astype(np.float32)
        for k, b in enumerate(self.boxes):
            m = hit == k
            rgb[m] = 0.8 * np.asarray(b.rgb, dtype=np.float32) + 0.2 * rgb[m]
        rgb += self.rgb_sigma * rng.standard_normal(rgb.shape, dtype=np.float32)
        sigma = self.depth_sigma_at_half_m * (depth / 0.5) ** 2
        depth_noisy = depth + rng.standard_normal(depth.shape, dtype=np.float32) * sigma
        depth_noisy[rng.random(depth.shape, dtype=np.float32) < self.hole_fraction] = 0.0
        return RGBDFrame(
            rgb=np.clip(rgb, 0, 255).astype(np.uint8),
            depth_m=depth_noisy.astype(np.float32),
            T_world_camera=T,
            intrinsics=K,
            stamp_s=t_s,
        )

    def stream(
        self, t_start_s: float, t_end_s: float, fps_hz: float, rng: np.random.Generator
    ) -> Iterator[RGBDFrame]:
        """Frames at ``fps_hz`` from ``t_start_s`` to ``t_end_s``."""
        n = math.floor((t_end_s - t_start_s) * fps_hz) + 1
        for i in range(n):
            yield self.render(t_start_s + i / fps_hz, rng)


@functools.lru_cache(maxsize=8)
def _rays_world(K: PinholeIntrinsics, entry: str) -> NDArray[np.float32]:
    """Per-pixel ray directions (h, w, 3) in the world, scaled so their optical-axis component is 1."""
    R = BeltScene(0.0, (), K, entry=entry).T_world_camera[:3, :3]
    uu, vv = np.meshgrid(np.arange(K.width_px, dtype=float), np.arange(K.height_px, dtype=float))
    d_cam = np.stack([(uu - K.cx_px) / K.fx_px, (vv - K.cy_px) / K.fy_px, np.ones_like(uu)], axis=-1)
    return (d_cam @ R.T).astype(np.float32)


def intrinsics(width_px: int, height_px: int) -> PinholeIntrinsics:
    """D435-like intrinsics (69°x42°) at another resolution."""
    return PinholeIntrinsics.from_fov(width_px, height_px, math.radians(69.0), math.radians(42.0))


def scene_for(
    speed_m_s: float,
    rng: np.random.Generator,
    width_px: int = 640,
    height_px: int = 480,
    n_boxes: int = 2,
    top_height_m: float = 0.05,
    entry: str = "top",
) -> BeltScene:
    """A random clutter of ``n_boxes`` boxes whose tallest top is ``top_height_m``, camera 30 cm above it.

    The boxes start with the frontmost face 1-3 cm upstream of the view at the belt (entry "top" means
    upstream is -x of the camera).
    """
    K = intrinsics(width_px, height_px)
    zc = top_height_m + 0.30
    half_view_m = math.tan(K.fov_y_rad / 2.0) * zc
    front0 = -half_view_m - float(rng.uniform(0.01, 0.03))
    boxes = []
    for k in range(n_boxes):
        h = top_height_m if k == 0 else float(rng.uniform(0.02, top_height_m))
        boxes.append(
            Box(
                front_x_m=front0 - (0.0 if k == 0 else float(rng.uniform(0.005, 0.04))),
                length_m=float(rng.uniform(0.04, 0.08)),
                center_y_m=float(rng.uniform(-0.06, 0.06)),
                width_m=float(rng.uniform(0.04, 0.07)),
                height_m=h,
                rgb=tuple(int(c) for c in rng.integers(0, 256, 3)),  # type: ignore[arg-type]
            )
        )
    return BeltScene(
        speed_m_s=speed_m_s, boxes=tuple(boxes), intrinsics=K, camera_xyz_m=(0.0, 0.0, zc), entry=entry
    )
