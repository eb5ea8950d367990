"""The real cell's World on local stand-ins: the task cycle's error paths end clearly, the arm stopped."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pyrealsense2")
pytest.importorskip("pymodbus")

from cell_standins import real_settings, standin_cell, twin_view_frames
from robotiq_standin import RobotiqStandIn
from ur_rtde_standin import ControllerState, connector

from beltgrasp.errors import ServiceUnavailableError
from beltgrasp.experiments.real_cell import open_real_world
from beltgrasp.hardware.realsense_recording import write_recording
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects import open_database
from beltgrasp.perception.geometric_segmenter import GeometricSegmenter
from beltgrasp.perception.segmentation import Detection
from beltgrasp.pipeline import plan_cycle, run_task_cycle
from beltgrasp.robot.trajectory import plan_point_to_point


@pytest.fixture(scope="module")
def one_frame(tmp_path_factory):
    """A recording of one global view of P2-C3-A3 (three objects apart on the belt)."""
    path = tmp_path_factory.mktemp("cell") / "one.db3"
    write_recording(path, twin_view_frames("P2-C3-A3", 1))
    return path


def test_a_camera_that_stops_sending_frames_ends_the_cycle_with_the_arm_stopped(one_frame):
    """The front runs on the one frame; the local view's stream then gets none: a clear error, arm still."""
    with standin_cell(one_frame) as cell:
        world = cell.world
        result = run_task_cycle(world, GeometricSegmenter(world.cell.belt), open_database("builtin"), 1)
        assert result.plan is not None, "the front of the cycle ran on the recorded frame"
        assert result.error is not None and "ServiceUnavailableError" in result.error
        assert "no more frames" in result.error
        assert not world.arm.is_moving()
        assert cell.controller.stopj_calls >= 1, "the cycle stopped the arm on its way out"
        assert len(cell.controller.servo_targets) > 50, "the arm really moved to the views first"


class _DropsTheGripperMidMotion:
    """A segmenter that sets the arm moving, then talks to a gripper whose socket has dropped."""

    def __init__(self, cell) -> None:
        self.cell = cell

    def segment(self, frame: RGBDFrame) -> list[Detection]:
        arm = self.cell.world.arm
        q = arm.joint_positions()
        arm.start(plan_point_to_point(q, q + np.array([0.3, 0, 0, 0, 0, 0]), arm.limits.scaled(0.2)))
        self.cell.gripper.fail_after(0, "drop")
        self.cell.world.gripper.open()
        raise AssertionError("the dropped socket should have raised")


def test_a_dropped_gripper_socket_is_a_clear_error_with_the_arm_stopped(one_frame):
    with standin_cell(one_frame) as cell:
        result = plan_cycle(cell.world, _DropsTheGripperMidMotion(cell), open_database("builtin"))
        assert result.error is not None and "RobotiqError" in result.error
        assert not cell.world.arm.is_moving()
        assert cell.controller.stopj_calls >= 1


def test_a_protective_stop_on_the_way_to_the_view_is_a_clear_error(one_frame):
    with standin_cell(one_frame) as cell:
        cell.controller.protective_stop_after = 10
        result = plan_cycle(cell.world, GeometricSegmenter(cell.world.cell.belt), open_database("builtin"))
        assert (
            result.error is not None
            and "ArmStoppedError" in result.error
            and "protective stop" in result.error
        )
        assert not cell.world.arm.is_moving() and cell.world.arm.fault is not None
        assert result.observation is None, "nothing ran after the stop"


def test_a_device_that_will_not_connect_closes_the_others(one_frame):
    controller = ControllerState(q=np.zeros(6))
    with RobotiqStandIn() as gripper:
        port = gripper.port
    # The gripper's port is closed now: connecting to it fails after the camera and the arm are up.
    settings = real_settings(one_frame, port, 1, belt={"kind": "fixed"})
    world = open_real_world(settings, dry_run=False, ur_connector=connector(controller))
    with pytest.raises(ServiceUnavailableError, match="Robotiq"):
        world.connect()
    assert not controller.connected, "the arm was disconnected again"
    assert controller.stopj_calls >= 1, "and stopped first"
    with pytest.raises(ServiceUnavailableError, match="not connected"):
        world.camera.capture()
