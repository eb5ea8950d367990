"""The target cut out of a wrist-camera depth frame taken at (or on the way down from) a pregrasp.

While the hand waits above its target, the wrist camera sees the target from 10-25 cm, its neighbours
and the gripper's own fingers. :func:`cut_out_target` turns one depth frame into the target's points
(for re-registration, :mod:`beltgrasp.matching.reregistration`) and everything else above the belt
(for collision checks of a corrected grasp). No segmenter runs; the target's predicted pose says where
to look. Steps, all on the pixel grid (no cloud is built for pixels that cannot matter):

1. Pixels inside the projection of the *gate* (the predicted box grown by ``margin_m``) are
   back-projected at a stride; points at or below the belt (plus ``min_height_m``) and inside the
   gripper's collision boxes at its opening (grown by ``gripper_inflation_m``) are dropped.
2. The gate pixels are split into smooth surface pieces. A pixel is on no piece where the depth
   jumps to a neighbour (more than a surface at ``max_incidence_tan`` to the ray would step) or on a
   concave crease (normals turning toward each other, measured on the depth averaged over
   ``smooth_px``). Objects are convex enough that where two touch the seam is a jump or a crease,
   while an object's own edges are convex; the rest is labelled by connectivity.
3. The target is the piece with the most points inside the predicted box grown by ``core_m``, not
   the largest piece in the gate (often a neighbour's). Its points are voxel-averaged with their
   grid normals (toward the camera) and capped at ``max_points``. Other points are everything above
   the belt outside the gate, plus the gate's other pieces.

Why not just the gate. Measured on twin frames from the pregrasp (a sugar box with a soup can
touching it, two touching soup cans, a meat can with a soup can; ten predictions each, off by up to
2 cm and 0.2 rad): of the pixels in the gate 53-88% were the target's (the worst, two cans side by
side); a 2.5 cm band around the predicted surface was no better (56-88%). The cut-out was 100% the
target's in every case, and stayed so with 1 mm of extra depth noise (the twin's own is 0.05-0.3 mm
at these distances; at 2 mm the jump test fails). 4-7 ms of CPU at 640x480 on the loaded machine.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import invert, make_transform
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.robot.gripper import Box, GripperSpec

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PregraspViewConfig:
    """How the target is cut out of a pregrasp frame.

    Attributes:
        margin_m: growth of the predicted box on every side (the gate): the prediction's error it
            tolerates (2 cm and 0.2 rad were cut out whole at 2.5 cm).
        min_height_m: points less than this above the belt top are the belt (its side rails stand
            5 mm above it in the twin).
        gripper_inflation_m: growth of the gripper's collision boxes before their points are dropped
            (the calibration's and the boxes' own error).
        voxel_m: voxel size the target's points are averaged to.
        max_points: most target points returned (a seeded subsample beyond it).
        min_points: fewer target points than this and the view is not usable.
        stride_px: pixel stride inside the gate's window (3: 1.3 mm at 20 cm, a third of the voxel;
            2 was as accurate at twice the time).
        other_stride_px: pixel stride of the rest of the image (the other points).
        max_incidence_tan: neighbouring pixels whose depths differ by more than a surface at this
            slope to the ray would step are on a jump (5: about 79°; 10 joined two cans and the meat
            can to its neighbour).
        jump_floor_m: depth difference never a jump (the sensor's noise).
        concave_cos: pixels where the normals to either side turn toward each other by more than
            this (their difference along the step between them, a cosine-like measure in [-2, 2])
            are on a crease between two pieces.
        normal_baseline_px: half the span, in strided pixels, of the central differences that
            give the grid normals, and of the crease test.
        crease_dilation_px: the creases are widened by this many strided pixels.
        smooth_px: normals and creases are measured on the depth averaged over this many strided
            pixels square (1: raw); jumps and the target's points use the raw depth. Raw, 0.5 mm of
            extra depth noise joined the two cans; averaged over 3 (with a baseline of 3 and
            ``concave_cos`` 0.25) every cut-out stayed clean through 1 mm, and 5 blurred the seam.
        core_m: growth of the predicted box whose points vote for the target's piece.
        fragment_px: pieces in the gate with fewer pixels (at ``stride_px``) are left out of both the
            target and the other points, as are the gate's pixels on no piece: borders, creases and
            faces seen at grazing incidence (the sugar box's side below 9 cm from its pregrasp). As
            obstacles they would sit on the target.
        seed: seed of the subsample beyond ``max_points``.
    """

    margin_m: float = 0.025
    min_height_m: float = 0.008
    gripper_inflation_m: float = 0.01
    voxel_m: float = 0.004
    max_points: int = 600
    min_points: int = 30
    stride_px: int = 3
    other_stride_px: int = 4
    max_incidence_tan: float = 5.0
    jump_floor_m: float = 0.002
    concave_cos: float = 0.25
    normal_baseline_px: int = 3
    crease_dilation_px: int = 1
    smooth_px: int = 3
    core_m: float = 0.01
    fragment_px: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        if min(self.margin_m, self.min_height_m, self.gripper_inflation_m, self.core_m) < 0.0:
            raise ValueError("margin_m, min_height_m, gripper_inflation_m and core_m must be >= 0")
        if self.voxel_m <= 0.0 or self.max_incidence_tan <= 0.0 or self.jump_floor_m < 0.0:
            raise ValueError("voxel_m and max_incidence_tan must be positive, jump_floor_m >= 0")
        if min(self.stride_px, self.other_stride_px, self.normal_baseline_px, self.min_points) < 1:
            raise ValueError("strides, normal_baseline_px and min_points must be >= 1")
        if self.max_points < self.min_points:
            raise ValueError("max_points must be at least min_points")


@dataclass(frozen=True, eq=False)
class PregraspView:
    """What the wrist camera saw of the target and its surroundings in one frame.

    Attributes:
        target_points_world: the target's points (n, 3), world frame, voxel-averaged.
        target_normals_world: their unit normals (n, 3), oriented toward the camera.
        other_points_world: every other point (m, 3) above the belt in view, world frame, at
            ``other_stride_px``: neighbours, not the gripper, not the target's piece (or its border).
        stamp_s: capture time of the frame, world clock, seconds.
        T_world_camera: camera pose (4, 4) at capture.
        n_target_px: pixels (at ``stride_px``) in the target's piece before averaging.
        n_gate_px: pixels (at ``stride_px``) in the gate above the belt, off the gripper.
        n_gripper_px: pixels (at ``other_stride_px``) that fell on the gripper and were dropped.
        usable: whether at least ``min_points`` target points were found.
        depth_m: the frame's depth image (h, w) (not a copy), for checks against what was seen.
        intrinsics: the frame's camera intrinsics.
    """

    target_points_world: FloatArray
    target_normals_world: FloatArray
    other_points_world: FloatArray
    stamp_s: float
    T_world_camera: FloatArray
    n_target_px: int
    n_gate_px: int
    n_gripper_px: int
    usable: bool
    depth_m: NDArray[np.float32]
    intrinsics: PinholeIntrinsics

    @property
    def n_target(self) -> int:
        """Number of target points."""
        return int(self.target_points_world.shape[0])

    @property
    def n_other(self) -> int:
        """Number of other points."""
        return int(self.other_points_world.shape[0])


def predicted_box(
    T_world_model: ArrayLike, bounds_m: ArrayLike, scale: float = 1.0, name: str = "target"
) -> Box:
    """The box (world frame) of a model's canonical bounds (2, 3) at a pose, the model scaled by ``scale``."""
    b = np.asarray(bounds_m, dtype=float).reshape(2, 3) * float(scale)
    centre = 0.5 * (b[0] + b[1])
    T = np.asarray(T_world_model, dtype=float) @ make_transform(translation=centre)
    return Box(name, T, 0.5 * (b[1] - b[0]))


def tcp_at_capture(frame: RGBDFrame, T_flange_camera: ArrayLike, gripper_spec: GripperSpec) -> FloatArray:
    """``T_world_tcp`` (4, 4) when the frame was taken, from its camera pose and the hand-eye calibration."""
    T_camera_tcp = invert(T_flange_camera) @ gripper_spec.T_flange_tcp
    return np.asarray(frame.T_world_camera, dtype=float) @ T_camera_tcp


# --- pixel-grid helpers ------------------------------------------------------------------------------
#
# Points on the grid are kept as three (h, w) coordinate arrays and transformed element-wise: a
# (n, 3) @ (3, 3) product goes to the multi-threaded BLAS, which on the loaded two-core machine took
# 36 ms for 77k points against 1.8 ms single-threaded; element-wise arithmetic never does.

Grid = tuple[FloatArray, FloatArray, FloatArray]


def _grid_points(
    depth: NDArray[np.float32], frame: RGBDFrame, window: tuple[int, int, int, int], stride: int
) -> tuple[Grid, NDArray[np.bool_]]:
    """Camera-frame coordinates (x, y, z), each (h, w), of a strided window, and where depth is valid."""
    K = frame.intrinsics
    u0, v0, u1, v1 = window
    z = depth[v0:v1:stride, u0:u1:stride].astype(np.float64)
    valid = np.isfinite(z) & (z > 0.0)
    z[~valid] = 0.0
    x = ((np.arange(u0, u1, stride) - K.cx_px) / K.fx_px)[None, :] * z
    y = ((np.arange(v0, v1, stride) - K.cy_px) / K.fy_px)[:, None] * z
    return (x, y, z), valid


def _apply(T: FloatArray, p: Grid) -> Grid:
    """``T @ p`` for coordinate arrays (x, y, z) of any common shape."""
    R, t = T[:3, :3], T[:3, 3]
    x, y, z = p
    return (
        R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0],
        R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1],
        R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2],
    )


def _inside(T_camera_box: FloatArray, half: FloatArray, p: Grid) -> NDArray[np.bool_]:
    """Mask of camera-frame points (x, y, z) inside a box given by its pose in the camera frame."""
    T = invert(T_camera_box)
    x, y, z = p
    mask = np.ones(np.shape(x), dtype=bool)
    for i in range(3):
        mask &= np.abs(T[i, 0] * x + T[i, 1] * y + T[i, 2] * z + T[i, 3]) <= half[i]
    return mask


def _corners(T_camera_box: FloatArray, half: FloatArray) -> FloatArray:
    """The eight corners (8, 3) of a box, camera frame."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    local = signs * half
    return local @ T_camera_box[:3, :3].T + T_camera_box[:3, 3]


def _window(
    T_camera_box: FloatArray, half: FloatArray, frame: RGBDFrame, stride: int
) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, v0, u1, v1) of a camera-frame box's projection, origin on the stride grid."""
    K = frame.intrinsics
    corners = _corners(T_camera_box, half)
    if np.all(corners[:, 2] <= 1e-3):
        return None
    if np.any(corners[:, 2] <= 1e-3):  # the box reaches behind the camera: look everywhere
        u0, v0, u1, v1 = 0, 0, K.width_px, K.height_px
    else:
        uv = K.project(corners)
        u0 = int(np.clip(np.floor(uv[:, 0].min()), 0, K.width_px))
        v0 = int(np.clip(np.floor(uv[:, 1].min()), 0, K.height_px))
        u1 = int(np.clip(np.ceil(uv[:, 0].max()) + 1, 0, K.width_px))
        v1 = int(np.clip(np.ceil(uv[:, 1].max()) + 1, 0, K.height_px))
    u0, v0 = (u0 // stride) * stride, (v0 // stride) * stride
    if u1 - u0 < 3 * stride or v1 - v0 < 3 * stride:
        return None
    return (u0, v0, u1, v1)


def _smoothed(
    p: Grid, valid: NDArray[np.bool_], max_step: FloatArray, size: int
) -> tuple[Grid, NDArray[np.bool_]]:
    """The points with their depth averaged over ``size`` x ``size`` valid pixels, and where that is clean.

    A pixel is clean where its window holds no depth jump (a range beyond ``size`` steps of a surface
    at the steepest kept slope): normals and creases there are measured on the average, which cut
    the depth noise's effect on the normals about ``size``-fold.
    """
    if size <= 1:
        return p, valid
    z = p[2]
    weight = ndimage.uniform_filter(valid.astype(float), size, mode="constant")
    z_mean = ndimage.uniform_filter(np.where(valid, z, 0.0), size, mode="constant") / np.maximum(
        weight, 1e-12
    )
    top = ndimage.maximum_filter(np.where(valid, z, -np.inf), size, mode="constant", cval=-np.inf)
    bottom = ndimage.minimum_filter(np.where(valid, z, np.inf), size, mode="constant", cval=np.inf)
    clean = valid & (top - bottom <= size * max_step)
    # Same rays, new depths: x and y scale with z.
    ratio = np.where(valid, z_mean / np.where(valid, z, 1.0), 0.0)
    return (p[0] * ratio, p[1] * ratio, np.where(valid, z_mean, 0.0)), clean


def _grid_normals(
    p: Grid, valid: NDArray[np.bool_], k: int, max_step: FloatArray
) -> tuple[Grid, NDArray[np.bool_]]:
    """Unit normals (nx, ny, nz), each (h, w), by central differences over ``k`` pixels, toward the camera.

    Also returns where they are valid: not where a difference's ends are missing or straddle a depth
    jump (more than ``max_step`` (h, w) per pixel of span).
    """
    h, w = valid.shape
    n = (np.zeros((h, w)), np.zeros((h, w)), np.zeros((h, w)))
    ok = np.zeros((h, w), dtype=bool)
    if h <= 2 * k or w <= 2 * k:
        return n, ok
    c = (slice(k, h - k), slice(k, w - k))
    du = [q[k : h - k, 2 * k :] - q[k : h - k, : w - 2 * k] for q in p]
    dv = [q[2 * k :, k : w - k] - q[: h - 2 * k, k : w - k] for q in p]
    cx = du[1] * dv[2] - du[2] * dv[1]
    cy = du[2] * dv[0] - du[0] * dv[2]
    cz = du[0] * dv[1] - du[1] * dv[0]
    norm = np.sqrt(cx * cx + cy * cy + cz * cz)
    span = 2 * k * max_step[c]
    good = (
        valid[k : h - k, 2 * k :]
        & valid[k : h - k, : w - 2 * k]
        & valid[2 * k :, k : w - k]
        & valid[: h - 2 * k, k : w - k]
        & (np.abs(du[2]) <= span)
        & (np.abs(dv[2]) <= span)
        & (norm > 0.0)
    )
    # Unit length, and toward the camera (at the origin): n · p < 0.
    scale = np.where(cx * p[0][c] + cy * p[1][c] + cz * p[2][c] > 0.0, -1.0, 1.0) / np.maximum(norm, 1e-300)
    for dst, src in zip(n, (cx, cy, cz), strict=True):
        dst[c] = src * scale
    ok[c] = good
    return n, ok


def _pieces(
    p: Grid,
    z: FloatArray,
    valid: NDArray[np.bool_],
    gate: NDArray[np.bool_],
    normals: Grid,
    normal_ok: NDArray[np.bool_],
    max_step: FloatArray,
    config: PregraspViewConfig,
) -> NDArray[np.int32]:
    """Label (h, w) of the smooth surface piece of each gate pixel, -1 for pixels on no piece.

    ``p`` are the (smoothed) points the creases are found on, ``z`` the raw depth (h, w) the jumps are
    found in. A pixel is on no piece when it borders a depth jump (to a valid neighbour), or lies on or next
    to a concave crease: the normals ``k`` pixels to either side, ``n_a`` and ``n_b`` at ``p_a`` and
    ``p_b``, turn toward each other, ``(n_a - n_b) · (p_a - p_b) < -concave_cos |p_a - p_b|``. The
    crease is found across the normals' own span (adjacent pixels share most of it and see a
    fraction of the turn) and widened by a pixel, so one pixel the noise left unmarked cannot join
    two objects. The rest are labelled by 4-connectivity.
    """
    h, w = gate.shape
    off = np.zeros((h, w), dtype=bool)
    for a, b in (
        ((slice(None), slice(0, w - 1)), (slice(None), slice(1, w))),
        ((slice(0, h - 1), slice(None)), (slice(1, h), slice(None))),
    ):
        jump = valid[a] & valid[b] & (np.abs(z[a] - z[b]) > np.minimum(max_step[a], max_step[b]))
        off[a] |= jump
        off[b] |= jump
    k = config.normal_baseline_px
    crease = np.zeros((h, w), dtype=bool)
    for a, b, c in (
        ((slice(None), slice(0, w - 2 * k)), (slice(None), slice(2 * k, w)), (slice(None), slice(k, w - k))),
        ((slice(0, h - 2 * k), slice(None)), (slice(2 * k, h), slice(None)), (slice(k, h - k), slice(None))),
    ):
        step = [q[a] - q[b] for q in p]
        turn = sum((nq[a] - nq[b]) * sq for nq, sq in zip(normals, step, strict=True))
        length = np.sqrt(step[0] ** 2 + step[1] ** 2 + step[2] ** 2)
        crease[c] |= normal_ok[a] & normal_ok[b] & (turn < -config.concave_cos * length)
    off |= ndimage.binary_dilation(crease, iterations=config.crease_dilation_px)
    labels, _ = ndimage.label(gate & ~off)
    return np.asarray(labels, dtype=np.int32) - 1


def voxel_average(points: FloatArray, normals: FloatArray, voxel_m: float) -> tuple[FloatArray, FloatArray]:
    """Points (n, 3) and unit normals (n, 3) averaged per voxel of ``voxel_m``: (m, 3) each, m ≤ n."""
    if len(points) == 0:
        return points.reshape(0, 3), normals.reshape(0, 3)
    keys = np.floor(points / voxel_m).astype(np.int64)
    keys -= keys.min(axis=0)
    dims = keys.max(axis=0) + 1
    flat = (keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2]
    _, inverse = np.unique(flat, return_inverse=True)
    counts = np.bincount(inverse).astype(float)
    p = np.stack([np.bincount(inverse, weights=points[:, i]) for i in range(3)], axis=1) / counts[:, None]
    n = np.stack([np.bincount(inverse, weights=normals[:, i]) for i in range(3)], axis=1).astype(float)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return p.astype(float), n


# --- the cut-out --------------------------------------------------------------------------------------


def cut_out_target(
    frame: RGBDFrame,
    T_world_tcp: ArrayLike,
    gripper_spec: GripperSpec,
    gripper_width_m: float,
    predicted: Box,
    belt_top_z_m: float,
    config: PregraspViewConfig | None = None,
) -> PregraspView:
    """Cut the target's points out of a pregrasp depth frame (see the module docstring).

    Args:
        frame: the wrist camera's frame; only its depth, pose and intrinsics are used.
        T_world_tcp: TCP pose (4, 4) at capture (:func:`tcp_at_capture` gives it from the frame).
        gripper_spec: the hand, whose collision boxes are removed.
        gripper_width_m: the jaws' opening at capture, metres.
        predicted: the target's predicted box in the world frame (:func:`predicted_box`), pose of the
            box centre in ``T_parent_box``.
        belt_top_z_m: height of the belt's top surface, world frame.
        config: settings.

    Returns:
        The view; ``usable`` is False when fewer than ``config.min_points`` target points were found
        (the target out of view, hidden, or not where it was predicted).

    Raises:
        InputDataError: the frame has no depth image (none, or the wrong shape). A depth image with
            no valid pixel gives a view that is not usable, with nothing in it.
    """
    config = config or PregraspViewConfig()
    K = frame.intrinsics
    depth = None if frame.depth_m is None else np.asarray(frame.depth_m)
    if depth is None or depth.shape != (K.height_px, K.width_px):
        shape = None if depth is None else depth.shape
        raise InputDataError(
            f"the pregrasp frame has no usable depth image (got {shape}, expected "
            f"{(K.height_px, K.width_px)}); capture with depth enabled"
        )
    if not np.any(depth > 0.0):
        # Everything nearer than the camera's minimum range (a tall object right under the hand) or
        # a covered lens: this frame shows nothing, and the loop goes on without it. (The soak found
        # two episodes that this ended, when it was an error.)
        log.warning(
            "a pregrasp frame has no valid depth pixel (all nearer than the minimum range?); not used"
        )
    T_world_camera = np.asarray(frame.T_world_camera, dtype=float)
    T_camera_world = invert(T_world_camera)
    # Height above the belt plus the margin, as an affine function of camera-frame coordinates.
    up = T_world_camera[2, :3]
    floor_offset = T_world_camera[2, 3] - (belt_top_z_m + config.min_height_m)
    T_camera_tcp = T_camera_world @ np.asarray(T_world_tcp, dtype=float)
    hand = [
        (T_camera_tcp @ b.T_parent_box, b.half_extents_m + config.gripper_inflation_m)
        for b in gripper_spec.collision_boxes(gripper_width_m)
    ]
    # Only pixels nearer than the hand's farthest corner can be on it (usually a few, or none).
    hand_depth_m = max(float(_corners(T, half)[:, 2].max()) for T, half in hand)

    def keep(p: Grid, valid: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Points above the belt and off the hand; points above the belt on the hand."""
        above = valid & (p[0] * up[0] + p[1] * up[1] + p[2] * up[2] + floor_offset > 0.0)
        on_hand = np.zeros_like(above)
        near = above & (p[2] <= hand_depth_m)
        if near.any():
            q = (p[0][near], p[1][near], p[2][near])
            hit = np.zeros(len(q[0]), dtype=bool)
            for T, half in hand:
                hit |= _inside(T, half, q)
            on_hand[near] = hit
        return above & ~on_hand, on_hand

    T_camera_box = T_camera_world @ np.asarray(predicted.T_parent_box, dtype=float)
    box_half = np.asarray(predicted.half_extents_m, dtype=float)
    gate_half = box_half + config.margin_m
    s = config.stride_px
    window = _window(T_camera_box, gate_half, frame, s)
    target_p = np.zeros((0, 3))
    target_n = np.zeros((0, 3))
    not_other = np.zeros(depth.shape, dtype=bool)
    n_target_px = n_gate_px = 0
    if window is not None:
        p, valid = _grid_points(depth, frame, window, s)
        gate, _ = keep(p, valid)
        gate &= _inside(T_camera_box, gate_half, p)
        core = gate & _inside(T_camera_box, box_half + config.core_m, p)
        n_gate_px = int(gate.sum())
        if core.sum() >= config.min_points:
            # Depth step of a surface at the steepest kept slope, per strided pixel.
            max_step = p[2] * (s / K.fx_px) * config.max_incidence_tan + config.jump_floor_m
            smooth, clean = _smoothed(p, valid, max_step, config.smooth_px)
            normals, normal_ok = _grid_normals(smooth, clean, config.normal_baseline_px, max_step)
            labels = _pieces(smooth, p[2], valid, gate, normals, normal_ok, max_step, config)
            on_piece = labels >= 0
            # minlength 1: a gate whose every pixel borders a jump or a crease (depth scattered by a
            # glare) has no piece at all, and then nothing is the target's (the soak found this).
            sizes = np.bincount(labels[on_piece], minlength=1)
            votes = np.bincount(labels[core & on_piece], minlength=len(sizes))
            piece = labels == int(np.argmax(votes)) if votes.any() else np.zeros_like(gate)
            n_target_px = int(piece.sum())
            # Pixels within the normals' span of an edge have none of their own; they take the
            # nearest one's. Dropping them took 2-3 mm off each of the sugar box's top edges, all that
            # fixes it across its unseen sides, and left the fit that much slack.
            pick = piece & normal_ok
            if pick.any():
                _, (ri, ci) = ndimage.distance_transform_edt(~pick, return_indices=True)
                normals = (normals[0][ri, ci], normals[1][ri, ci], normals[2][ri, ci])
                pick = piece
            points = np.column_stack(_apply(T_world_camera, (p[0][pick], p[1][pick], p[2][pick])))
            R = T_world_camera[:3, :3]
            normals_world = np.column_stack(
                [
                    R[i, 0] * normals[0][pick] + R[i, 1] * normals[1][pick] + R[i, 2] * normals[2][pick]
                    for i in range(3)
                ]
            )
            target_p, target_n = voxel_average(points, normals_world, config.voxel_m)
            if len(target_p) > config.max_points:
                idx = np.sort(
                    np.random.default_rng(config.seed).choice(len(target_p), config.max_points, replace=False)
                )
                target_p, target_n = target_p[idx], target_n[idx]
            # Other: the gate's other pieces. Not: the target's piece and a pixel around it, and the
            # gate's pixels on no piece or on fragments (its borders and creases; the sugar box's
            # side below 6 cm, seen at over 79° from the pregrasp and cut into strips by the jump
            # test: as obstacles they would sit on the target).
            other_piece = on_piece & ~piece & (sizes[np.maximum(labels, 0)] >= config.fragment_px)
            zone = (gate & ~other_piece) | ndimage.binary_dilation(piece, iterations=1)
            u0, v0, u1, v1 = window
            block = np.repeat(np.repeat(zone, s, axis=0), s, axis=1)[: v1 - v0, : u1 - u0]
            not_other[v0 : v0 + block.shape[0], u0 : u0 + block.shape[1]] = block
    o = config.other_stride_px
    p_all, valid_all = _grid_points(depth, frame, (0, 0, K.width_px, K.height_px), o)
    rest, on_hand = keep(p_all, valid_all)
    rest &= ~not_other[::o, ::o]
    return PregraspView(
        target_points_world=target_p,
        target_normals_world=target_n,
        other_points_world=np.column_stack(
            _apply(T_world_camera, (p_all[0][rest], p_all[1][rest], p_all[2][rest]))
        ),
        stamp_s=float(frame.stamp_s),
        T_world_camera=T_world_camera,
        n_target_px=n_target_px,
        n_gate_px=n_gate_px,
        n_gripper_px=int(on_hand.sum()),
        usable=len(target_p) >= config.min_points,
        depth_m=depth,
        intrinsics=K,
    )
