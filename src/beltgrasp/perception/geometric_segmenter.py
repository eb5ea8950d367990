"""A training-free RGB-D segmenter: what stands above the belt, split where the depth jumps.

On a real frame there are no simulator ids, and no detector weights load on these machines. The clutter
lies on a known plane, so its pixels are the ones whose points rise above the belt's top, inside its
footprint. The depth is smoothed inside them, and they are cut apart:

- where neighbouring depths jump (an object's silhouette against whatever is behind it);
- along concave seams: where two surfaces meet in a valley, as two touching objects do, whereas the
  faces of one convex object meet in ridges (the convexity rule of LCCP, Stein et al. 2014).

Each connected piece large enough is one instance, and the cut pixels go back to the pieces they touch.
A piece that stands on a touching piece (inside its footprint, above its top) is joined to it: a
bottle's neck meets its shoulder in a valley, and the seam cut its neck and cap off.

Each piece's category is read from its shape (:func:`~beltgrasp.perception.shape_category.classify_shape`:
upright primitives fitted to its points, and a table of the paper's categories by primitive and
size), or is "unknown" when nothing fits; for "unknown" the pre-screen ranks database models by shape
alone.

Its limits, on purpose written down: objects that touch with no valley between them (two boxes of one
height side by side, seen from above) stay one instance, and such a piece is named from the shape of
the two together (two cans side by side read as a box); colour splits a piece only where its height
map also has two tops (:mod:`.colour_tops`), so a textured object is not cut along its print; the
thresholds were set on a few views in the twin (``benchmarks/segmentation.py`` measures it on all
150); an object lying on top of another is joined to it. Each piece's category comes from a
primitive fit to its points (:mod:`.shape_category`), or is "unknown".

The confidence ``S_c`` says how clearly a piece stands apart: the fraction of its boundary that borders
the belt (or nothing), rather than a neighbour across a depth jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
import shapely
from numpy.typing import NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.footprint_segmentation import FootprintConfig, HeightMap, split_footprint
from beltgrasp.perception.segmentation import Detection
from beltgrasp.perception.shape_category import ShapeCategoryConfig, classify_shape

UNKNOWN_CATEGORY = "unknown"


@dataclass(frozen=True)
class GeometricSegmenterConfig:
    """How the geometric segmenter cuts the frame.

    Attributes:
        method: ``"footprint"`` splits the clutter's footprint on the belt, seen from above
            (:mod:`.footprint_segmentation`); ``"image"`` cuts the image at depth jumps and concave
            seams (the fields from ``depth_jump_m`` to ``neck_fraction``). Over the 150 global views with
            D435 depth, the footprint got the count right in 55% of views against 39%, with a median
            matched IoU of 0.90 against 0.82 (``benchmarks/segmentation.py``).
        footprint: the footprint method's settings.
        min_height_m: a point this far above the belt's top is an object's (above depth noise).
        max_height_m: points higher than this above the belt are not the clutter's (a hand, a person).
        belt_margin_m: how far outside the belt's edges objects may overhang.
        depth_jump_m: neighbours whose depths differ by more than this, plus ``depth_jump_fraction``
            of their depth, lie on different surfaces.
        depth_jump_fraction: the depth-proportional part of the jump threshold (depth noise grows with z).
        min_pixels: pieces smaller than this are dropped (noise, slivers).
        concave_angle_deg: neighbouring surfaces that meet in a valley (a concave seam) sharper than
            this are different objects (two objects touching make a valley; one convex object's faces
            meet in ridges); 0 turns the rule off.
        normal_stride_px: pixel spacing of the points the surface normals and seams are taken from.
        smoothing_px: size of the box filter the depth is smoothed with (inside the foreground)
            before normals are taken (depth noise grows as z²).
        min_solidity: a piece whose area is less than this share of its convex hull's is split at its
            necks (one object is convex in the image; two touching ones seldom are); 0 turns it off.
            Off by default: at 0.88, over the 150 global views, the views with the count right went
            from 37% to 35% (more over-splits of P2 and P3 than fixed merges of P1).
        neck_fraction: the split's seeds are where the piece is thicker than this share of its
            thickest (the distance to its rim), so a neck between two cores parts them.
        on_top_share: (the image method) a piece this share of whose points lie inside a touching
            piece's footprint (its points' x-y convex hull), all above that piece's top, is part of it:
            the neck and cap
            of a bottle, which the concave seam at the neck cuts off; 0 turns the merge off.
            Measured on the 150 global views with D435 depth: the views with the count right went
            from 39% to 47%, the median matched IoU from 0.83 to 0.86.
        on_top_tolerance_m: "above the top": the piece's 10th-percentile height is at least the
            other's 90th-percentile height minus this.
        shape: how each piece's category is read from its shape
            (:func:`~beltgrasp.perception.shape_category.classify_shape`); None labels every piece
            "unknown".
    """

    min_height_m: float = 0.008
    max_height_m: float = 0.35
    belt_margin_m: float = 0.03
    depth_jump_m: float = 0.004
    depth_jump_fraction: float = 0.004
    min_pixels: int = 120
    concave_angle_deg: float = 25.0
    normal_stride_px: int = 4
    smoothing_px: int = 7
    min_solidity: float = 0.0
    neck_fraction: float = 0.5
    method: str = "footprint"
    footprint: FootprintConfig = field(default_factory=FootprintConfig)
    on_top_share: float = 0.8
    on_top_tolerance_m: float = 0.01
    shape: ShapeCategoryConfig | None = field(default_factory=ShapeCategoryConfig)

    def __post_init__(self) -> None:
        for name in ("min_height_m", "max_height_m", "depth_jump_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"GeometricSegmenterConfig.{name} must be positive, got {value}")
        if self.min_height_m >= self.max_height_m:
            raise ConfigError("GeometricSegmenterConfig.min_height_m must be below max_height_m")
        if not 0.0 <= self.concave_angle_deg < 90.0 or self.normal_stride_px < 1 or self.smoothing_px < 1:
            raise ConfigError(
                "GeometricSegmenterConfig: concave_angle_deg in [0, 90); normal_stride_px, smoothing_px >= 1"
            )
        if self.method not in ("footprint", "image"):
            raise ConfigError(
                f"GeometricSegmenterConfig.method must be 'footprint' or 'image', got {self.method!r}"
            )
        if not 0.0 <= self.on_top_share <= 1.0 or self.on_top_tolerance_m < 0.0:
            raise ConfigError("GeometricSegmenterConfig: on_top_share in [0, 1], on_top_tolerance_m >= 0")
        if self.belt_margin_m < 0.0 or self.depth_jump_fraction < 0.0 or self.min_pixels < 1:
            raise ConfigError("GeometricSegmenterConfig: margins and fractions must be >= 0, min_pixels >= 1")


def _world_points(frame: RGBDFrame) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """World points (h, w, 3) of every pixel, and where depth is valid.

    The rotation is applied coordinate by coordinate: a (n, 3) @ (3, 3) product goes through BLAS,
    whose threads took 0.09 s of CPU (0.25 s wall) per 640 x 480 frame on the shared 2-core machine,
    against 0.004 s this way.
    """
    k = frame.intrinsics
    depth = np.asarray(frame.depth_m, dtype=float)
    valid = np.isfinite(depth) & (depth > 0.0)
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    z = np.where(valid, depth, 0.0)
    x = (u - k.cx_px) / k.fx_px * z
    y = (v - k.cy_px) / k.fy_px * z
    T = np.asarray(frame.T_world_camera, dtype=float)
    world = np.stack([T[i, 0] * x + T[i, 1] * y + T[i, 2] * z + T[i, 3] for i in range(3)], axis=-1)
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
        return self._foreground(*_world_points(frame))

    def _foreground(self, world: NDArray[np.float64], valid: NDArray[np.bool_]) -> NDArray[np.bool_]:
        c = self.config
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

    def smoothed_depth(self, frame: RGBDFrame, fg: NDArray[np.bool_]) -> NDArray[np.float32]:
        """Depth box-filtered inside the foreground only (the belt behind does not bleed in); 0 outside."""
        k = (self.config.smoothing_px, self.config.smoothing_px)
        depth = np.where(fg, np.asarray(frame.depth_m, dtype=np.float32), 0.0).astype(np.float32)
        weight = cv2.blur(fg.astype(np.float32), k)
        smooth = np.where(fg & (weight > 0.2), cv2.blur(depth, k) / np.maximum(weight, 1e-6), 0.0)
        return smooth.astype(np.float32)

    def concave_seams(self, frame: RGBDFrame, fg: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Foreground pixels on a valley between two surfaces sharper than ``concave_angle_deg``."""
        c = self.config
        seams = np.zeros(fg.shape, dtype=bool)
        if c.concave_angle_deg <= 0.0:
            return seams
        smooth_frame = RGBDFrame(
            frame.rgb, self.smoothed_depth(frame, fg), frame.T_world_camera, frame.intrinsics, frame.stamp_s
        )
        world, valid = _world_points(smooth_frame)
        valid &= fg
        s = c.normal_stride_px
        du = np.zeros_like(world)
        dv = np.zeros_like(world)
        du[:, :-s] = world[:, s:] - world[:, :-s]
        dv[:-s, :] = world[s:, :] - world[:-s, :]
        normals = np.cross(du, dv)
        norm = np.linalg.norm(normals, axis=-1)
        ok = valid & (norm > 0)
        ok[:, -s:] = False
        ok[-s:, :] = False
        ok[:, :-s] &= valid[:, s:]
        ok[:-s, :] &= valid[s:, :]
        normals = normals / np.maximum(norm, 1e-12)[..., None]
        to_camera = np.asarray(frame.T_world_camera)[:3, 3] - world
        normals = np.where(np.sum(normals * to_camera, axis=-1, keepdims=True) < 0, -normals, normals)
        cos_limit = math.cos(math.radians(c.concave_angle_deg))
        for axis in (0, 1):
            # Compare each pixel's normal with the one 2s away (across a seam between them).
            shift = 2 * s
            a = slice(None, -shift)
            b = slice(shift, None)
            if axis == 0:
                na, nb, pa, pb, oa, ob = (
                    normals[a, :],
                    normals[b, :],
                    world[a, :],
                    world[b, :],
                    ok[a, :],
                    ok[b, :],
                )
            else:
                na, nb, pa, pb, oa, ob = (
                    normals[:, a],
                    normals[:, b],
                    world[:, a],
                    world[:, b],
                    ok[:, a],
                    ok[:, b],
                )
            cos = np.sum(na * nb, axis=-1)
            # Convexity (as in LCCP): the seam between a and b is concave when (n_a - n_b)·(p_a - p_b) < 0.
            concave = np.sum((na - nb) * (pa - pb), axis=-1) < 0.0
            seam = oa & ob & concave & (cos < cos_limit)
            half = shift // 2
            if axis == 0:
                seams[half : half + seam.shape[0], :] |= seam
            else:
                seams[:, half : half + seam.shape[1]] |= seam
        return cv2.dilate(seams.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & fg

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        """One detection per object found (by ``config.method``), largest first."""
        c = self.config
        world, valid = _world_points(frame)
        if c.method == "footprint":
            labels = self.footprint_labels(world, self._foreground(world, valid), frame.rgb)
        else:
            labels = self.image_labels(frame)
        kernel = np.ones((3, 3), np.uint8)
        detections = []
        for label in np.unique(labels[labels > 0]):
            mask = labels == label
            # S_c: the share of the piece's rim on the belt (or beyond the view), not against another piece.
            rim = cv2.dilate(mask.astype(np.uint8), kernel).astype(bool) & ~mask
            against_others = rim & (labels > 0)
            confidence = 1.0 - int(against_others.sum()) / max(int(rim.sum()), 1)
            if mask.sum() >= c.min_pixels:
                category = self.category_of(mask, world, valid)
                detections.append(Detection.from_mask(mask, category, float(np.clip(confidence, 0.0, 1.0))))
        detections.sort(key=lambda d: -d.n_pixels)
        return detections

    def footprint_labels(
        self, world: NDArray[np.float64], fg: NDArray[np.bool_], rgb: NDArray[np.uint8] | None = None
    ) -> NDArray[np.int32]:
        """Pixel labels from the clutter's footprint on the belt (:mod:`.footprint_segmentation`), given
        each pixel's world point, the foreground, and the image's colours if known (two tops of two
        colours in one piece are split)."""
        labels = np.zeros(fg.shape, np.int32)
        if not fg.any():
            return labels
        colours = None if rgb is None else rgb[fg]
        height_map = HeightMap(world[fg], self.belt.top_z_m, self.config.footprint, colours)
        labels[fg] = height_map.labels_of_points(split_footprint(height_map))
        return labels

    def image_labels(self, frame: RGBDFrame) -> NDArray[np.int32]:
        """Pixel labels from cuts in the image: depth jumps and concave seams, necks if asked."""
        c = self.config
        world, valid = _world_points(frame)
        fg = self._foreground(world, valid)
        smooth = self.smoothed_depth(frame, fg)
        cuts = self.depth_edges(smooth) | self.concave_seams(frame, fg)
        count, found = cv2.connectedComponents((fg & ~cuts).astype(np.uint8), connectivity=4)
        labels = np.asarray(found, dtype=np.int32)
        sizes = np.bincount(labels.ravel(), minlength=count)
        small = sizes < c.min_pixels
        small[0] = True
        labels[small[labels]] = 0
        # The cut pixels (and slivers) go to the piece they touch: pieces grow into the foreground
        # a pixel ring at a time, so every foreground pixel next to a piece ends in one.
        kernel = np.ones((3, 3), np.uint8)
        for _ in range(2 * max(c.smoothing_px, c.normal_stride_px)):
            free = fg & (labels == 0)
            if not free.any():
                break
            grown = cv2.dilate(labels.astype(np.float32), kernel).astype(labels.dtype)
            labels = np.where(free, grown, labels)
        labels = self.split_at_necks(labels, frame.rgb)
        return self.merge_pieces_on_top(labels, world)

    def category_of(
        self, mask: NDArray[np.bool_], world: NDArray[np.float64], valid: NDArray[np.bool_]
    ) -> str:
        """The piece's category from its shape, or "unknown" (the mask is eroded by a pixel first: the
        pixels on a silhouette mix the depths of both sides)."""
        if self.config.shape is None:
            return UNKNOWN_CATEGORY
        inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & valid
        return classify_shape(world[inner], self.belt.top_z_m, self.config.shape).category

    def merge_pieces_on_top(self, labels: NDArray[np.int32], world: NDArray[np.float64]) -> NDArray[np.int32]:
        """Pieces that stand on a touching piece (inside its footprint, above its top) joined to it.

        Args:
            labels: piece per pixel (h, w), 0 for none.
            world: each pixel's world point (h, w, 3).
        """
        c = self.config
        if c.on_top_share <= 0.0:
            return labels
        out = labels.copy()
        kernel = np.ones((3, 3), np.uint8)
        merged = True
        while merged:
            merged = False
            ids = [int(v) for v in np.unique(out[out > 0])]
            points = {k: world[out == k] for k in ids}
            order = sorted(ids, key=lambda k: len(points[k]))
            for small in order:
                mask = (out == small).astype(np.uint8)
                rim = cv2.dilate(mask, kernel, iterations=2).astype(bool) & (out > 0) & (out != small)
                low = float(np.percentile(points[small][:, 2], 10))
                for big in (int(v) for v in np.unique(out[rim])):
                    if len(points[big]) <= len(points[small]):
                        continue
                    if low < float(np.percentile(points[big][:, 2], 90)) - c.on_top_tolerance_m:
                        continue
                    hull = shapely.MultiPoint(points[big][:, :2]).convex_hull
                    inside = shapely.contains_xy(hull, points[small][:, 0], points[small][:, 1])
                    if float(np.mean(inside)) >= c.on_top_share:
                        out[out == small] = big
                        merged = True
                        break
                if merged:
                    break
        return out

    def split_at_necks(self, labels: NDArray[np.int32], rgb: NDArray[np.uint8]) -> NDArray[np.int32]:
        """Pieces that are far from convex, split by a watershed from their thick cores (OpenCV's
        ``watershed`` on the colour image, so the cut follows what edges there are)."""
        c = self.config
        out = labels.copy()
        next_label = int(labels.max()) + 1
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        for label in np.unique(labels[labels > 0]):
            mask = (labels == label).astype(np.uint8)
            contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
            hull_area = sum(cv2.contourArea(cv2.convexHull(ct)) for ct in contours)
            if hull_area <= 0 or mask.sum() / hull_area >= c.min_solidity:
                continue
            dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
            count, cores = cv2.connectedComponents((dist > c.neck_fraction * dist.max()).astype(np.uint8))
            if count < 3:  # fewer than two cores: nothing to split
                continue
            markers = np.asarray(cores, dtype=np.int32)
            markers[mask == 0] = count  # everything else is one more basin, kept apart
            markers = np.asarray(cv2.watershed(bgr, markers), dtype=np.int32)
            parts = [(markers == k) & (mask > 0) for k in range(1, count)]
            if min(int(p.sum()) for p in parts) < c.min_pixels:
                continue
            for k, part in enumerate(parts):
                out[part] = label if k == 0 else next_label
                next_label += 0 if k == 0 else 1
            # Watershed lines (-1) inside the piece go to the part beside them.
            line = (markers == -1) & (mask > 0)
            if line.any():
                grown = cv2.dilate(np.where(line, 0, out).astype(np.float32), np.ones((3, 3), np.uint8))
                out[line] = grown.astype(np.int32)[line]
        return out
