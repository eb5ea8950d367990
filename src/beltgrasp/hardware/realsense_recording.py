"""Write RGB-D frames to a RealSense recording, which :class:`.realsense.RealSenseCamera` plays back.

librealsense's own recorder writes the file: the frames go through a software device (``rs.software_device``)
with a colour and a depth stream of the frames' intrinsics, depth aligned to colour, and ``rs.recorder``
records what the device sends. The camera pose of each frame goes beside it, to ``<path>.poses.json``.

Uses: a dry run of the real cell's pipeline on frames rendered in the twin (the tests do this), and keeping
what a cell saw (a cell's own frames with the arm's poses).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.errors import InputDataError
from beltgrasp.hardware.realsense import POSES_SUFFIX, import_pyrealsense2
from beltgrasp.interfaces import RGBDFrame

DEPTH_SCALE_M = 0.001
"""Depth counts of 1 mm, as the D435's default."""


def _stream(rs: Any, sensor: Any, kind: Any, fmt: Any, bpp: int, uid: int, frame: RGBDFrame, fps: int) -> Any:
    k = frame.intrinsics
    intr = rs.intrinsics()
    intr.width, intr.height = k.width_px, k.height_px
    intr.fx, intr.fy, intr.ppx, intr.ppy = k.fx_px, k.fy_px, k.cx_px, k.cy_px
    intr.model = rs.distortion.none
    intr.coeffs = [0.0] * 5
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid = kind, 0, uid
    vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = k.width_px, k.height_px, fps, bpp, fmt
    vs.intrinsics = intr
    return sensor.add_video_stream(vs)


def write_recording(path: str | Path, frames: Iterable[RGBDFrame], fps: int = 30) -> int:
    """Record ``frames`` (colour, depth in metres, pose, stamp) to ``path``; returns how many were written.

    Depth is stored in 1 mm counts (the D435's default scale), so it comes back quantised to 1 mm.

    Raises:
        InputDataError: no frames, or frames of different sizes, or stamps that do not increase.
    """
    rs = import_pyrealsense2()
    frames = list(frames)
    if not frames:
        raise InputDataError("no frames to record")
    first = frames[0]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    device = rs.software_device()
    depth_sensor = device.add_sensor("Depth")
    color_sensor = device.add_sensor("Color")
    depth_profile = _stream(rs, depth_sensor, rs.stream.depth, rs.format.z16, 2, 0, first, fps)
    color_profile = _stream(rs, color_sensor, rs.stream.color, rs.format.rgb8, 3, 1, first, fps)
    depth_sensor.add_read_only_option(rs.option.depth_units, DEPTH_SCALE_M)
    aligned = rs.extrinsics()  # depth is aligned to colour: no offset (a default one is all zeros)
    aligned.rotation = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    aligned.translation = [0.0, 0.0, 0.0]
    depth_profile.register_extrinsics_to(color_profile, aligned)
    device.create_matcher(rs.matchers.default)
    recorder = rs.recorder(str(path), device)
    sync = rs.syncer()
    depth_sensor.open(depth_profile)
    color_sensor.open(color_profile)
    depth_sensor.start(sync)
    color_sensor.start(sync)
    poses: dict[str, list[list[float]]] = {}
    last_ms = -np.inf
    try:
        for number, frame in enumerate(frames):
            if frame.rgb.shape[:2] != first.rgb.shape[:2] or frame.depth_m.shape != first.depth_m.shape:
                raise InputDataError(
                    f"frame {number} is {frame.rgb.shape[:2]}, the first {first.rgb.shape[:2]}"
                )
            stamp_ms = (frame.device_stamp_s if frame.device_stamp_s is not None else frame.stamp_s) * 1000.0
            if stamp_ms <= last_ms:
                raise InputDataError(f"frame {number}'s stamp {stamp_ms} ms does not follow {last_ms} ms")
            last_ms = stamp_ms
            counts = np.clip(np.round(np.nan_to_num(frame.depth_m) / DEPTH_SCALE_M), 0, 65535).astype(
                np.uint16
            )
            rgb = np.ascontiguousarray(frame.rgb, dtype=np.uint8)
            for sensor, profile, pixels, bpp in (
                (depth_sensor, depth_profile, counts, 2),
                (color_sensor, color_profile, rgb, 3),
            ):
                f = rs.software_video_frame()
                f.pixels = pixels
                f.stride = pixels.shape[1] * bpp
                f.bpp = bpp
                f.timestamp = stamp_ms
                f.domain = rs.timestamp_domain.hardware_clock
                f.frame_number = number
                f.profile = profile.as_video_stream_profile()
                if bpp == 2:
                    f.depth_units = DEPTH_SCALE_M
                sensor.on_video_frame(f)
            sync.wait_for_frames(1000)
            poses[str(round(stamp_ms * 1000))] = np.asarray(frame.T_world_camera, dtype=float).tolist()
    finally:
        for sensor in (depth_sensor, color_sensor):
            sensor.stop()
            sensor.close()
        del recorder  # the file is complete once the recorder is released
    path.with_name(path.name + POSES_SUFFIX).write_text(json.dumps({"T_world_camera": poses}))
    return len(frames)
