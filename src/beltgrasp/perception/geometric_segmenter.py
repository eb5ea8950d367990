"""A training-free RGB-D segmenter: what stands above the belt, split where the depth jumps.

On a real frame there are no simulator ids, and no detector weights load on these machines. The clutter
lies on a known plane, so its pixels are the ones whose points rise above the belt's top, inside its
footprint. Those pixels are cut apart where neighbouring depths jump (an object's silhouette against
whatever is behind it), and each connected piece large enough is one instance.

Its limits, on purpose written down: objects that touch at the same depth (two boxes side by side of
one height) stay one instance, since nothing in depth separates them; a textured object is not split
(colour is not used). The category is "unknown", so the pre-screen ranks database models by shape
alone (:func:`~beltgrasp.matching.prescreen_categories.category_distance` is 1 for every model).

The confidence ``S_c`` says how clearly a piece stands apart: the fraction of its boundary that borders
the belt (or nothing), rather than a neighbour across a depth jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.segmentation import Detection

UNKNOWN_CATEGORY = "unknown"


@dataclass(frozen=True)
class GeometricSegmenterConfig:
    """How the geometric segmenter cuts the frame.

    Attributes:
        min_height_m: a point this far above the belt's top is an object's (above depth noise).
        max_height_m: points higher than this above the belt are not the clutter's (a hand, a person).
        belt_margin_m: how far outside the belt's edges objects may overhang.
        depth_jump_m: neighbours whose depths differ by more than this, plus ``depth_jump_fraction``
            of their depth, lie on different surfaces.
        depth_jump_fraction: the depth-proportional part of the jump threshold (depth noise grows with z).
        min_pixels: pieces smaller than this are dropped (noise, slivers).
    """

    min_height_m: float = 0.008
    max_height_m: float = 0.35
    belt_margin_m: float = 0.03
    depth_jump_m: float = 0.004
    depth_jump_fraction: float = 0.004
    min_pixels: int = 120

    def __post_init__(self) -> None:
        for name in ("min_height_m", "max_height_m", "depth_jump_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"GeometricSegmenterConfig.{name} must be positive, got {value}")
        if self.min_height_m >= self.max_height_m:
            raise ConfigError("GeometricSegmenterConfig.min_height_m must be below max_height_m")
        if self.belt_margin_m < 0.0 or self.depth_jump_fraction < 0.0 or self.min_pixels < 1:
            raise ConfigError("GeometricSegmenterConfig: margins and fractions must be >= 0, min_pixels >= 1")


def _world_points(frame: RGBDFrame) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """World points (h, w, 3) of every pixel, and where depth is valid."""
    k = frame.intrinsics
    depth = np.asarray(frame.depth_m, dtype=float)
    valid = np.isfinite(depth) & (depth > 0.0)
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    z = np.where(valid, depth, 0.0)
    cam = np.stack([(u - k.cx_px) / k.fx_px * z, (v - k.cy_px) / k.fy_px * z, z], axis=-1)
    world = transform_points(frame.T_world_camera, cam.reshape(-1, 3)).reshape(cam.shape)
    return world, valid


class GeometricSegmenter:
    """Instances above the belt, split at depth jumps. See the module's docstring for what it cannot do.

    Args:
        belt: the belt (its top surface and footprint), from the cell description.
        config: thresholds.
    """

    def __init__(self, belt: BeltConfig, config: GeometricSegmenterConfig | None = None) -> None:
        self.belt = belt
        self.config = config or GeometricSegmenterConfig()

    def foreground(self, frame: RGBDFrame) -> NDArray[np.bool_]:
        """Pixels whose points stand on the belt, between the height bounds."""
        c = self.config
        world, valid = _world_points(frame)
        height = world[..., 2] - self.belt.top_z_m
        on_belt = self.belt.contains_xy(world.reshape(-1, 3), margin_m=c.belt_margin_m).reshape(valid.shape)
        return valid & on_belt & (height > c.min_height_m) & (height < c.max_height_m)

    def depth_edges(self, depth_m: NDArray[np.float32]) -> NDArray[np.bool_]:
        """Pixels with a neighbour (4-connected) on a different surface, by the depth-jump rule."""
        c = self.config
        d = np.asarray(depth_m, dtype=float)
        edges = np.zeros(d.shape, dtype=bool)
        for axis in (0, 1):
            a = d
            b = np.roll(d, -1, axis=axis)
            jump = np.abs(a - b) > c.depth_jump_m + c.depth_jump_fraction * np.minimum(a, b)
            jump &= (a > 0) & (b > 0)
            if axis == 0:
                jump[-1, :] = False
            else:
                jump[:, -1] = False
            edges |= jump
            edges |= np.roll(jump, 1, axis=axis)  # both sides of the jump
        return edges

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        """One detection per piece of foreground between depth jumps, largest first."""
        c = self.config
        fg = self.foreground(frame)
        edges = self.depth_edges(frame.depth_m)
        count, labels = cv2.connectedComponents((fg & ~edges).astype(np.uint8), connectivity=4)
        detections = []
        for label in range(1, count):
            piece = labels == label
            n = int(piece.sum())
            if n < c.min_pixels:
                continue
            # Give the piece back its edge pixels on the foreground (its own silhouette's rim).
            grown = cv2.dilate(piece.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            mask = piece | (grown & fg & edges & (labels == 0))
            rim = grown & ~piece
            beside_others = rim & (labels > 0) & (labels != label)
            beside_edges = rim & edges & fg & ~mask
            contested = int(beside_others.sum() + beside_edges.sum())
            confidence = 1.0 - contested / max(int(rim.sum()), 1)
            detections.append(
                Detection.from_mask(mask, UNKNOWN_CATEGORY, float(np.clip(confidence, 0.0, 1.0)))
            )
        detections.sort(key=lambda d: -d.n_pixels)
        return detections
