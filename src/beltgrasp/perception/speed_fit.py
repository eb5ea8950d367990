"""Our belt-speed estimator (local detection, step 4 of the method): a robust line fit over every frame.

Every frame from ``t_1`` to ``t_2``: the leading point, back-projected into the world, is projected on
the motion axis and fitted against time (soft-L1, then least squares on the inliers); runs between jumps
of the frontmost point share the slope and each get an intercept. ``p_2`` is the fit at ``t_2``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.perception.speed_key_times import leading_point_world
from beltgrasp.perception.speed_types import LineFit
from beltgrasp.perception.tracking import TrackObservation


def _segments_between_jumps(
    s: NDArray[np.float64], height: NDArray[np.float64], jump_m: float, height_jump_m: float
) -> NDArray[np.int64]:
    """Segment index (n,) of each sample, a new segment starting wherever the track jumps.

    A jump is a step along the motion that differs from the typical step by more than ``jump_m``, or a
    change of the leading point's height by more than ``height_jump_m`` (it moved to another object;
    climbing a vertical front face changes the height but not the position along the motion).
    """
    if s.shape[0] < 3:
        return np.zeros(s.shape[0], dtype=np.int64)
    steps = np.diff(s)
    jumps = (np.abs(steps - np.median(steps)) > jump_m) | (np.abs(np.diff(height)) > height_jump_m)
    return np.concatenate([[0], np.cumsum(jumps)]).astype(np.int64)


def speed_least_squares(
    observations: Sequence[TrackObservation],
    intrinsics: PinholeIntrinsics,
    T_world_camera: ArrayLike | None = None,
    *,
    t_2_s: float | None = None,
    motion_axis_world: ArrayLike = (1.0, 0.0, 0.0),
    robust_scale_m: float = 0.001,
    outlier_sigma: float = 4.0,
    min_fit_frames: int = 4,
    jump_m: float = 0.004,
    height_jump_m: float = 0.015,
    belt_normal_world: ArrayLike = (0.0, 0.0, 1.0),
) -> LineFit:
    """Our estimator: robust line fit of the back-projected leading point along the motion vs time.

    Args:
        observations: tracked frames to use (those without a leading point are ignored), typically
            every frame from ``t_1`` to ``t_2``.
        intrinsics: the camera's intrinsics.
        T_world_camera: camera pose (4, 4); None uses each observation's own pose.
        t_2_s: time at which to report the fitted position, s (default: the last observation's stamp).
        motion_axis_world: belt motion direction (3,) in the world frame.
        robust_scale_m: soft-L1 loss scale, m.
        outlier_sigma: residuals beyond this many robust sigmas (1.4826 MAD, floored at a tenth of
            ``robust_scale_m``) are dropped before the final least-squares fit.
        min_fit_frames: fewest usable frames accepted.
        jump_m: a frame-to-frame change of the leading point's position that differs from the typical
            step by more than this starts a new segment (the frontmost point switched); segments share
            the slope and each has its own intercept.
        height_jump_m: a frame-to-frame change of the leading point's height above this also starts a
            new segment.
        belt_normal_world: the belt's normal (3,); heights of the leading point are measured along it.

    Returns:
        The fit: speed, standard error, position at ``t_2``, frames used and rejected.

    Raises:
        InputDataError: with fewer than ``min_fit_frames`` usable frames or no time spread.
    """
    axis = np.asarray(motion_axis_world, dtype=float)
    axis = axis / np.linalg.norm(axis)
    belt_normal = np.asarray(belt_normal_world, dtype=float)
    belt_normal = belt_normal / np.linalg.norm(belt_normal)
    obs = [o for o in observations if o.lead_depth_m is not None]
    if len(obs) < min_fit_frames:
        raise InputDataError(
            f"the least-squares speed needs >= {min_fit_frames} tracked frames, got {len(obs)}"
        )
    t = np.array([o.stamp_s for o in obs])
    points = np.array(
        [
            leading_point_world(o, intrinsics, o.T_world_camera if T_world_camera is None else T_world_camera)
            for o in obs
        ]
    )
    t_ref = float(t[-1]) if t_2_s is None else float(t_2_s)
    dt = t - t_ref
    if np.ptp(dt) <= 0.0:
        raise InputDataError("the least-squares speed needs frames at different times")
    s = points @ axis
    # The frontmost point can switch objects while the clutter enters (a taller object behind the
    # front one shows up first, or a new one emerges): the track then jumps by a constant offset.
    # Each run between jumps gets its own intercept; all share one slope, the speed.
    segment = _segments_between_jumps(s, points @ belt_normal, jump_m, height_jump_m)
    counts = np.bincount(segment)
    keep = counts[segment] >= 3
    if keep.sum() < min_fit_frames:
        keep = np.ones_like(keep)
        segment = np.zeros_like(segment)
    short_run_frames = int((~keep).sum())  # frames between two jumps: a glitch or a transition
    dt, s, points, segment = dt[keep], s[keep], points[keep], np.unique(segment[keep], return_inverse=True)[1]
    n_seg = int(segment.max()) + 1
    onehot = np.eye(n_seg)[segment]

    def design(mask: NDArray[np.bool_]) -> NDArray[np.float64]:
        return np.column_stack([onehot[mask], dt[mask]])

    everything = np.ones(dt.shape[0], dtype=bool)
    coef0, *_ = np.linalg.lstsq(design(everything), s, rcond=None)
    robust = least_squares(
        lambda x: design(everything) @ x - s, x0=coef0, loss="soft_l1", f_scale=robust_scale_m
    )
    residuals = design(everything) @ robust.x - s
    sigma = max(1.4826 * float(np.median(np.abs(residuals - np.median(residuals)))), 0.1 * robust_scale_m)
    inliers = np.abs(residuals) <= outlier_sigma * sigma
    if inliers.sum() < min_fit_frames:
        inliers = np.ones_like(inliers)
    A = design(inliers)
    A = A[:, np.any(A != 0.0, axis=0)]  # a segment whose frames were all outliers drops out
    coef, *_ = np.linalg.lstsq(A, s[inliers], rcond=None)
    r = A @ coef - s[inliers]
    dof = max(int(inliers.sum()) - A.shape[1], 1)
    cov = float(r @ r) / dof * np.linalg.pinv(A.T @ A)
    # p_2 belongs to the point that is frontmost at t_2: the last segment's intercept (dt = 0 at t_2).
    last = inliers & (segment == segment[inliers].max())
    across = points[last] - np.outer(points[last] @ axis, axis)
    p_2 = np.median(across, axis=0) + coef[-2] * axis
    coef = np.array([coef[-2], coef[-1]])
    cov = np.array([[cov[-2, -2], cov[-2, -1]], [cov[-1, -2], cov[-1, -1]]])
    return LineFit(
        speed_m_s=float(coef[1]),
        std_m_s=float(math.sqrt(cov[1, 1])),
        p_2_world=p_2,
        frames_used=int(inliers.sum()),
        outlier_frames=int((~inliers).sum()) + short_run_frames,
        residual_rms_m=float(math.sqrt(float(r @ r) / r.size)),
    )
