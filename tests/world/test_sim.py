"""The simulated workcell: belt transport, clock coupling, arm kinematics, grasping, camera."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from beltgrasp.config import from_dict
from beltgrasp.errors import ConfigError
from beltgrasp.geometry.se3 import make_transform, translation
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.pipeline.stages import kinematics_for
from beltgrasp.robot.cartesian import linear_path
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import plan_point_to_point
from beltgrasp.robot.ur5e_dh import DHCalibration
from beltgrasp.world.config import ArmConfig, WorkcellConfig
from beltgrasp.world.sim import SimWorld

TOP_DOWN = np.diag([1.0, -1.0, -1.0])  # TCP approach axis (z) pointing down, jaw axis along -y


def _cylinder(radius_m: float, height_m: float, mass_kg: float, name: str = "can") -> ObjectModel:
    mesh = trimesh.creation.cylinder(radius=radius_m, height=height_m, sections=48)
    mesh.apply_translation([0.0, 0.0, height_m / 2.0])
    return ObjectModel(name, name, "can", mesh, (mesh,), mass_kg, friction=0.8, symmetry="cylinder")


def _box(size_m: tuple[float, float, float], mass_kg: float, name: str = "box") -> ObjectModel:
    mesh = trimesh.creation.box(size_m)
    mesh.apply_translation([0.0, 0.0, size_m[2] / 2.0])
    return ObjectModel(name, name, "box", mesh, (mesh,), mass_kg)


@pytest.fixture(scope="module")
def belt_world():
    can = _cylinder(0.033, 0.10, 0.35)
    box = _box((0.09, 0.05, 0.17), 0.5)
    objs = [
        PlacedObject(can, translation([-1.25, 0.45, 0.001])),
        PlacedObject(box, translation([-1.15, 0.50, 0.001])),
        PlacedObject(can, translation([-1.25, 0.56, 0.001])),
    ]
    with SimWorld(WorkcellConfig(), objs) as w:
        w.settle(0.5)
        yield w


def test_belt_carries_objects_at_set_speed(belt_world: SimWorld) -> None:
    w = belt_world
    start = w.object_positions()
    w.belt.set_speed(0.11)
    w.clock.wait(3.0)
    moved = w.object_positions() - start
    # 0.33 m ± 3% along +x, nothing sideways or up.
    np.testing.assert_allclose(moved[:, 0], 0.33, rtol=0.03)
    assert np.all(np.abs(moved[:, 1]) < 0.005)
    assert np.all(np.abs(moved[:, 2]) < 0.005)
    w.belt.set_speed(0.0)
    w.clock.wait(0.5)


def test_clock_charges_compute_time_to_the_belt(belt_world: SimWorld) -> None:
    w = belt_world
    w.belt.set_speed(0.11)
    w.clock.wait(0.5)  # past the ramp
    t0 = w.clock.now_s()
    x0 = w.object_positions()[:, 0].copy()
    with w.clock.compute("busy_planning"):
        deadline = w.clock.measure() + 0.3
        while w.clock.measure() < deadline:
            pass
    dt = w.clock.now_s() - t0
    assert dt == pytest.approx(0.3, abs=0.03)
    entry = w.clock.timeline[-1]
    assert entry.stage == "busy_planning" and entry.kind == "compute"
    np.testing.assert_allclose(w.object_positions()[:, 0] - x0, 0.11 * dt, rtol=0.05)
    w.belt.set_speed(0.0)
    w.clock.wait(0.5)


def test_frozen_clock_does_not_advance() -> None:
    cfg = from_dict(WorkcellConfig, {"clock": {"compute_time_scale": 0.0}})
    with SimWorld(cfg, []) as w:
        t0 = w.clock.now_s()
        with w.clock.compute("planning"):
            sum(range(200000))
        assert w.clock.now_s() == t0
        w.clock.charge_latency("detic", 0.25)
        assert w.clock.now_s() == pytest.approx(t0 + 0.25, abs=w.model.opt.timestep)


def test_simulator_fk_matches_our_kinematics() -> None:
    rng = np.random.default_rng(3)
    with SimWorld(WorkcellConfig(), []) as w:
        for _ in range(10):
            q = np.asarray(w.config.arm.home_q_rad) + rng.uniform(-0.8, 0.8, 6)
            w.arm.set_joint_positions(q)
            T_sim = w.tcp_pose()
            T_ours = w.kinematics.tcp_pose(q)
            assert np.linalg.norm(T_sim[:3, 3] - T_ours[:3, 3]) < 1e-6
            np.testing.assert_allclose(T_sim[:3, :3], T_ours[:3, :3], atol=1e-6)


def test_trajectory_motion_time_is_charged_and_reaches_goal() -> None:
    with SimWorld(WorkcellConfig(), []) as w:
        q0 = w.arm.joint_positions()
        goal = q0 + np.array([0.6, 0.2, -0.3, 0.1, 0.4, -0.5])
        t0 = w.clock.now_s()
        traj = w.arm.move_to(goal, "motion:test")
        assert w.clock.now_s() - t0 == pytest.approx(traj.duration_s, abs=2 * w.model.opt.timestep)
        np.testing.assert_allclose(w.arm.joint_positions(), goal, atol=1e-9)
        assert w.clock.timeline[-1].kind == "motion"


@pytest.mark.parametrize("radius_m", [0.033, 0.05])
def test_gripper_holds_can_while_arm_lifts_20cm(radius_m: float) -> None:
    can = _cylinder(radius_m, 0.10, 0.35)
    with SimWorld(WorkcellConfig(), [PlacedObject(can, translation([0.0, 0.5, 0.001]))]) as w:
        w.settle(0.3)
        T_grasp = make_transform(TOP_DOWN, [0.0, 0.5, 0.05])
        T_pre = make_transform(TOP_DOWN, [0.0, 0.5, 0.20])
        q_pre = w.kinematics.ik_nearest(T_pre, w.arm.joint_positions())
        assert q_pre is not None
        w.arm.move_to(q_pre)
        w.arm.move(linear_path(w.kinematics, w.arm.joint_positions(), T_grasp, 0.5))
        width = w.gripper.close()
        assert 0 not in w.robot_contacts.carried()  # in the jaws, but still on the belt
        assert width == pytest.approx(2 * radius_m, abs=0.006)
        assert w.gripper.is_grasping()
        assert w.gripper.object_detected()  # the fingers stopped short of the request
        z0 = w.object_pose(0)[2, 3]
        tcp0 = w.tcp_pose()
        offset0 = w.object_pose(0)[:3, 3] - tcp0[:3, 3]
        lift = make_transform(TOP_DOWN, [0.0, 0.5, 0.25])
        w.arm.move(linear_path(w.kinematics, w.arm.joint_positions(), lift, 1.0))
        w.clock.wait(2.0)
        assert w.robot_contacts.carried() == {0}  # borne by the robot alone
        assert w.object_pose(0)[2, 3] - z0 == pytest.approx(0.20, abs=0.005)
        slip = np.linalg.norm((w.object_pose(0)[:3, 3] - w.tcp_pose()[:3, 3]) - offset0)
        assert slip < 0.005
        assert not np.any(w.data.warning.number), f"MuJoCo warnings: {w.data.warning.number}"


def test_wrist_camera_sees_object_where_the_pinhole_model_says() -> None:
    can = _cylinder(0.04, 0.12, 0.4)
    with SimWorld(WorkcellConfig(), [PlacedObject(can, translation([-0.45, 0.5, 0.001]))]) as w:
        w.settle(0.2)
        from beltgrasp.robot.camera_poses import tcp_for_camera, topdown_view

        T_cam = topdown_view([-0.45, 0.5, 0.45])
        T_tcp = tcp_for_camera(T_cam, w.camera.T_flange_camera, w.gripper.spec.T_flange_tcp)
        q = w.kinematics.ik_nearest(T_tcp, w.arm.joint_positions())
        assert q is not None
        w.arm.move_to(q)
        frame = w.camera.capture()
        assert frame.rgb.shape == (480, 640, 3) and frame.depth_m.shape == (480, 640)
        assert frame.intrinsics.fov_x_rad == pytest.approx(math.radians(69.0))
        assert frame.intrinsics.fov_y_rad == pytest.approx(math.radians(42.0))
        # The can's top centre projects near the image centre, its id is there, and its depth is right.
        top_world = np.array([-0.45, 0.5, 0.121])
        p_cam = np.linalg.inv(frame.T_world_camera) @ np.append(top_world, 1.0)
        u, v = frame.intrinsics.project(p_cam[:3])[0]
        assert frame.instance_ids is not None
        assert frame.instance_ids[round(v), round(u)] == 0
        window = frame.depth_m[int(v) - 3 : int(v) + 4, int(u) - 3 : int(u) + 4]
        assert np.median(window[window > 0]) == pytest.approx(p_cam[2], abs=0.004)
        # The belt around it is background.
        assert frame.instance_ids[5, 5] == -1


def test_camera_stream_timestamps_and_dropped_frames() -> None:
    with SimWorld(WorkcellConfig(), []) as w:
        stamps = [f.stamp_s for f in w.camera.stream(0.2, 30.0)]
        np.testing.assert_allclose(np.diff(stamps), 1 / 30.0, atol=w.model.opt.timestep)
        assert len(stamps) == 7
        # A consumer busy for ~3 frame periods on each frame sees frames dropped in between.
        stamps = []
        for f in w.camera.stream(0.5, 30.0):
            stamps.append(f.stamp_s)
            deadline = w.clock.measure() + 0.1
            while w.clock.measure() < deadline:
                pass
        assert np.all(np.diff(stamps) >= 3 / 30.0 - 1e-6)


def test_kept_frames_show_the_world_at_their_own_stamps_and_come_before_the_live_stream() -> None:
    """A camera thread's buffer: the world advances in one go (a compute charge) while the arm
    moves, and the frames kept meanwhile show the camera where the trajectory had it at each stamp."""
    with SimWorld(WorkcellConfig(), []) as w:
        kin = kinematics_for(w)
        q0 = w.arm.joint_positions()
        q1 = q0 + np.array([0.4, -0.2, 0.3, 0.0, 0.2, 0.0])
        traj = plan_point_to_point(q0, q1, w.arm.limits)
        t0 = w.clock.now_s()
        w.arm.start(traj)
        w.camera.keep_frames(30.0, t0 + 0.1, for_s=traj.duration_s)
        w.clock.wait(traj.duration_s + 0.5)  # one advance, as a compute charge is
        frames = []
        for f in w.camera.stream(0.2, 30.0):
            frames.append(f)
        kept = [f for f in frames if f.stamp_s <= t0 + traj.duration_s + 1e-6]
        n_expected = math.floor((traj.duration_s - 0.1) * 30.0) + 1
        assert abs(len(kept) - n_expected) <= 1
        stamps = np.array([f.stamp_s for f in frames])
        assert stamps[0] == pytest.approx(t0 + 0.1, abs=w.model.opt.timestep + 1e-9)
        assert np.all(np.diff(stamps) > 0.0)  # kept, then live, in time order
        np.testing.assert_allclose(np.diff(stamps[: len(kept)]), 1 / 30.0, atol=w.model.opt.timestep + 1e-9)
        # The timeline shows the camera streaming while the world advanced, from the first kept frame.
        streamed = [
            e for e in w.clock.timeline if e.stage == "sense:stream" and e.start_s < t0 + traj.duration_s
        ]
        assert streamed and streamed[0].start_s == pytest.approx(stamps[0])
        T_flange_camera = w.camera.T_flange_camera
        for f in kept[:: max(len(kept) // 6, 1)]:
            T_expected = kin.flange_pose(traj.position(f.stamp_s - t0)) @ T_flange_camera
            assert np.linalg.norm(f.T_world_camera[:3, 3] - T_expected[:3, 3]) < 0.002
        # The live frames follow on the same grid once the buffer is drained, and nothing is kept after.
        assert frames[len(kept)].stamp_s - kept[-1].stamp_s == pytest.approx(1 / 30.0, abs=0.6 / 30.0)
        assert next(f.stamp_s for f in w.camera.stream(0.1, 30.0)) >= frames[-1].stamp_s
        with pytest.raises(ValueError, match="fps > 0"):
            w.camera.keep_frames(0.0, t0, 1.0)


def test_unknown_config_key_is_an_error_naming_it() -> None:
    with pytest.raises(ConfigError, match=r"cell\.belt\.sped_m_s"):
        from_dict(WorkcellConfig, {"cell": {"belt": {"sped_m_s": 0.1}}})
    with pytest.raises(ConfigError, match=r"did you mean 'cell\.belt'"):
        from_dict(WorkcellConfig, {"belt": {"speed_m_s": 0.1}})
    with pytest.raises(ConfigError, match="gripper"):
        SimWorld(from_dict(WorkcellConfig, {"cell": {"gripper": "robotiq_3f"}}), [])


def test_a_twin_of_a_calibrated_arm_moves_by_its_calibration_and_the_stages_plan_with_it() -> None:
    # A robot whose links are not the nominal ones (link-length corrections, which the twin builds).
    calibration = DHCalibration(
        delta_a_m=(0.0, 4e-4, -3e-4, 0.0, 0.0, 0.0), delta_d_m=(5e-4, 0.0, 0.0, -4e-4, 3e-4, 6e-4)
    )
    cfg = WorkcellConfig(arm=ArmConfig(dh_calibration=calibration))
    rng = np.random.default_rng(4)
    with SimWorld(cfg, []) as w:
        kin = kinematics_for(w)
        assert kin.calibration == calibration and w.arm.kinematics.calibration == calibration
        nominal = UR5eKinematics(T_flange_tcp=w.gripper.spec.T_flange_tcp)
        off_nominal = []
        for _ in range(10):
            q = np.asarray(cfg.arm.home_q_rad) + rng.uniform(-0.8, 0.8, 6)
            w.arm.set_joint_positions(q)
            T_sim = w.tcp_pose()
            assert np.linalg.norm(T_sim[:3, 3] - kin.tcp_pose(q)[:3, 3]) < 1e-6
            off_nominal.append(np.linalg.norm(T_sim[:3, 3] - nominal.tcp_pose(q)[:3, 3]))
            # The calibrated IK sends the simulated TCP where it was asked to go.
            T_goal = T_sim @ make_transform(translation=[0.01, -0.02, 0.015])
            q_goal = kin.ik_nearest(T_goal, q)
            assert q_goal is not None
            w.arm.set_joint_positions(q_goal)
            assert np.linalg.norm(w.tcp_pose()[:3, 3] - T_goal[:3, 3]) < 1e-6
        assert min(off_nominal) > 5e-4  # the nominal model would have been off by half a millimetre or more


def test_the_twin_refuses_a_correction_it_cannot_build() -> None:
    cfg = WorkcellConfig(arm=ArmConfig(dh_calibration=DHCalibration(delta_theta_rad=(0.0, 1e-4, 0, 0, 0, 0))))
    with pytest.raises(ConfigError, match=r"delta_theta_rad\[1\] cannot be built"):
        SimWorld(cfg, [])
