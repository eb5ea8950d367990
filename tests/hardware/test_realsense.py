"""The D435 adapter on a recording: frames rendered in the twin, written by librealsense, played back."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from beltgrasp.errors import InputDataError, ServiceUnavailableError
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.hardware.realsense import RealSenseCamera, RealSenseConfig
from beltgrasp.hardware.wall_clock import WallClock
from beltgrasp.interfaces import Camera, RGBDFrame

pytest.importorskip("pyrealsense2")
from cell_standins import twin_view_frames

from beltgrasp.hardware.realsense_recording import write_recording


@pytest.fixture(scope="module")
def twin_frames() -> list[RGBDFrame]:
    """Six frames of a clutter on the running belt, from the twin's wrist camera at the global view."""
    return twin_view_frames("P1-C2-A1", 6)


def play(path: Path, **config) -> RealSenseCamera:
    camera = RealSenseCamera(RealSenseConfig(recording=str(path), **config), WallClock(), pose_at=_no_pose)
    camera.connect()
    return camera


def _no_pose(stamp_s: float) -> np.ndarray:
    raise AssertionError("a recording with poses must not ask the arm")


def test_a_recording_plays_back_the_frames_it_was_written_from(tmp_path, twin_frames):
    path = tmp_path / "view.db3"
    assert write_recording(path, twin_frames) == len(twin_frames) >= 5
    camera = play(path, T_flange_camera=PoseConfig(xyz_m=(0.07, 0.01, 0.12)))
    assert isinstance(camera, Camera)
    k, k0 = camera.intrinsics, twin_frames[0].intrinsics
    assert (k.width_px, k.height_px) == (k0.width_px, k0.height_px)
    for name in ("fx_px", "fy_px", "cx_px", "cy_px"):  # librealsense keeps them in float32
        assert getattr(k, name) == pytest.approx(getattr(k0, name), rel=1e-6)
    assert camera.depth_scale_m == pytest.approx(0.001, rel=1e-6)
    np.testing.assert_allclose(camera.T_flange_camera[:3, 3], (0.07, 0.01, 0.12))
    got = [camera.capture() for _ in twin_frames]
    for sent, back in zip(twin_frames, got, strict=True):
        np.testing.assert_array_equal(back.rgb, sent.rgb)
        has = sent.depth_m > 0
        np.testing.assert_array_equal(back.depth_m > 0, has)
        assert np.abs(back.depth_m[has] - sent.depth_m[has]).max() <= 0.0005 + 1e-6  # 1 mm counts
        np.testing.assert_allclose(back.T_world_camera, sent.T_world_camera, atol=1e-12)
        assert back.device_stamp_s == pytest.approx(sent.stamp_s, abs=1e-6)
        assert type(back) is RGBDFrame  # a camera's frame: no simulator answers in it
    # The device clock maps onto the cell's: stamps keep their spacing.
    np.testing.assert_allclose(
        np.diff([f.stamp_s for f in got]), np.diff([f.stamp_s for f in twin_frames]), atol=1e-6
    )
    with pytest.raises(ServiceUnavailableError, match="no more frames"):
        camera.capture()
    camera.close()


def test_a_stream_of_a_recording_charges_the_timeline(tmp_path, twin_frames):
    path = tmp_path / "view.db3"
    write_recording(path, twin_frames)
    camera = play(path)
    frames = []
    with pytest.raises(ServiceUnavailableError):
        for frame in camera.stream(10.0, 30.0):  # longer than the recording: it ends with a clear error
            frames.append(frame)
    assert len(frames) == len(twin_frames)
    camera.close()


def _keeping(tmp_path: Path, frames: list[RGBDFrame]) -> tuple[RealSenseCamera, WallClock]:
    """A camera playing a recording of ``frames``, keeping its frames from now on."""
    path = tmp_path / "view.db3"
    write_recording(path, frames)
    clock = WallClock()
    camera = RealSenseCamera(RealSenseConfig(recording=str(path)), clock, pose_at=_no_pose)
    camera.connect()
    camera.keep_frames(30.0, from_s=clock.now_s(), for_s=10.0)
    return camera, clock


def test_frames_kept_while_the_program_computes_come_first_in_the_next_stream(tmp_path, twin_frames):
    """The reader thread of keep_frames takes the recording's frames while the caller is busy; the
    stream then delivers every one of them once, in order, and none is read again live."""
    camera, clock = _keeping(tmp_path, twin_frames)
    time.sleep(1.0)  # busy elsewhere: the recording (0.2 s) plays out into the buffer meanwhile
    frames = []
    with pytest.raises(ServiceUnavailableError, match="no more frames"):
        for frame in camera.stream(10.0, 30.0):
            frames.append(frame)
    assert len(frames) == len(twin_frames)
    for sent, back in zip(twin_frames, frames, strict=True):
        np.testing.assert_array_equal(back.rgb, sent.rgb)
    assert np.all(np.diff([f.stamp_s for f in frames]) > 0.0)
    # They were read while the caller slept, not when it asked: the live stream charged none.
    assert not any(e.stage == "sense:stream" for e in clock.timeline)
    camera.close()


def test_a_consumer_that_stops_early_stops_the_reader(tmp_path, twin_frames):
    camera, clock = _keeping(tmp_path, twin_frames)
    stream = camera.stream(10.0, 30.0)
    first = next(stream)
    stream.close()
    assert not any(t.name == "beltgrasp-realsense-keep" for t in threading.enumerate())
    later = camera.capture()  # the device is the caller's again
    assert later.device_stamp_s > first.device_stamp_s  # type: ignore[operator]
    with pytest.raises(ValueError, match="fps > 0"):
        camera.keep_frames(0.0, clock.now_s(), 1.0)
    camera.close()


def test_bad_recordings_are_clear(tmp_path, twin_frames):
    with pytest.raises(InputDataError, match="no recording"):
        play(tmp_path / "missing.db3")
    path = tmp_path / "view.db3"
    write_recording(path, twin_frames[:2])
    (tmp_path / "view.db3.poses.json").write_text("{not json")
    with pytest.raises(InputDataError, match="poses file"):
        play(path)
    with pytest.raises(InputDataError, match="no frames"):
        write_recording(tmp_path / "empty.db3", [])
    with pytest.raises(InputDataError, match="does not follow"):
        write_recording(tmp_path / "back.db3", [twin_frames[1], twin_frames[0]])


def test_a_recording_without_poses_asks_the_arm(tmp_path, twin_frames):
    path = tmp_path / "view.db3"
    write_recording(path, twin_frames[:2])
    (tmp_path / "view.db3.poses.json").unlink()
    asked = []

    def pose_at(stamp_s: float) -> np.ndarray:
        asked.append(stamp_s)
        return np.eye(4)

    camera = RealSenseCamera(RealSenseConfig(recording=str(path)), WallClock(), pose_at=pose_at)
    camera.connect()
    frame = camera.capture()
    assert asked == [frame.stamp_s] and np.array_equal(frame.T_world_camera, np.eye(4))
    camera.close()
