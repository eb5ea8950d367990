"""The safety envelope: each rule refuses what breaks it, and the task cycle's own motions keep it."""

from __future__ import annotations

import numpy as np
import pytest

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ConfigError, SafetyEnvelopeError
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.safety import SafetyEnvelope, check_trajectory
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point

KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
BELT = BeltConfig()
HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])


def refused(traj: JointTrajectory, envelope: SafetyEnvelope) -> SafetyEnvelopeError:
    with pytest.raises(SafetyEnvelopeError) as info:
        check_trajectory(traj, KIN, BELT, envelope)
    return info.value


def test_a_gentle_move_is_accepted():
    check_trajectory(
        plan_point_to_point(HOME, HOME + 0.2, JointLimits().scaled(0.5)), KIN, BELT, SafetyEnvelope()
    )


def test_joint_speed_cap_names_joint_time_and_value():
    traj = plan_point_to_point(HOME, HOME + np.array([1.0, 0, 0, 0, 0, 0]), JointLimits())
    error = refused(traj, SafetyEnvelope(max_joint_speed_rad_s=1.0))
    assert error.details["check"] == "joint_speed"
    assert "joint 0" in str(error)
    assert 1.0 < error.details["value"] <= np.pi + 1e-6
    assert 0.0 < error.details["t_s"] < traj.duration_s


def test_a_jump_between_knots_is_a_speed_violation():
    traj = JointTrajectory(np.array([0.0, 0.001]), np.stack([HOME, HOME + np.array([0, 0, 0, 0, 0, 0.1])]))
    assert refused(traj, SafetyEnvelope()).details["check"] == "joint_speed"


def test_joint_range():
    lo = KIN.lower_rad.copy()
    start = HOME.copy()
    start[2] = lo[2] + 0.05
    traj = plan_point_to_point(start, start - np.array([0, 0, 0.1, 0, 0, 0]), JointLimits().scaled(0.3))
    assert refused(traj, SafetyEnvelope()).details["check"] == "joint_range"


def test_workspace_box():
    traj = plan_point_to_point(HOME, HOME + 0.1, JointLimits().scaled(0.3))
    tcp_x = KIN.tcp_pose(HOME)[0, 3]
    error = refused(
        traj, SafetyEnvelope(workspace_max_m=(tcp_x - 0.01, 1.0, 1.2), workspace_min_m=(-1, -1, -1))
    )
    assert error.details["check"] == "workspace" and error.details["t_s"] == 0.0


def test_tcp_speed_cap():
    traj = plan_point_to_point(HOME, HOME + np.array([1.0, 0, 0, 0, 0, 0]), JointLimits())
    error = refused(traj, SafetyEnvelope(max_tcp_speed_m_s=0.3))
    assert error.details["check"] == "tcp_speed" and error.details["value"] > 0.3


def test_height_above_the_belt_only_over_the_belt():
    # Straight down over the belt's centre line to 1 mm above it: refused at 2 mm, accepted at 0.
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # tool pointing down
    T[:3, 3] = (0.0, BELT.center_y_m, BELT.top_z_m + 0.10)
    above = KIN.ik_nearest(T, HOME)
    T[2, 3] = BELT.top_z_m + 0.001
    low = KIN.ik_nearest(T, above)
    assert above is not None and low is not None
    traj = plan_point_to_point(above, low, JointLimits().scaled(0.3))
    error = refused(traj, SafetyEnvelope(min_height_above_belt_m=0.002))
    assert error.details["check"] == "belt_height"
    assert 0.0005 < error.details["value"] < 0.002  # the first sample in time below the floor
    check_trajectory(traj, KIN, BELT, SafetyEnvelope(min_height_above_belt_m=0.0))
    # Beside the belt (y far off it) the same low TCP is no violation.
    T[:3, 3] = (0.35, BELT.center_y_m - BELT.half_width_m - 0.07, BELT.top_z_m + 0.001)
    beside = KIN.ik_nearest(T, low)
    assert beside is not None
    check_trajectory(JointTrajectory.hold(beside), KIN, BELT, SafetyEnvelope(min_height_above_belt_m=0.05))


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_joint_speed_rad_s", 4.0),
        ("max_joint_speed_rad_s", 0.0),
        ("max_tcp_speed_m_s", -1.0),
        ("min_height_above_belt_m", -0.01),
        ("workspace_min_m", (0.0, 0.0, 2.0)),
    ],
)
def test_bad_envelopes_are_config_errors(field, value):
    with pytest.raises(ConfigError, match=field.split("_m")[0][:12]):
        SafetyEnvelope(**{field: value})


def test_the_task_cycles_motions_in_the_twin_keep_the_default_envelope():
    """Every trajectory a real episode sends to the twin's arm passes the envelope the real arm enforces."""
    from beltgrasp.experiments.episode import episode_world
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects import open_database
    from beltgrasp.pipeline import run_task_cycle

    settings = Settings().with_overrides(
        {"clock": {"time_measure": "process"}, "episode": {"record_video": False}}
    )
    sent: list[tuple[str, JointTrajectory]] = []
    with episode_world("P1-C2-A1", 11.0, open_database("builtin"), settings) as scene:
        arm = scene.world.arm
        start = arm.start

        def checked_start(trajectory: JointTrajectory, stage: str = "motion") -> float:
            timeline = scene.world.clock.timeline
            sent.append((timeline[-1].stage if timeline else "start", trajectory))  # what came before it
            return start(trajectory, stage)

        arm.start = checked_start  # type: ignore[method-assign]
        kin = UR5eKinematics(
            T_flange_tcp=scene.world.gripper.spec.T_flange_tcp, T_world_base=arm.T_world_base
        )
        result = run_task_cycle(scene.world, scene.segmenter, scene.database, 2, settings.pipeline)
    assert result.attempts, result.error
    assert len(sent) >= 6  # the views, the approach, the carry
    for after, trajectory in sent:
        try:
            check_trajectory(trajectory, kin, settings.cell.belt, SafetyEnvelope())
        except SafetyEnvelopeError as exc:
            raise AssertionError(f"the motion after {after!r}, at {result.attempts}: {exc}") from exc
