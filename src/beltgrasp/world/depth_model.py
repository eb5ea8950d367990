"""What a D435's depth does at object edges, applied to the twin's rendered depth (``depth_model = "d435"``).

The simple model (z² noise and random holes) has no edges. A stereo camera's trouble is at edges, which is
where segmentation in dense clutter succeeds or fails:

- **Occlusion shadows.** The D435 computes depth in its left imager's view, with the right imager a
  baseline of 50 mm to its right. Background just left of a nearer object is hidden from the right
  imager, so it has no match and reads 0: a band of ``fx · b · (1/z_near - 1/z_far)`` pixels on the
  left of every step toward the camera. (Intel, *Projection, Texture-Mapping and Occlusion with Intel
  RealSense Depth Cameras*, white paper, 2018: the invalid band left of foreground objects.)
- **Flying pixels.** The stereo matcher's correlation window straddles an edge, so pixels next to a
  depth step take depths between the two surfaces (Intel, *Depth Post-Processing for Intel RealSense
  D400 Depth Cameras*, 2018: edge artefacts that the spatial and hole-filling filters address).
- **Quantisation.** The z16 stream counts depth in units of 1 mm by default (``depth_units``).

The band is computed against the right imager's view for every row, so it is exactly where the geometry
puts it; the flying pixels are drawn at random along the steps. The colour-aligned image is used as the
left imager's (the D435's colour camera sits beside it; the difference in the band's width is ignored).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError


@dataclass(frozen=True)
class D435EdgeConfig:
    """The edge model's parameters.

    Attributes:
        baseline_m: distance between the left and right imagers (the D435's is 50 mm).
        flying_pixel_p: chance that a pixel beside a depth step takes a depth between its two sides.
        flying_width_px: how far from the step flying pixels reach, pixels (the matcher's half window).
        step_m: a neighbour this much nearer or farther is a depth step.
        depth_unit_m: the stream's depth unit; depth is rounded to it (0 turns rounding off).
    """

    baseline_m: float = 0.050
    flying_pixel_p: float = 0.5
    flying_width_px: int = 1
    step_m: float = 0.02
    depth_unit_m: float = 0.001

    def __post_init__(self) -> None:
        if not (
            0.0 < self.baseline_m < 0.5 and 0.0 <= self.flying_pixel_p <= 1.0 and self.flying_width_px >= 0
        ):
            raise ConfigError("D435EdgeConfig: baseline_m in (0, 0.5), flying_pixel_p in [0, 1], width >= 0")
        if not (self.step_m > 0.0 and self.depth_unit_m >= 0.0 and math.isfinite(self.depth_unit_m)):
            raise ConfigError("D435EdgeConfig: step_m > 0 and depth_unit_m >= 0 please")


def occlusion_shadow(z: NDArray[np.float32], fx_px: float, baseline_m: float) -> NDArray[np.bool_]:
    """Pixels the right imager cannot see: a nearer surface to their right hides them from it.

    In the right image a pixel at column u lands at ``u - fx·b/z``; it is hidden if some pixel further
    right lands at or left of it (and is nearer, which that implies).
    """
    valid = np.isfinite(z) & (z > 0.0)
    u = np.arange(z.shape[1], dtype=np.float64)[None, :]
    disparity = np.where(valid, fx_px * baseline_m / np.where(valid, z, 1.0), 0.0)
    x_right = np.where(valid, u - disparity, np.inf)
    # The smallest right-image column of any pixel strictly to the right of each pixel.
    from_right = np.minimum.accumulate(x_right[:, ::-1], axis=1)[:, ::-1]
    beyond = np.concatenate([from_right[:, 1:], np.full((z.shape[0], 1), np.inf)], axis=1)
    return valid & (beyond < x_right - 0.5)


def depth_steps(z: NDArray[np.float32], step_m: float) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Where the depth steps between horizontal and between vertical neighbours (pixel and the next)."""
    valid = np.isfinite(z) & (z > 0.0)
    h = np.zeros(z.shape, dtype=bool)
    v = np.zeros(z.shape, dtype=bool)
    h[:, :-1] = valid[:, :-1] & valid[:, 1:] & (np.abs(z[:, 1:] - z[:, :-1]) > step_m)
    v[:-1, :] = valid[:-1, :] & valid[1:, :] & (np.abs(z[1:, :] - z[:-1, :]) > step_m)
    return h, v


def apply_d435_edges(
    z: NDArray[np.float32], fx_px: float, rng: np.random.Generator, config: D435EdgeConfig
) -> NDArray[np.float32]:
    """``z`` (metres, 0 where invalid) with flying pixels, occlusion shadows and quantisation."""
    c = config
    out = np.array(z, dtype=np.float32, copy=True)
    h, v = depth_steps(out, c.step_m)
    if c.flying_pixel_p > 0.0 and c.flying_width_px > 0:
        for axis, steps in ((1, h), (0, v)):
            rows, cols = np.nonzero(steps)
            for offset in range(c.flying_width_px):
                for side in (0, 1):  # the pixel before the step and the one after it
                    if axis == 1:
                        r = rows
                        k = cols - offset if side == 0 else cols + 1 + offset
                        ok = (k >= 0) & (k < out.shape[1])
                        r, k = r[ok], k[ok]
                        near, far = z[r, cols[ok]], z[r, cols[ok] + 1]
                    else:
                        k = cols
                        r = rows - offset if side == 0 else rows + 1 + offset
                        ok = (r >= 0) & (r < out.shape[0])
                        r, k = r[ok], k[ok]
                        near, far = z[rows[ok], k], z[rows[ok] + 1, k]
                    fly = rng.random(len(r)) < c.flying_pixel_p
                    t = rng.random(len(r)).astype(np.float32)
                    out[r[fly], k[fly]] = (t * near + (1.0 - t) * far)[fly]
    shadow = occlusion_shadow(np.asarray(z, dtype=np.float32), fx_px, c.baseline_m)
    out[shadow] = 0.0
    if c.depth_unit_m > 0.0:
        out = (np.round(out / c.depth_unit_m) * c.depth_unit_m).astype(np.float32)
    return out
