"""Frame-difference tracking of the clutter in the top-down local observation view.

The paper tracks the clutter by frame differencing. Differencing colour frames does not work on a
conveyor: the belt's own texture moves with the objects and lights up everywhere, and after compensating
the belt's image motion the objects' parallax is only ~15% of it. So we difference **depth** against a
background model of the belt: a flat belt's depth image does not change while its surface slides, and an
object stands above it. Per frame:

1. Pixels with valid depth (not 0 / non-finite) whose depth is at least ``min_height_m`` in front of the
   belt background (for a top-down camera, the depth difference is the height above the belt).
2. Morphological opening (``open_kernel_px``) removes speckle; the image border is replicated first so a
   strip of clutter just entering at the edge is not eroded away.
3. Connected components smaller than ``min_blob_area_px`` are dropped; the rest, together, is the clutter.
4. The leading edge is the frontmost image row (along the motion) holding at least ``min_lead_row_px``
   clutter pixels. Its depth is the median depth of that row's clutter pixels (holes cannot enter: the
   mask only holds valid depths); its sub-pixel position is the back-projection of that row (see
   :func:`_leading_point`).

Colour is not used for segmentation, so colour noise and belt texture cannot cause detections.

The belt background is, in order of preference: an explicit depth image, the plane ``z = belt_z_world_m``
intersected with every pixel ray (needs the camera pose), or a plane fitted to the first frame with
usable depth (robust to objects covering a minority of that frame; objects already in view that cover
most of it would be taken for the belt).

Geometry: the camera looks top-down with image rows (v) along the motion. The clutter enters at the top
edge (``v = 0``) when the motion points along the optical +y axis, else at the bottom edge; "auto" infers
this from the camera pose and the motion direction.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.interfaces import RGBDFrame

logger = logging.getLogger(__name__)

EntryEdge = Literal["top", "bottom"]
TrackStatus = Literal["ok", "no_clutter", "zero_depth"]


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of the depth-difference clutter tracker.

    Attributes:
        min_height_m: a pixel is clutter if it is at least this much in front of the belt background, m.
        max_height_m: pixels more than this in front of the belt are rejected as sensor junk, m.
        open_kernel_px: side of the square morphological opening kernel, pixels (1 disables it).
        min_blob_area_px: connected components smaller than this are dropped, pixels.
        min_lead_row_px: the leading row must hold at least this many clutter pixels.
        flat_depth_tol_m: the leading row is taken for a horizontal top when its median depth matches
            the next inner row's within this, m (see :func:`_leading_point`).
        min_valid_depth_fraction: a frame with fewer valid depth pixels is reported as "zero_depth".
        entry_edge: image edge the clutter enters at: "auto" (from the pose), "top" or "bottom".
        motion_axis_world: direction (3,) of the belt motion in the world frame (unit-normalised).
        plane_fit_stride_px: pixel subsampling when fitting the belt plane.
    """

    min_height_m: float = 0.01
    max_height_m: float = 1.0
    open_kernel_px: int = 3
    min_blob_area_px: int = 40
    min_lead_row_px: int = 3
    flat_depth_tol_m: float = 0.0005
    min_valid_depth_fraction: float = 0.01
    entry_edge: Literal["auto", "top", "bottom"] = "auto"
    motion_axis_world: tuple[float, float, float] = (1.0, 0.0, 0.0)
    plane_fit_stride_px: int = 4

    def __post_init__(self) -> None:
        if not 0.0 < self.min_height_m < self.max_height_m:
            raise ConfigError(
                f"min_height_m ({self.min_height_m}) must be > 0 and < max_height_m ({self.max_height_m})"
            )
        if self.open_kernel_px < 1 or self.min_blob_area_px < 1 or self.min_lead_row_px < 1:
            raise ConfigError("open_kernel_px, min_blob_area_px and min_lead_row_px must be >= 1")
        if self.flat_depth_tol_m <= 0.0 or self.plane_fit_stride_px < 1:
            raise ConfigError("flat_depth_tol_m must be > 0 and plane_fit_stride_px >= 1")
        if np.linalg.norm(self.motion_axis_world) < 1e-9:
            raise ConfigError("motion_axis_world must be a non-zero vector")


@dataclass(frozen=True)
class TrackObservation:
    """What the tracker saw in one frame.

    Attributes:
        stamp_s: capture time of the frame, s.
        status: "ok" (clutter found), "no_clutter" or "zero_depth" (too few valid depth pixels).
        bbox_px: clutter bounding box (u0, v0, u1, v1), inclusive pixel indices, or None.
        lead_row_px: image row of the leading edge (frontmost clutter row along the motion), or None.
        lead_u_px: column of the leading point (median over the leading row), or None.
        lead_v_px: sub-pixel row of the leading point: back-projecting (lead_u_px, lead_v_px) at
            lead_depth_m gives the leading edge's position, or None.
        lead_depth_m: depth of the first emerging point (median of the leading row's valid depths), m,
            or None.
        progress_px: pixel rows of clutter past the entry edge (``Δh`` w.r.t. the entry edge), or None.
        entry_edge: "top" or "bottom".
        height_px: image height, pixels.
        clutter_area_px: number of clutter pixels.
        valid_depth_fraction: share of the frame's pixels with valid depth.
        T_world_camera: camera pose (4, 4) at capture (optical frame).
    """

    stamp_s: float
    status: TrackStatus
    bbox_px: tuple[int, int, int, int] | None
    lead_row_px: int | None
    lead_u_px: float | None
    lead_v_px: float | None
    lead_depth_m: float | None
    progress_px: float | None
    entry_edge: EntryEdge
    height_px: int
    clutter_area_px: int
    valid_depth_fraction: float
    T_world_camera: NDArray[np.float64]

    @property
    def in_view(self) -> bool:
        """Whether clutter was found in this frame."""
        return self.status == "ok"

    @property
    def past_centre_px(self) -> float | None:
        """Pixel rows of clutter past the horizontal centreline (``Δh`` w.r.t. HC; negative before it)."""
        if self.progress_px is None:
            return None
        return self.progress_px - self.height_px / 2.0


def entry_edge_from_pose(
    T_world_camera: ArrayLike, motion_axis_world: ArrayLike = (1.0, 0.0, 0.0)
) -> EntryEdge:
    """Image edge at which clutter moving along ``motion_axis_world`` enters a top-down view.

    Args:
        T_world_camera: camera pose (4, 4), optical frame (x right, y down, z forward).
        motion_axis_world: motion direction (3,) in the world frame.

    Returns:
        "top" if the motion runs along the optical +y axis (down the image), "bottom" if along -y.

    Raises:
        InputDataError: if the motion is not mostly along the image rows (|cos| < 0.9), since the key
            times and eq. 2 then have no meaning.
    """
    T = np.asarray(T_world_camera, dtype=float)
    axis = np.asarray(motion_axis_world, dtype=float)
    axis = axis / np.linalg.norm(axis)
    motion_camera = T[:3, :3].T @ axis
    if abs(motion_camera[1]) < 0.9:
        raise InputDataError(
            f"the belt motion in the camera frame is {np.round(motion_camera, 3).tolist()}, not along the "
            "image rows (optical y); rotate the local observation pose so the image's v axis follows the belt"
        )
    return "top" if motion_camera[1] > 0.0 else "bottom"


def belt_plane_depth(
    intrinsics: PinholeIntrinsics, T_world_camera: ArrayLike, belt_z_world_m: float
) -> NDArray[np.float32]:
    """Expected depth image (h, w) of the belt plane ``z = belt_z_world_m``; 0 where a ray misses it."""
    T = np.asarray(T_world_camera, dtype=float)
    u = np.arange(intrinsics.width_px, dtype=float)
    v = np.arange(intrinsics.height_px, dtype=float)
    uu, vv = np.meshgrid(u, v)
    rays_camera = np.stack(
        [
            (uu - intrinsics.cx_px) / intrinsics.fx_px,
            (vv - intrinsics.cy_px) / intrinsics.fy_px,
            np.ones_like(uu),
        ],
        axis=-1,
    )
    ray_z_world = rays_camera @ T[2, :3]
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = (belt_z_world_m - T[2, 3]) / ray_z_world
    depth[~np.isfinite(depth) | (depth <= 0.0)] = 0.0
    return depth.astype(np.float32)


def fit_belt_plane_depth(
    depth_m: ArrayLike, intrinsics: PinholeIntrinsics, stride_px: int = 4, min_height_m: float = 0.01
) -> NDArray[np.float32]:
    """Belt background (h, w) from a plane fitted to one depth image, robust to objects on the belt.

    A plane seen by a pinhole camera has ``1/z`` affine in the normalised image coordinates, so the fit
    is linear. Points more than ``min_height_m`` in front of the current fit are dropped and the fit is
    repeated: the belt is the farthest large surface in view.

    Raises:
        InputDataError: if the image has too few valid depths for a fit.
    """
    depth = np.asarray(depth_m, dtype=float)
    h, w = depth.shape
    vv, uu = np.mgrid[0:h:stride_px, 0:w:stride_px]
    z = depth[vv, uu]
    ok = np.isfinite(z) & (z > 0.0)
    if ok.sum() < 10:
        raise InputDataError("cannot fit the belt plane: the first frame has (almost) no valid depth")
    xn = (uu - intrinsics.cx_px) / intrinsics.fx_px
    yn = (vv - intrinsics.cy_px) / intrinsics.fy_px
    A_all = np.column_stack([xn.ravel(), yn.ravel(), np.ones(xn.size)])
    z_all = z.ravel()
    keep = ok.ravel()
    coef = np.zeros(3)
    for _ in range(4):
        coef, *_ = np.linalg.lstsq(A_all[keep], 1.0 / z_all[keep], rcond=None)
        z_fit = 1.0 / np.maximum(A_all @ coef, 1e-9)
        new_keep = ok.ravel() & (z_all > z_fit - min_height_m)
        if new_keep.sum() < 10 or np.array_equal(new_keep, keep):
            break
        keep = new_keep
    U, V = np.meshgrid(np.arange(w, dtype=float), np.arange(h, dtype=float))
    inv = (
        coef[0] * (U - intrinsics.cx_px) / intrinsics.fx_px
        + coef[1] * (V - intrinsics.cy_px) / intrinsics.fy_px
    )
    inv += coef[2]
    with np.errstate(divide="ignore"):
        out = np.where(inv > 1e-9, 1.0 / inv, 0.0)
    return out.astype(np.float32)


def segment_clutter(
    depth_m: ArrayLike, background_depth_m: ArrayLike, config: TrackerConfig
) -> NDArray[np.bool_]:
    """Clutter mask (h, w): depth difference against the belt background, opened, small blobs dropped."""
    depth = np.asarray(depth_m, dtype=np.float32)
    background = np.asarray(background_depth_m, dtype=np.float32)
    if depth.shape != background.shape:
        raise InputDataError(
            f"depth image {depth.shape} does not match the belt background {background.shape}"
        )
    valid = np.isfinite(depth) & (depth > 0.0) & (background > 0.0)
    height = np.where(valid, background - depth, 0.0)
    mask = (valid & (height >= config.min_height_m) & (height <= config.max_height_m)).astype(np.uint8)
    k = config.open_kernel_px
    if k > 1:
        # Replicated border: a strip just entering at the image edge survives the erosion.
        padded = cv2.copyMakeBorder(mask, k, k, k, k, cv2.BORDER_REPLICATE)
        kernel = np.ones((k, k), np.uint8)
        opened = cv2.morphologyEx(padded, cv2.MORPH_OPEN, kernel)
        mask = np.ascontiguousarray(opened[k:-k, k:-k], dtype=np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    big = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= config.min_blob_area_px) + 1
    if big.size == 0:
        return np.zeros(mask.shape, dtype=bool)
    if big.size == n - 1:
        return mask.astype(bool)
    return np.isin(labels, big)


def _leading_point(
    mask: NDArray[np.bool_],
    depth: NDArray[np.float32],
    lead_row: int,
    edge: EntryEdge,
    intrinsics: PinholeIntrinsics,
    flat_depth_tol_m: float,
) -> tuple[float, float, float]:
    """Leading point (u, v, depth) of the clutter, sub-pixel along the motion.

    The leading row's clutter pixels are back-projected and their camera ``y`` (along the rows) taken
    as a median. A front face seen obliquely back-projects to one ``y`` in every row (no quantisation
    error), and its depth changes from row to row (by at least ``depth / (fy tan(α/2))``). A horizontal
    top keeps its depth, and its true edge lies on average half a row outwards of the leading row's
    pixel centres, so when the leading row's depth matches the next inner row's within
    ``flat_depth_tol_m``, ``y`` is moved out by half a row (``0.5 depth / fy``).
    """
    K = intrinsics
    inner = lead_row - 1 if edge == "top" else lead_row + 1
    lead_u_idx = np.flatnonzero(mask[lead_row])
    z = depth[lead_row, lead_u_idx].astype(float)
    lead_depth = float(np.median(z))
    y_lead = float(np.median((lead_row - K.cy_px) / K.fy_px * z))
    x_lead = float(np.median((lead_u_idx - K.cx_px) / K.fx_px * z))
    if 0 <= inner < mask.shape[0]:
        inner_u_idx = np.flatnonzero(mask[inner])
        if inner_u_idx.size:
            inner_depth = float(np.median(depth[inner, inner_u_idx]))
            if abs(inner_depth - lead_depth) < flat_depth_tol_m:
                y_lead += (0.5 if edge == "top" else -0.5) * lead_depth / K.fy_px
    lead_u = float(K.cx_px + K.fx_px * x_lead / lead_depth)
    lead_v = float(K.cy_px + K.fy_px * y_lead / lead_depth)
    return lead_u, lead_v, lead_depth


class ClutterTracker:
    """Tracks the clutter frame by frame in the top-down local observation view.

    Feed frames in time order with :meth:`update`; each returns a :class:`TrackObservation`. The belt
    background is set from ``background_depth_m`` if given, else from ``belt_z_world_m`` and the
    first frame's pose, else by a plane fit to the first frame with usable depth.

    Args:
        config: tracker settings.
        background_depth_m: optional belt background depth image (h, w), m (0 = unknown).
        belt_z_world_m: world height of the belt surface (the cell's), m; with the first frame's pose
            it gives the background. None fits a plane to the first frame instead.
    """

    def __init__(
        self,
        config: TrackerConfig | None = None,
        background_depth_m: ArrayLike | None = None,
        belt_z_world_m: float | None = None,
    ) -> None:
        self.config = config if config is not None else TrackerConfig()
        self.belt_z_world_m = belt_z_world_m
        self._background: NDArray[np.float32] | None = (
            None if background_depth_m is None else np.asarray(background_depth_m, dtype=np.float32)
        )
        self._entry_edge: EntryEdge | None = (
            None if self.config.entry_edge == "auto" else self.config.entry_edge
        )

    @property
    def background_depth_m(self) -> NDArray[np.float32] | None:
        """The belt background depth image (h, w) in use, m, once known."""
        return self._background

    @property
    def entry_edge(self) -> EntryEdge | None:
        """The entry edge in use, once known."""
        return self._entry_edge

    def _ensure_background(self, frame: RGBDFrame, valid_fraction: float) -> bool:
        if self._background is not None:
            return True
        cfg = self.config
        if self.belt_z_world_m is not None:
            self._background = belt_plane_depth(frame.intrinsics, frame.T_world_camera, self.belt_z_world_m)
            return True
        if valid_fraction < cfg.min_valid_depth_fraction:
            return False
        self._background = fit_belt_plane_depth(
            frame.depth_m, frame.intrinsics, cfg.plane_fit_stride_px, cfg.min_height_m
        )
        return True

    def update(self, frame: RGBDFrame) -> TrackObservation:
        """Track the clutter in the next frame.

        Args:
            frame: the next RGBD frame (its RGB is not used, see the module docstring).

        Returns:
            The observation; status "zero_depth" when the frame has too little valid depth to judge.
        """
        cfg = self.config
        depth = np.asarray(frame.depth_m, dtype=np.float32)
        h = frame.intrinsics.height_px
        if depth.shape != (h, frame.intrinsics.width_px):
            raise InputDataError(
                f"depth image is {depth.shape}, the intrinsics say {(h, frame.intrinsics.width_px)}"
            )
        if self._entry_edge is None:
            self._entry_edge = entry_edge_from_pose(frame.T_world_camera, cfg.motion_axis_world)
        edge = self._entry_edge
        valid = np.isfinite(depth) & (depth > 0.0)
        valid_fraction = float(valid.mean())
        T = np.asarray(frame.T_world_camera, dtype=float)

        def empty(status: TrackStatus) -> TrackObservation:
            return TrackObservation(
                frame.stamp_s, status, None, None, None, None, None, None, edge, h, 0, valid_fraction, T
            )

        if valid_fraction < cfg.min_valid_depth_fraction or not self._ensure_background(
            frame, valid_fraction
        ):
            logger.warning(
                "frame at %.4f s has %.1f%% valid depth: skipped", frame.stamp_s, 100 * valid_fraction
            )
            return empty("zero_depth")
        assert self._background is not None
        mask = segment_clutter(depth, self._background, cfg)
        row_counts = mask.sum(axis=1)
        rows = np.flatnonzero(row_counts >= cfg.min_lead_row_px)
        if rows.size == 0:
            return empty("no_clutter")
        if edge == "top":
            lead_row = int(rows.max())
            progress = float(lead_row + 1)
        else:
            lead_row = int(rows.min())
            progress = float(h - lead_row)
        lead_u, lead_v, lead_depth = _leading_point(
            mask, depth, lead_row, edge, frame.intrinsics, cfg.flat_depth_tol_m
        )
        vs, us = np.nonzero(mask)
        bbox = (int(us.min()), int(vs.min()), int(us.max()), int(vs.max()))
        return TrackObservation(
            stamp_s=frame.stamp_s,
            status="ok",
            bbox_px=bbox,
            lead_row_px=lead_row,
            lead_u_px=lead_u,
            lead_v_px=lead_v,
            lead_depth_m=lead_depth,
            progress_px=progress,
            entry_edge=edge,
            height_px=h,
            clutter_area_px=int(vs.size),
            valid_depth_fraction=valid_fraction,
            T_world_camera=T,
        )
