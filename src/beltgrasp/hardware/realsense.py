"""The wrist D435 over pyrealsense2, live or played back from a recording, as the pipeline's Camera.

Colour comes at 640 x 480 with depth aligned to it (``rs.align``), the colour stream's intrinsics and the
depth scale are read from the device, and every frame keeps its device timestamp. The device clock is
mapped onto the cell's clock by the smallest (arrival - device stamp) seen so far, so the frame's
``stamp_s`` is its exposure time on the cell's clock to within the transport's jitter.

The pose at exposure comes from ``pose_at(stamp_s)``: the World passes the arm's (the hand is still at
the views, and the arm reports its pose at 500 Hz). A recording written by :mod:`beltgrasp.hardware.
realsense_recording` carries each frame's camera pose beside it (``<recording>.poses.json``), which
then wins, so a recording replays the views it was made at.

A recording is any file ``rs.config.enable_device_from_file`` plays (.db3 from librealsense 2.57 on,
or .bag). It is read frame by frame, so no frame is skipped on a loaded machine, and paced to the cell's
clock, so a frame never arrives before its exposure, as with the camera itself.

:meth:`RealSenseCamera.keep_frames` reads the stream on a thread of its own while the program
computes (the local view's frames during matching and planning), and the next stream delivers them
first. Only that thread reads the device until the stream or a capture takes over.
"""

from __future__ import annotations

import datetime
import json
import logging
import math
import threading
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError, InputDataError, MissingDependencyError, ServiceUnavailableError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.interfaces import Clock, RGBDFrame, check_keep_frames

log = logging.getLogger(__name__)

POSES_SUFFIX = ".poses.json"
"""A recording's camera poses live at ``<recording><POSES_SUFFIX>``."""

# Depth and colour of one exposure carry the same device stamp (ms) on a D435 with its streams synced, and
# in our recordings; a pair further apart than this is not one exposure.
_PAIR_TOLERANCE_MS = 1.0

_PLAYBACK_RESTARTS = 4
"""How many times a recording that gave no frame at all is started again before it counts as empty."""


@dataclass(frozen=True)
class RealSenseConfig:
    """The wrist camera.

    Attributes:
        serial: the device's serial number, or "" for the first one found.
        recording: a recording to play instead of a live device, or "".
        width_px, height_px, fps: the colour and depth streams (the D435 gives 640 x 480 at 30).
        frame_timeout_s: how long to wait for a frame before calling the camera lost.
        T_flange_camera: hand-eye calibration, the optical frame in the flange frame (``beltgrasp
            calibrate hand-eye`` writes it). The default is the twin's mount (75 mm off the flange's
            axis, 125 mm out, axes the flange's), not a calibration.
    """

    serial: str = ""
    recording: str = ""
    width_px: int = 640
    height_px: int = 480
    fps: int = 30
    frame_timeout_s: float = 1.0
    T_flange_camera: PoseConfig = field(default_factory=lambda: PoseConfig(xyz_m=(0.075, 0.0, 0.125)))

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0 or self.fps <= 0:
            raise ConfigError(
                f"RealSenseConfig stream {self.width_px}x{self.height_px} at {self.fps} fps must be positive"
            )
        if not (math.isfinite(self.frame_timeout_s) and self.frame_timeout_s > 0.0):
            raise ConfigError(f"RealSenseConfig.frame_timeout_s must be positive, got {self.frame_timeout_s}")


def import_pyrealsense2() -> Any:
    """pyrealsense2, or a MissingDependencyError that says which extra brings it."""
    try:
        import pyrealsense2 as rs
    except ImportError as exc:
        raise MissingDependencyError(
            "pyrealsense2", "real", "the RealSense camera and its recordings"
        ) from exc
    return rs


PoseSource = Callable[[float], NDArray[np.float64]]
"""``T_world_camera`` at a time on the cell's clock."""


def _play_from_the_start(device: Any) -> None:
    """Make a playback hand out every frame, from the first.

    ``rs.pipeline`` starts a recording in real time, and only then can it be set to non-real-time
    (which waits for the reader instead of dropping frames). Frames played before that can be lost:
    the first of six was missing in about one start in eight (measured). So the playback is paused,
    set to non-real-time and rewound to its start before anything is read (40 starts of 40 then gave
    all six frames). A frame handed out twice this way is skipped by its stamp in ``_next_frame``.
    """
    playback = device.as_playback()
    playback.pause()
    playback.set_real_time(False)
    playback.seek(datetime.timedelta(0))
    playback.resume()


def _intrinsics(profile: Any) -> PinholeIntrinsics:
    i = profile.as_video_stream_profile().get_intrinsics()
    return PinholeIntrinsics(
        width_px=int(i.width), height_px=int(i.height), fx_px=i.fx, fy_px=i.fy, cx_px=i.ppx, cy_px=i.ppy
    )


class RealSenseCamera:
    """A D435 (or a recording of one). Call :meth:`connect` first (the World does); :meth:`close` after.

    Args:
        config: which device or recording, and the streams.
        clock: the cell's clock (frame stamps are put on it; the stream's charges land on its timeline).
        pose_at: ``T_world_camera`` at a time, for frames that do not carry their own pose.
    """

    def __init__(self, config: RealSenseConfig, clock: Clock, pose_at: PoseSource) -> None:
        self.config = config
        self._clock = clock
        self._pose_at = pose_at
        self._pipeline: Any = None
        self._rs_config: Any = None
        self._align: Any = None
        self._depth_scale = 0.0
        self._intrinsics: PinholeIntrinsics | None = None
        self._offset_s = math.inf
        self._last_device_ms = -math.inf
        self._poses: dict[int, NDArray[np.float64]] = {}
        self._T_flange_camera = config.T_flange_camera.matrix()
        self._keeper: _Keeper | None = None

    # -- lifecycle --------------------------------------------------------------------------------
    def connect(self) -> None:
        """Start the streams (or the recording).

        Raises:
            ServiceUnavailableError: no device (or not the one named) is attached, or it will not stream.
            InputDataError: the recording is missing or does not have colour and depth.
        """
        rs = import_pyrealsense2()
        c = self.config
        cfg = rs.config()
        if c.recording:
            path = Path(c.recording)
            if not path.is_file():
                raise InputDataError(f"no recording at {path}: give [real.camera] recording an existing file")
            cfg.enable_device_from_file(str(path), repeat_playback=False)
            self._poses = _read_poses(path)
        else:
            if c.serial:
                cfg.enable_device(c.serial)
            cfg.enable_stream(rs.stream.depth, c.width_px, c.height_px, rs.format.z16, c.fps)
            cfg.enable_stream(rs.stream.color, c.width_px, c.height_px, rs.format.rgb8, c.fps)
        pipeline = rs.pipeline()
        try:
            profile = pipeline.start(cfg)
        except RuntimeError as exc:
            what = (
                f"the recording {c.recording}" if c.recording else f"RealSense {c.serial or '(first found)'}"
            )
            raise ServiceUnavailableError(
                f"{what} will not stream colour and depth ({exc}); is it plugged into USB 3 and free?"
            ) from exc
        device = profile.get_device()
        if c.recording:
            _play_from_the_start(device)
        try:
            color = profile.get_stream(rs.stream.color)
            depth = profile.get_stream(rs.stream.depth)
        except RuntimeError as exc:
            pipeline.stop()
            raise InputDataError(
                f"{c.recording or 'the device'} lacks a colour or a depth stream: {exc}"
            ) from exc
        self._intrinsics = _intrinsics(color)
        self._depth_scale = float(device.first_depth_sensor().get_depth_scale())
        # Align depth to colour unless it already is (our recordings write it aligned).
        if _intrinsics(depth) != self._intrinsics or _has_offset(depth, color):
            self._align = rs.align(rs.stream.color)
        self._pipeline = pipeline
        self._rs_config = cfg
        log.info(
            "camera %s: %dx%d, fx %.1f px, depth scale %.6f m%s",
            c.recording or c.serial or "RealSense",
            self._intrinsics.width_px,
            self._intrinsics.height_px,
            self._intrinsics.fx_px,
            self._depth_scale,
            ", depth aligned to colour" if self._align is not None else "",
        )

    def close(self) -> None:
        """Stop the streams."""
        self._stop_keeping()
        if self._pipeline is not None:
            try:
                self._pipeline.stop()
            finally:
                self._pipeline = None

    # -- the Camera protocol ----------------------------------------------------------------------
    @property
    def intrinsics(self) -> PinholeIntrinsics:
        """The colour stream's intrinsics, as the device reports them."""
        if self._intrinsics is None:
            raise ServiceUnavailableError("the camera is not connected: call connect() first")
        return self._intrinsics

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        """The hand-eye calibration."""
        return self._T_flange_camera.copy()

    @property
    def depth_scale_m(self) -> float:
        """Metres per depth count, from the device."""
        return self._depth_scale

    def capture(self) -> RGBDFrame:
        """The next exposure of colour and depth.

        Raises:
            ServiceUnavailableError: no frame came within ``frame_timeout_s`` (or the recording ended).
        """
        if self._stop_keeping() is not None:
            log.warning("a capture ends the keeping of frames: the frames kept are dropped")
        start = self._clock.now_s()
        frame = self._next_frame()
        self._record("sense:capture", start)
        return frame

    def keep_frames(self, fps: float, from_s: float, for_s: float, max_frames: int = 600) -> None:
        """Read frames at up to ``fps`` on a thread from now, keep those exposed from ``from_s`` for
        ``for_s`` (the oldest go past ``max_frames``); the next :meth:`stream` delivers them first.

        Raises:
            ServiceUnavailableError: the camera is not connected.
        """
        check_keep_frames(fps, for_s, max_frames)
        if self._pipeline is None:
            raise ServiceUnavailableError("the camera is not connected: call connect() first")
        self._stop_keeping()
        keeper = _Keeper(1.0 / fps, from_s, from_s + for_s, deque(maxlen=max_frames))
        keeper.thread = threading.Thread(
            target=self._keep, args=(keeper,), name="beltgrasp-realsense-keep", daemon=True
        )
        self._keeper = keeper
        keeper.thread.start()

    def _keep(self, keeper: _Keeper) -> None:
        try:
            while not keeper.stop.is_set() and self._clock.now_s() < keeper.until_s:
                frame = self._next_frame()
                assert frame.device_stamp_s is not None
                if frame.stamp_s < keeper.from_s or self._too_soon(
                    frame, keeper.last_device_s, keeper.period_s
                ):
                    continue
                keeper.last_device_s = frame.device_stamp_s
                keeper.frames.append(frame)
        except ServiceUnavailableError as exc:  # the stream that follows meets it again, and says so
            log.warning("the camera stopped delivering while frames were kept: %s", exc)

    def _stop_keeping(self) -> _Keeper | None:
        """Stop the keeping thread (it finishes the frame it waits for); returns what it kept."""
        keeper, self._keeper = self._keeper, None
        if keeper is not None and keeper.thread is not None:
            keeper.stop.set()
            keeper.thread.join(self.config.frame_timeout_s + 1.0)
            if keeper.thread.is_alive():
                raise ServiceUnavailableError(
                    f"the camera's reader thread did not stop within {self.config.frame_timeout_s + 1.0} s"
                )
        return keeper

    def stream(self, duration_s: float, fps: float) -> Iterator[RGBDFrame]:
        """Frames for ``duration_s`` at up to ``fps`` (fewer if the device's rate is lower); the
        frames kept since :meth:`keep_frames` first."""
        end_s = self._clock.now_s() + duration_s
        period = 1.0 / fps
        last = -math.inf
        keeper = self._keeper
        if keeper is not None:
            log.info("the stream starts on the frames kept since %.3f s", keeper.from_s)
            # The reader thread goes on while the kept frames are taken, as the twin's buffer fills
            # while they are processed; once they are all taken it is stopped, and what it read
            # meanwhile comes next.
            try:
                for stopped in (False, True):
                    if stopped:
                        self._stop_keeping()
                    while keeper.frames:
                        frame = keeper.frames.popleft()
                        assert frame.device_stamp_s is not None
                        last = frame.device_stamp_s
                        yield frame
            finally:  # the consumer may stop early (at t_2): the reader stops with it
                self._stop_keeping()
        while self._clock.now_s() < end_s:
            start = self._clock.now_s()
            frame = self._next_frame()
            assert frame.device_stamp_s is not None
            if self._too_soon(frame, last, period):
                continue
            last = frame.device_stamp_s
            self._record("sense:stream", start)
            yield frame

    def _too_soon(self, frame: RGBDFrame, last_device_s: float, period_s: float) -> bool:
        """Whether ``frame`` came sooner than ``period_s`` after the one taken at ``last_device_s``:
        the device streams faster than asked, and frames are skipped to keep the period."""
        assert frame.device_stamp_s is not None
        return frame.device_stamp_s - last_device_s < period_s - 0.25 / self.config.fps

    def _record(self, stage: str, start_s: float) -> None:
        record = getattr(self._clock, "record", None)
        if record is not None:
            record(stage, start_s, self._clock.now_s() - start_s, "sense")

    def _next_frame(self) -> RGBDFrame:
        if self._pipeline is None:
            raise ServiceUnavailableError("the camera is not connected: call connect() first")
        timeout_ms = round(self.config.frame_timeout_s * 1000)
        restarts = 0
        while True:
            try:
                frames = self._pipeline.wait_for_frames(timeout_ms)
            except RuntimeError as exc:
                if (
                    self.config.recording
                    and self._last_device_ms == -math.inf
                    and restarts < _PLAYBACK_RESTARTS
                ):
                    # A recording of one or two frames can still come out empty (about one start in
                    # seven, measured) after the rewind in _play_from_the_start: play it again.
                    restarts += 1
                    self._pipeline.stop()
                    _play_from_the_start(self._pipeline.start(self._rs_config).get_device())
                    continue
                source = (
                    f"the recording {self.config.recording} has no more frames"
                    if self.config.recording
                    else (f"the camera sent no frame within {self.config.frame_timeout_s} s")
                )
                raise ServiceUnavailableError(f"{source} ({exc})") from exc
            depth, color = frames.get_depth_frame(), frames.get_color_frame()
            if not depth or not color:
                continue
            device_ms = float(color.get_timestamp())
            # A frameset whose two frames are not one exposure, or one seen before (a recording's
            # sync can hand a frame out twice), is skipped.
            if (
                abs(float(depth.get_timestamp()) - device_ms) > _PAIR_TOLERANCE_MS
                or device_ms <= self._last_device_ms
            ):
                continue
            self._last_device_ms = device_ms
            if self._align is not None:
                frames = self._align.process(frames)
                depth, color = frames.get_depth_frame(), frames.get_color_frame()
            return self._frame(depth, color, device_ms)

    def _frame(self, depth: Any, color: Any, device_ms: float) -> RGBDFrame:
        arrival = self._clock.now_s()
        # Live: the smallest latency seen is the best estimate of the clocks' offset. A recording plays
        # as fast as it is read, so its offset is fixed at its first frame (it keeps its own spacing).
        if not (self.config.recording and math.isfinite(self._offset_s)):
            self._offset_s = min(self._offset_s, arrival - device_ms / 1000.0)
        stamp = device_ms / 1000.0 + self._offset_s
        if self.config.recording and stamp > arrival:
            # A recording reads faster than it was taken: it is paced like the camera it stands for,
            # so no frame arrives before its own exposure.
            self._clock.wait_until(stamp, "sense:playback")
        rgb = np.array(color.get_data(), dtype=np.uint8, copy=True)
        depth_m = np.asarray(depth.get_data(), dtype=np.uint16).astype(np.float32) * np.float32(
            self._depth_scale
        )
        pose = self._poses.get(round(device_ms * 1000))
        T_world_camera = pose if pose is not None else self._pose_at(stamp)
        return RGBDFrame(
            rgb=rgb,
            depth_m=depth_m,
            T_world_camera=np.asarray(T_world_camera, dtype=float),
            intrinsics=self.intrinsics,
            stamp_s=stamp,
            device_stamp_s=device_ms / 1000.0,
        )


@dataclass
class _Keeper:
    """The reader thread of :meth:`RealSenseCamera.keep_frames` and what it kept."""

    period_s: float
    from_s: float
    until_s: float
    frames: deque[RGBDFrame]
    last_device_s: float = -math.inf
    stop: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None


def _has_offset(depth: Any, color: Any) -> bool:
    e = depth.get_extrinsics_to(color)
    return bool(
        np.linalg.norm(e.translation) > 1e-6
        or np.abs(np.asarray(e.rotation) - np.eye(3).ravel()).max() > 1e-6
    )


def _read_poses(recording: Path) -> dict[int, NDArray[np.float64]]:
    """Camera poses written beside a recording, keyed by device stamp in microseconds (none: empty)."""
    path = recording.with_name(recording.name + POSES_SUFFIX)
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
        return {int(k): np.asarray(v, dtype=float).reshape(4, 4) for k, v in data["T_world_camera"].items()}
    except (ValueError, KeyError, TypeError) as exc:
        raise InputDataError(
            f"{path} is not a poses file of beltgrasp's ({exc}); move it aside or fix it"
        ) from exc
