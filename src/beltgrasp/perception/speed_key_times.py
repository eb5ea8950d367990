"""The key times of local detection (step 4 of the method), read from the clutter tracker's observations.

``t_1`` (the clutter enters the top-down view) and ``t_2`` (its leading edge reaches the horizontal
centreline, HC) with the depths and pixel offsets eq. 2 needs (:func:`find_key_times`), and the world
position of an observation's leading point, back-projected through the pinhole model
(:func:`leading_point_world`), which both estimators use.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.perception.speed_types import ClutterNotObservedError, KeyTimes
from beltgrasp.perception.tracking import TrackObservation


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


def find_key_times(
    observations: Sequence[TrackObservation], confirm_frames: int = 2, without_entry: bool = False
) -> KeyTimes:
    """The key frames ``t_1`` and ``t_2`` in a tracked sequence (frames with status "zero_depth" skipped).

    ``t_1`` is the first frame of the first run of ``confirm_frames`` usable frames with the clutter in
    view; ``t_2`` is the first frame from then on whose leading edge is at or past HC (``Δh_2 ≥ 0``:
    the leading row covers the centreline within half a pixel).

    Args:
        observations: the tracker's observations, in time order.
        confirm_frames: consecutive in-view frames that confirm the entry.
        without_entry: accept a clutter in view from the first usable frame (``entry_seen`` False,
            ``t_1`` that frame) instead of raising.

    Raises:
        ClutterNotObservedError: if the clutter is in view from the first usable frame (its entry was
            not seen) and ``without_entry`` is False, never enters, or never reaches the centreline.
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
    entry_seen = index_1 != usable[0]
    if not entry_seen and not without_entry:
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
        entry_seen=entry_seen,
    )
