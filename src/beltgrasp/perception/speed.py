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

Failure policy: if the clutter is already in view in the first usable frame, our estimator fits from
that frame (``SpeedConfig.fit_without_entry``, the default; eq. 2 then has no value and the estimates say
``entry_seen`` False); with that off, or with fewer than ``min_fit_frames`` frames before HC, or if the
clutter never enters the view or never reaches HC, :func:`estimate_speed` raises
:class:`~beltgrasp.perception.speed_types.ClutterNotObservedError` (an
:class:`~beltgrasp.errors.InputDataError`) saying which. Dropped frames (timestamp gaps) and frames
without depth are skipped, logged as warnings and counted in the estimates.

Step 4 of the method (local detection). This module runs the stage over a stream
(:func:`estimate_speed`); eq. 2 is in :mod:`~beltgrasp.perception.speed_eq2`, the least-squares fit in
:mod:`~beltgrasp.perception.speed_fit`, the key times and the leading point in
:mod:`~beltgrasp.perception.speed_key_times`, the settings and results in
:mod:`~beltgrasp.perception.speed_types`.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.perception.speed_eq2 import _eq2_std_m_s, speed_eq2
from beltgrasp.perception.speed_fit import speed_least_squares
from beltgrasp.perception.speed_key_times import find_key_times, leading_point_world
from beltgrasp.perception.speed_types import ClutterNotObservedError, SpeedConfig, SpeedEstimate
from beltgrasp.perception.tracking import ClutterTracker, TrackObservation

logger = logging.getLogger(__name__)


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
                if cfg.fit_without_entry:
                    seen_clear = True  # fit from this frame; eq. 2 will be unavailable
                    logger.warning(
                        "the clutter is already in view at %.3f s: its entry was not seen", obs.stamp_s
                    )
                else:
                    raise ClutterNotObservedError(
                        f"the clutter is already in view in the first usable frame ({obs.stamp_s:.3f} s), so "
                        "its entry time t_1 is unknown; start the stream before the clutter reaches the view",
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
    keys = find_key_times(observations, cfg.confirm_frames, without_entry=cfg.fit_without_entry)
    span = observations[keys.index_1 : keys.index_2 + 1]
    if not keys.entry_seen and sum(o.status != "zero_depth" for o in span) < cfg.min_fit_frames:
        raise ClutterNotObservedError(
            f"the clutter was already in view at {keys.t_1_s:.3f} s and reached the horizontal centreline "
            f"at {keys.t_2_s:.3f} s, fewer than {cfg.min_fit_frames} frames to fit; start the stream "
            "before the clutter reaches the view",
            reason="already_in_view",
        )
    zero_depth = sum(o.status == "zero_depth" for o in observations[: keys.index_2 + 1])
    dropped_to_t2 = dropped_before[keys.index_2]
    if zero_depth:
        logger.warning("%d frame(s) without usable depth up to t_2", zero_depth)
    h_px = float(intrinsics.height_px)
    alpha_rad = intrinsics.fov_y_rad
    # Eq. 2 counts the time from the entry: without the entry it has no value.
    v_eq2 = (
        speed_eq2(keys.d_1_m, keys.d_2_m, keys.dh_1_px, keys.dh_2_px, h_px, alpha_rad, keys.t_1_s, keys.t_2_s)
        if keys.entry_seen
        else math.nan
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
        "entry_seen": keys.entry_seen,
    }
    eq2 = SpeedEstimate(
        speed_m_s=v_eq2,
        std_m_s=_eq2_std_m_s(keys, h_px, alpha_rad) if keys.entry_seen else math.nan,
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
