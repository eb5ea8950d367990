"""One set of tests every World passes: the twin, and the real cell's World on local stand-ins.

The real cell here is :class:`~beltgrasp.hardware.cell_world.RealWorld` with its real adapters, talking to
a ur_rtde stand-in (the one thing that cannot be the real library's peer: no UR controller is reachable),
the Robotiq URCap stand-in over TCP, pymodbus's own server as the belt drive, and a RealSense recording of
frames rendered in the twin, played by librealsense.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from beltgrasp.cell import Cell
from beltgrasp.interfaces import Arm, Belt, Camera, Clock, Gripper, World
from beltgrasp.robot.trajectory import plan_point_to_point

WORLDS = ("sim", "real")


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    pytest.importorskip("pyrealsense2")
    pytest.importorskip("pymodbus")
    from cell_standins import twin_view_frames

    from beltgrasp.hardware.realsense_recording import write_recording

    path = tmp_path_factory.mktemp("conformance") / "view.db3"
    write_recording(path, twin_view_frames("P1-C1-A1", 12))
    return path


@pytest.fixture(params=WORLDS)
def world(request) -> Iterator[World]:
    if request.param == "sim":
        from beltgrasp.experiments.episode import episode_world
        from beltgrasp.experiments.settings import Settings
        from beltgrasp.objects import open_database

        settings = Settings().with_overrides({"episode": {"record_video": False}})
        with episode_world("P1-C1-A1", 5.5, open_database("builtin"), settings) as scene:
            yield scene.world
    else:
        from cell_standins import standin_cell

        with standin_cell(request.getfixturevalue("recording")) as cell:
            yield cell.world


def small_move(arm: Arm, dq0: float = 0.15, speed_fraction: float = 0.5):
    q0 = arm.joint_positions()
    return plan_point_to_point(q0, q0 + np.array([dq0, 0, 0, 0, 0, 0]), arm.limits.scaled(speed_fraction))


def test_it_is_a_world(world):
    assert isinstance(world, World)
    assert isinstance(world.cell, Cell)
    for part, protocol in (
        (world.camera, Camera),
        (world.arm, Arm),
        (world.gripper, Gripper),
        (world.belt, Belt),
        (world.clock, Clock),
    ):
        assert isinstance(part, protocol), f"{type(part).__name__} is not a {protocol.__name__}"
    # The arm's own kinematics: where it says its base is, and its flange where its joints put it.
    np.testing.assert_allclose(world.arm.kinematics.T_world_base, world.arm.T_world_base, atol=1e-12)
    kin, q = world.arm.kinematics, world.arm.joint_positions()
    T_tcp = kin.tcp_pose(q)
    q_ik = kin.ik_nearest(T_tcp, q)  # at a wrist singularity it may be another configuration
    assert q_ik is not None
    np.testing.assert_allclose(kin.tcp_pose(q_ik), T_tcp, atol=1e-6)


def test_the_clock_runs_and_records(world):
    clock = world.clock
    t0 = clock.now_s()
    with clock.compute("conformance:compute"):
        sum(i * i for i in range(20000))
    clock.wait(0.05, "conformance:wait")
    assert clock.now_s() >= t0 + 0.05 - 1e-9
    clock.wait_until(t0, "conformance:past")  # in the past: no time passes, nothing breaks
    stages = [e.stage for e in clock.timeline]
    assert "conformance:compute" in stages and "conformance:wait" in stages
    kinds = {e.stage: e.kind for e in clock.timeline}
    assert kinds["conformance:compute"] == "compute" and kinds["conformance:wait"] == "wait"


def test_a_motion_ends_where_it_was_planned(world):
    arm = world.arm
    traj = small_move(arm)
    t0 = world.clock.now_s()
    arm.move(traj, "motion:conformance")
    assert not arm.is_moving()
    np.testing.assert_allclose(arm.joint_positions(), traj.end, atol=2e-3)
    assert world.clock.now_s() - t0 >= traj.duration_s - 0.02
    assert "motion:conformance" in [e.stage for e in world.clock.timeline]
    assert arm.fault is None


def test_start_does_not_block_and_stop_holds_the_arm(world):
    arm = world.arm
    q0 = arm.joint_positions()
    traj = small_move(arm, dq0=0.4, speed_fraction=0.2)
    end_s = arm.start(traj)
    assert end_s >= world.clock.now_s() and arm.is_moving()
    world.clock.wait(0.4 * traj.duration_s)
    arm.stop()
    assert not arm.is_moving()
    held = arm.joint_positions()
    assert q0[0] + 0.02 < held[0] < traj.end[0] - 0.02, "stopped part way"
    world.clock.wait(0.2)
    np.testing.assert_allclose(arm.joint_positions(), held, atol=2e-3)


def test_a_motion_must_start_where_the_arm_is(world):
    arm = world.arm
    q = arm.joint_positions() + 0.1
    with pytest.raises(ValueError, match=r"(current|actual) configuration"):
        arm.start(plan_point_to_point(q, q + 0.1, arm.limits))
    assert not arm.is_moving()


def test_frames_are_metric_posed_and_stamped(world):
    camera = world.camera
    k = camera.intrinsics
    frame = camera.capture()
    assert frame.rgb.shape == (k.height_px, k.width_px, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth_m.shape == (k.height_px, k.width_px) and frame.depth_m.dtype == np.float32
    valid = frame.depth_m > 0
    assert valid.mean() > 0.5 and np.all(np.isfinite(frame.depth_m))
    assert 0.2 < float(np.median(frame.depth_m[valid])) < 3.0, "metres, not millimetres"
    R = frame.T_world_camera[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
    assert frame.stamp_s <= world.clock.now_s() + 1e-6
    T_flange_camera = camera.T_flange_camera
    assert T_flange_camera.shape == (4, 4) and 0.0 < np.linalg.norm(T_flange_camera[:3, 3]) < 0.3
    stamps = [f.stamp_s for f in camera.stream(5 / 30, 30.0)]
    assert len(stamps) >= 3
    np.testing.assert_allclose(np.diff(stamps), 1 / 30, atol=0.012)


def test_the_gripper_opens_and_closes(world):
    gripper = world.gripper
    stroke = gripper.spec.stroke_m
    gripper.open()
    assert gripper.width_m() == pytest.approx(stroke, abs=0.003)
    closed = gripper.close()
    assert 0.0 <= closed < 0.01  # nothing between the pads
    assert not gripper.object_detected()  # and the gripper says so
    gripper.open(0.08)
    assert gripper.width_m() == pytest.approx(0.08, abs=0.003)


def test_the_belt_takes_a_speed(world):
    belt = world.belt
    belt.set_speed(0.11)
    assert belt.speed_m_s() == pytest.approx(0.11, abs=1e-3)
    belt.set_speed(0.055)
    assert belt.speed_m_s() == pytest.approx(0.055, abs=1e-3)


def test_close_stops_the_arm_and_can_be_called_twice(world):
    arm = world.arm
    arm.start(small_move(arm, dq0=0.3, speed_fraction=0.2))
    world.close()
    assert not arm.is_moving()
    world.close()
