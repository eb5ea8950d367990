"""Belt-speed and clutter-position estimation from the top-down local observation stream.

Two estimators run on the same tracked frames (:mod:`beltgrasp.perception.tracking`):

* ``eq2``: the paper's eq. 2, exactly as written, from the two key times ``t_1`` (the clutter enters the
  view) and ``t_2`` (its leading edge reaches the horizontal centreline, HC), with ``p_2`` back-projected
  from the leading-edge pixel at ``t_2``.
* ``least_squares`` (ours): every frame from ``t_1`` to ``t_2``; the leading point (pixel + its depth)
  is back-projected through the pinhole model into the world and its coordinate along the motion axis
  is fitted against time with a robust line fit. ``p_2`` is the fit at ``t_2``.

Why the world coordinate: the pixel row of the leading edge depends on the depth of whichever point is
frontmost in the image (the paper's "first emerging point", which changes as the view angle changes or
another object takes the lead); the back-projected world coordinate of a rigidly moving frontmost point
does not. With depth segmentation, upstream of HC the leading image row is the front face of the
world-frontmost object at ``min_height_m``, so boxes and upright cylinders give a rigid point; curved
fronts (a lying can, a ball) give a silhouette point that drifts by ``R (1 - cos θ)``, up to ~2 mm for
R = 3.5 cm, which biases every estimator here by up to ~1.5%.

Failure policy: if the clutter never enters the view, is already in view in the first usable frame, or
never reaches HC, :func:`estimate_speed` raises :class:`ClutterNotObservedError` (an
:class:`~beltgrasp.errors.InputDataError`) saying which. Dropped frames (timestamp gaps) and frames
without depth are skipped, logged as warnings and counted in the estimates.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.tracking import ClutterTracker, TrackerConfig, TrackObservation

logger = logging.getLogger(__name__)


class ClutterNotObservedError(InputDataError):
    """The stream never showed the clutter entering the view and reaching the centreline.

    Attributes:
        reason: "already_in_view" (it was in view from the first frame: the stream started too late),
            "never_entered", "never_reached_centre" or "no_frames".
    """

    def __init__(self, message: str, reason: str = "no_frames") -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class SpeedConfig:
    """Settings of the speed estimation (local detection) stage.

    Attributes:
        tracker: the clutter tracker's settings.
        fps_hz: expected frame rate of the stream, Hz (the D435 colour stream runs at 30).
        dropped_gap_factor: a timestamp gap above this many frame periods counts as dropped frames.
        confirm_frames: ``t_1`` needs the clutter in this many consecutive usable frames (guards
            against a spurious blob).
        robust_scale_m: soft-L1 loss scale of the robust line fit, m.
        outlier_sigma: residuals beyond this many robust sigmas (MAD) are excluded from the final fit.
        min_fit_frames: fewest frames the least-squares estimator accepts.
    """

    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    fps_hz: float = 30.0
    dropped_gap_factor: float = 1.5
    confirm_frames: int = 2
    robust_scale_m: float = 0.001
    outlier_sigma: float = 4.0
    min_fit_frames: int = 4

    def __post_init__(self) -> None:
        if self.fps_hz <= 0.0 or self.dropped_gap_factor <= 1.0:
            raise ConfigError("fps_hz must be > 0 and dropped_gap_factor > 1")
        if self.confirm_frames < 1 or self.min_fit_frames < 2:
            raise ConfigError("confirm_frames must be >= 1 and min_fit_frames >= 2")
        if self.robust_scale_m <= 0.0 or self.outlier_sigma <= 0.0:
            raise ConfigError("robust_scale_m and outlier_sigma must be > 0")


@dataclass(frozen=True, eq=False)
class SpeedEstimate:
    """A belt-speed estimate and the clutter's position at ``t_2``.

    Attributes:
        speed_m_s: estimated speed along the motion axis, m/s.
        std_m_s: its standard error, m/s (eq. 2: from the ±0.5 px quantisation of Δh_1, Δh_2 only;
            least squares: from the fit residuals, assuming independent frames).
        t_1_s: time the clutter entered the view, s.
        t_2_s: time its leading edge reached the horizontal centreline, s.
        p_2_world: leading-edge position (3,) at ``t_2`` in the world frame, m.
        d_1_m: depth of the first emerging point at ``t_1``, m.
        d_2_m: depth of the first emerging point at ``t_2``, m.
        dh_1_px: pixels the leading edge was past the entry edge at ``t_1``.
        dh_2_px: pixels the leading edge was past the centreline at ``t_2``.
        frames_used: frames that entered the estimate.
        dropped_frames: frames missing from the stream (timestamp gaps) up to ``t_2``.
        zero_depth_frames: frames without usable depth up to ``t_2``.
        method: "eq2" or "least_squares".
        outlier_frames: frames the robust fit rejected (least squares only).
    """

    speed_m_s: float
    std_m_s: float
    t_1_s: float
    t_2_s: float
    p_2_world: NDArray[np.float64]
    d_1_m: float
    d_2_m: float
    dh_1_px: float
    dh_2_px: float
    frames_used: int
    dropped_frames: int
    zero_depth_frames: int
    method: Literal["eq2", "least_squares"]
    outlier_frames: int = 0

    @property
    def speed_cm_s(self) -> float:
        """The speed in cm/s (the paper's unit)."""
        return 100.0 * self.speed_m_s

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values."""
        return {
            "method": self.method,
            "speed_m_s": self.speed_m_s,
            "std_m_s": self.std_m_s,
            "t_1_s": self.t_1_s,
            "t_2_s": self.t_2_s,
            "p_2_world": [float(x) for x in self.p_2_world],
            "d_1_m": self.d_1_m,
            "d_2_m": self.d_2_m,
            "dh_1_px": self.dh_1_px,
            "dh_2_px": self.dh_2_px,
            "frames_used": self.frames_used,
            "dropped_frames": self.dropped_frames,
            "zero_depth_frames": self.zero_depth_frames,
            "outlier_frames": self.outlier_frames,
        }


@dataclass(frozen=True)
class KeyTimes:
    """The two key frames of the paper's local detection.

    Attributes:
        index_1: index (into the observation sequence) of the ``t_1`` frame.
        index_2: index of the ``t_2`` frame.
        t_1_s: first time the clutter is in view, s.
        t_2_s: first time its leading edge is at or past the centreline, s.
        dh_1_px: pixels past the entry edge at ``t_1`` (≥ 1).
        dh_2_px: pixels past the centreline at ``t_2`` (≥ 0).
        d_1_m: leading-point depth at ``t_1``, m.
        d_2_m: leading-point depth at ``t_2``, m.
    """

    index_1: int
    index_2: int
    t_1_s: float
    t_2_s: float
    dh_1_px: float
    dh_2_px: float
    d_1_m: float
    d_2_m: float


def speed_eq2(
    d_1_m: float,
    d_2_m: float,
    dh_1_px: float,
    dh_2_px: float,
    h_px: float,
    alpha_rad: float,
    t_1_s: float,
    t_2_s: float,
) -> float:
    """The paper's eq. 2, exactly as written: ``v = ((d1+d2)/2 · tan((0.5 + (Δh2−Δh1)/h)·α)) / (t2 − t1)``.

    Relation to the pinhole model: with ``f = (h/2) / tan(α/2)`` the focal length in pixels, a point at
    depth ``d`` that moves from ``Δh1`` pixels past the entry edge to ``Δh2`` pixels past HC travels
    ``d · tan(α/2) · (1 + 2(Δh2 − Δh1)/h)``. Eq. 2 is exact for ``Δh1 = Δh2`` (``tan(0.5 α)`` is the
    edge-to-centre ray) but converts the overshoot pixels to angle linearly (``α/h`` rad per pixel),
    and pixels are uniform in ``tan`` not in angle; near the image edge that weights the correction by
    ``α / sin α`` (≈ 1.095 for α = 42°, 9.5% too much of a term that is itself a few percent of the
    travel, so typically < 0.3% bias). The larger bias is physical: the travel of a rigid front is set
    by the depth of the point that crossed each line, and averaging ``d1`` (at entry the leading pixel
    is low on the front face, near the belt) with ``d2`` (at HC it is the top front edge) underestimates
    the travel of a box of height H by about ``(d1 − d2) / (2 d1)`` (≈ H / (2 d1): −6% for a 5 cm box
    30 cm below the camera). This function does not correct either.

    Args:
        d_1_m: depth of the first emerging point at ``t_1``, m.
        d_2_m: depth of the first emerging point at ``t_2``, m.
        dh_1_px: pixels past the entry edge at ``t_1``.
        dh_2_px: pixels past the horizontal centreline at ``t_2``.
        h_px: image height (along the motion), pixels.
        alpha_rad: field of view along the motion, rad.
        t_1_s: first key time, s.
        t_2_s: second key time, s.

    Returns:
        The speed, m/s.

    Raises:
        InputDataError: if ``t_2 <= t_1`` or an input is not finite.
    """
    values = (d_1_m, d_2_m, dh_1_px, dh_2_px, h_px, alpha_rad, t_1_s, t_2_s)
    if not all(math.isfinite(x) for x in values):
        raise InputDataError(f"eq. 2 inputs must be finite, got {values}")
    if t_2_s <= t_1_s:
        raise InputDataError(f"eq. 2 needs t_2 > t_1, got t_1 = {t_1_s} s, t_2 = {t_2_s} s")
    distance_m = (d_1_m + d_2_m) / 2.0 * math.tan((0.5 + (dh_2_px - dh_1_px) / h_px) * alpha_rad)
    return distance_m / (t_2_s - t_1_s)


def leading_point_world(
    observation: TrackObservation, intrinsics: PinholeIntrinsics, T_world_camera: ArrayLike
) -> NDArray[np.float64]:
    """World position (3,) of an observation's leading point: its pixel back-projected at its depth, m.

    Raises:
        InputDataError: if the observation has no leading point.
    """
    o = observation
    if o.lead_u_px is None or o.lead_v_px is None or o.lead_depth_m is None:
        raise InputDataError(f"the observation at {o.stamp_s:.4f} s has no leading point (status {o.status})")
    z = o.lead_depth_m
    p_camera = np.array(
        [
            (o.lead_u_px - intrinsics.cx_px) / intrinsics.fx_px * z,
            (o.lead_v_px - intrinsics.cy_px) / intrinsics.fy_px * z,
            z,
        ]
    )
    return transform_points(T_world_camera, p_camera)[0]


def find_key_times(observations: Sequence[TrackObservation], confirm_frames: int = 2) -> KeyTimes:
    """The key frames ``t_1`` and ``t_2`` in a tracked sequence (frames with status "zero_depth" skipped).

    ``t_1`` is the first frame of the first run of ``confirm_frames`` usable frames with the clutter in
    view; ``t_2`` is the first frame from then on whose leading edge is at or past HC (``Δh_2 ≥ 0``:
    the leading row covers the centreline within half a pixel).

    Raises:
        ClutterNotObservedError: if the clutter is in view from the first usable frame (its entry was
            not seen), never enters, or never reaches the centreline.
    """
    usable = [i for i, o in enumerate(observations) if o.status != "zero_depth"]
    if not usable:
        raise ClutterNotObservedError("no frame with usable depth: the clutter was never observed")
    index_1: int | None = None
    run = 0
    for k, i in enumerate(usable):
        if observations[i].in_view:
            run += 1
            if run == confirm_frames:
                index_1 = usable[k - confirm_frames + 1]
                break
        else:
            run = 0
    if index_1 is None:
        raise ClutterNotObservedError(
            f"the clutter never entered the view in {len(observations)} frames "
            f"({observations[0].stamp_s:.3f}-{observations[-1].stamp_s:.3f} s); start the stream earlier "
            "or make it longer, and check the local observation pose",
            reason="never_entered",
        )
    if index_1 == usable[0]:
        raise ClutterNotObservedError(
            "the clutter is already in view in the first usable frame "
            f"({observations[index_1].stamp_s:.3f} s), so its entry time t_1 is unknown; "
            "start the stream before the clutter reaches the view",
            reason="already_in_view",
        )
    index_2 = None
    for i in usable:
        if i < index_1:
            continue
        past = observations[i].past_centre_px
        if past is not None and past >= 0.0:
            index_2 = i
            break
    if index_2 is None:
        raise ClutterNotObservedError(
            f"the clutter entered at {observations[index_1].stamp_s:.3f} s but never reached the horizontal "
            "centreline; make the stream longer",
            reason="never_reached_centre",
        )
    o1, o2 = observations[index_1], observations[index_2]
    assert o1.progress_px is not None and o2.past_centre_px is not None
    assert o1.lead_depth_m is not None and o2.lead_depth_m is not None
    return KeyTimes(
        index_1=index_1,
        index_2=index_2,
        t_1_s=o1.stamp_s,
        t_2_s=o2.stamp_s,
        dh_1_px=o1.progress_px,
        dh_2_px=o2.past_centre_px,
        d_1_m=o1.lead_depth_m,
        d_2_m=o2.lead_depth_m,
    )


@dataclass(frozen=True, eq=False)
class LineFit:
    """Robust fit of the leading point's coordinate along the motion axis against time.

    Attributes:
        speed_m_s: fitted slope, m/s.
        std_m_s: its standard error from the inlier residuals, m/s.
        p_2_world: fitted leading-point position (3,) at ``t_2`` in the world frame, m (along the axis
            from the fit, across it the median of the inliers).
        frames_used: inlier frames in the final fit.
        outlier_frames: frames rejected as outliers.
        residual_rms_m: RMS of the inlier residuals, m.
    """

    speed_m_s: float
    std_m_s: float
    p_2_world: NDArray[np.float64]
    frames_used: int
    outlier_frames: int
    residual_rms_m: float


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


def _eq2_std_m_s(keys: KeyTimes, h_px: float, alpha_rad: float) -> float:
    """Standard deviation of eq. 2 from the uniform ±0.5 px quantisation of Δh_1 and Δh_2."""
    d = (keys.d_1_m + keys.d_2_m) / 2.0
    angle = (0.5 + (keys.dh_2_px - keys.dh_1_px) / h_px) * alpha_rad
    dv_ddh = d * alpha_rad / h_px / math.cos(angle) ** 2 / (keys.t_2_s - keys.t_1_s)
    return abs(dv_ddh) * math.sqrt(2.0 / 12.0)


def estimate_speed(
    frames: Iterable[RGBDFrame],
    config: SpeedConfig | None = None,
    tracker: ClutterTracker | None = None,
) -> tuple[SpeedEstimate, SpeedEstimate]:
    """Run the tracker over a stream and both estimators over the result.

    The stream is consumed only until ``t_2`` (a live camera stream can be passed directly; no frame
    after ``t_2`` is requested). The camera should stay still; its pose in the first frame is used for
    eq. 2's ``p_2``, and each frame's own pose for the least-squares fit.

    Args:
        frames: RGBD frames in time order from the top-down local observation pose.
        config: stage settings (default :class:`SpeedConfig`).
        tracker: a tracker to use instead of a fresh one from ``config.tracker`` (e.g. with a known
            belt background).

    Returns:
        ``(eq2, least_squares)`` estimates, sharing ``t_1``, ``t_2``, ``d_1``, ``d_2``, ``Δh_1``, ``Δh_2``.

    Raises:
        ClutterNotObservedError: if the clutter's entry or its arrival at HC is not in the stream.
    """
    cfg = config if config is not None else SpeedConfig()
    trk = tracker if tracker is not None else ClutterTracker(cfg.tracker)
    period_s = 1.0 / cfg.fps_hz
    observations: list[TrackObservation] = []
    dropped_before: list[int] = []
    intrinsics: PinholeIntrinsics | None = None
    T_first: NDArray[np.float64] | None = None
    dropped = 0
    last_stamp: float | None = None
    seen_clear = False
    run = 0
    index_1: int | None = None
    for frame in frames:
        if intrinsics is None:
            intrinsics = frame.intrinsics
            T_first = np.asarray(frame.T_world_camera, dtype=float)
        if last_stamp is not None:
            gap_s = frame.stamp_s - last_stamp
            if gap_s <= 0.0:
                raise InputDataError(
                    f"frame stamps must increase: {frame.stamp_s:.6f} s follows {last_stamp:.6f} s"
                )
            if gap_s > cfg.dropped_gap_factor * period_s:
                missing = max(round(gap_s / period_s) - 1, 1)
                dropped += missing
                logger.warning(
                    "%d frame(s) dropped between %.4f s and %.4f s", missing, last_stamp, frame.stamp_s
                )
        last_stamp = frame.stamp_s
        obs = trk.update(frame)
        observations.append(obs)
        dropped_before.append(dropped)
        if obs.status == "zero_depth":
            continue
        if index_1 is None:
            # Online version of find_key_times, so a live stream is not read past t_2.
            if (
                obs.in_view
                and not seen_clear
                and run == 0
                and all(o.status == "zero_depth" for o in observations[:-1])
            ):
                raise ClutterNotObservedError(
                    f"the clutter is already in view in the first usable frame ({obs.stamp_s:.3f} s), so its "
                    "entry time t_1 is unknown; start the stream before the clutter reaches the view",
                    reason="already_in_view",
                )
            if obs.in_view:
                run += 1
                if run >= cfg.confirm_frames and seen_clear:
                    index_1 = [i for i, o in enumerate(observations) if o.status != "zero_depth"][-run]
            else:
                run = 0
                seen_clear = True
        if index_1 is not None and obs.past_centre_px is not None and obs.past_centre_px >= 0.0:
            break
    if not observations or intrinsics is None or T_first is None:
        raise ClutterNotObservedError("the frame stream was empty")
    keys = find_key_times(observations, cfg.confirm_frames)
    span = observations[keys.index_1 : keys.index_2 + 1]
    zero_depth = sum(o.status == "zero_depth" for o in observations[: keys.index_2 + 1])
    dropped_to_t2 = dropped_before[keys.index_2]
    if zero_depth:
        logger.warning("%d frame(s) without usable depth up to t_2", zero_depth)
    h_px = float(intrinsics.height_px)
    alpha_rad = intrinsics.fov_y_rad
    v_eq2 = speed_eq2(
        keys.d_1_m, keys.d_2_m, keys.dh_1_px, keys.dh_2_px, h_px, alpha_rad, keys.t_1_s, keys.t_2_s
    )
    common: dict[str, Any] = {
        "t_1_s": keys.t_1_s,
        "t_2_s": keys.t_2_s,
        "d_1_m": keys.d_1_m,
        "d_2_m": keys.d_2_m,
        "dh_1_px": keys.dh_1_px,
        "dh_2_px": keys.dh_2_px,
        "dropped_frames": dropped_to_t2,
        "zero_depth_frames": zero_depth,
    }
    eq2 = SpeedEstimate(
        speed_m_s=v_eq2,
        std_m_s=_eq2_std_m_s(keys, h_px, alpha_rad),
        p_2_world=leading_point_world(observations[keys.index_2], intrinsics, T_first),
        frames_used=2,
        method="eq2",
        **common,
    )
    fit = speed_least_squares(
        span,
        intrinsics,
        None,
        t_2_s=keys.t_2_s,
        motion_axis_world=cfg.tracker.motion_axis_world,
        robust_scale_m=cfg.robust_scale_m,
        outlier_sigma=cfg.outlier_sigma,
        min_fit_frames=min(cfg.min_fit_frames, max(len(span), 2)),
    )
    ours = SpeedEstimate(
        speed_m_s=fit.speed_m_s,
        std_m_s=fit.std_m_s,
        p_2_world=fit.p_2_world,
        frames_used=fit.frames_used,
        method="least_squares",
        outlier_frames=fit.outlier_frames,
        **common,
    )
    logger.info(
        "speed: eq2 %.3f cm/s, least squares %.3f ± %.3f cm/s over %d frames (t_1 %.3f s, t_2 %.3f s)",
        eq2.speed_cm_s,
        ours.speed_cm_s,
        100 * ours.std_m_s,
        ours.frames_used,
        keys.t_1_s,
        keys.t_2_s,
    )
    return eq2, ours
