"""The pinhole camera model, in the optical convention (x right, y down, z along the view).

Pixel ``(u, v)`` has its centre at integer coordinates; ``u`` runs along the image width (columns),
``v`` along its height (rows).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.geometry.se3 import transform_points


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Intrinsics of an undistorted pinhole camera.

    Attributes:
        width_px: image width in pixels.
        height_px: image height in pixels.
        fx_px: focal length along u, pixels.
        fy_px: focal length along v, pixels.
        cx_px: principal point u, pixels.
        cy_px: principal point v, pixels.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float

    @staticmethod
    def from_fov(width_px: int, height_px: int, fov_x_rad: float, fov_y_rad: float) -> PinholeIntrinsics:
        """Centred intrinsics with the given full fields of view (non-square pixels if they disagree)."""
        return PinholeIntrinsics(
            width_px=width_px,
            height_px=height_px,
            fx_px=(width_px / 2.0) / math.tan(fov_x_rad / 2.0),
            fy_px=(height_px / 2.0) / math.tan(fov_y_rad / 2.0),
            cx_px=(width_px - 1) / 2.0,
            cy_px=(height_px - 1) / 2.0,
        )

    @property
    def fov_x_rad(self) -> float:
        """Full horizontal field of view in radians."""
        return 2.0 * math.atan((self.width_px / 2.0) / self.fx_px)

    @property
    def fov_y_rad(self) -> float:
        """Full vertical field of view in radians."""
        return 2.0 * math.atan((self.height_px / 2.0) / self.fy_px)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def project(self, points_camera: ArrayLike) -> NDArray[np.float64]:
        """Pixel coordinates (n, 2) as (u, v) of points (n, 3) in the camera frame (z > 0)."""
        p = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        z = p[:, 2]
        return np.column_stack([self.fx_px * p[:, 0] / z + self.cx_px, self.fy_px * p[:, 1] / z + self.cy_px])

    def backproject(self, depth_m: ArrayLike, mask: ArrayLike | None = None) -> NDArray[np.float64]:
        """Camera-frame points (n, 3) of the valid pixels of a depth image (h, w) in metres.

        Pixels with zero, negative or non-finite depth (holes) are skipped, as are pixels outside
        ``mask`` (h, w) when given.
        """
        depth = np.asarray(depth_m, dtype=float)
        if depth.shape != (self.height_px, self.width_px):
            raise ValueError(f"depth image is {depth.shape}, expected {(self.height_px, self.width_px)}")
        valid = np.isfinite(depth) & (depth > 0.0)
        if mask is not None:
            mask_arr = np.asarray(mask, dtype=bool)
            if mask_arr.shape != depth.shape:
                raise ValueError(f"mask is {mask_arr.shape}, expected {depth.shape} like the depth image")
            valid &= mask_arr
        v, u = np.nonzero(valid)
        z = depth[v, u]
        x = (u - self.cx_px) / self.fx_px * z
        y = (v - self.cy_px) / self.fy_px * z
        return np.column_stack([x, y, z])


def depth_to_world_points(
    depth_m: ArrayLike,
    intrinsics: PinholeIntrinsics,
    T_world_camera: ArrayLike,
    mask: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """World-frame points (n, 3) of the valid (masked) pixels of a metric depth image."""
    return transform_points(T_world_camera, intrinsics.backproject(depth_m, mask))


D435_COLOR_640x480 = PinholeIntrinsics.from_fov(640, 480, math.radians(69.0), math.radians(42.0))
"""RealSense D435 colour stream at 640x480 with the sensor's 69°x42° field of view."""
