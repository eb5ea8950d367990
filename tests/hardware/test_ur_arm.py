"""The UR5e adapter against the ur_rtde stand-in: envelope, streaming, stop, protective stop, drop."""

from __future__ import annotations

import inspect
import re
import time

import numpy as np
import pytest
import ur_rtde_standin as standin

from beltgrasp.cell import Cell
from beltgrasp.errors import ArmStoppedError, ConfigError, SafetyEnvelopeError
from beltgrasp.hardware.ur_arm import URArm, URConfig, URError
from beltgrasp.hardware.wall_clock import WallClock
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.safety import SafetyEnvelope
from beltgrasp.robot.trajectory import JointLimits, plan_point_to_point

HZ = 125.0
KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)


def make_arm(state: standin.ControllerState, **config) -> URArm:
    arm = URArm(
        URConfig(host="127.0.0.1", frequency_hz=HZ, **config),
        KIN,
        Cell().belt,
        WallClock(),
        connector=standin.connector(state),
    )
    arm.connect()
    return arm


@pytest.fixture
def state():
    return standin.ControllerState()


def params_of(signature_line: str) -> str:
    return signature_line.split("(", 1)[1].rsplit(")", 1)[0]


def a_move(q0, dq=(0.4, 0.0, 0.0, 0.0, 0.0, 0.0), limits=None):
    return plan_point_to_point(q0, np.asarray(q0) + np.asarray(dq), limits or JointLimits().scaled(0.5))


def test_stand_in_matches_ur_rtde_signatures():
    """Every method the stand-in offers exists in ur_rtde with the same parameters (from its pybind docs)."""
    rtde_control = pytest.importorskip("rtde_control")
    rtde_receive = pytest.importorskip("rtde_receive")
    dashboard_client = pytest.importorskip("dashboard_client")
    pairs = [
        (standin.RTDEControlStandIn, rtde_control.RTDEControlInterface),
        (standin.RTDEReceiveStandIn, rtde_receive.RTDEReceiveInterface),
        (standin.DashboardStandIn, dashboard_client.DashboardClient),
    ]
    checked = 0
    for ours, theirs in pairs:
        for name, fn in vars(ours).items():
            if name.startswith("_"):
                continue
            real = getattr(theirs, name, None)
            assert real is not None, f"{theirs.__name__} has no {name}"
            doc = (real.__doc__ or "").splitlines()
            sigs = [
                line
                for line in doc
                if line.strip().startswith(f"{name}(") or re.match(rf"\d+\. {name}\(", line)
            ]
            real_params = {
                tuple(re.findall(r"(\w+):", s.split("(", 1)[1].rsplit(")", 1)[0]))[1:] for s in sigs
            }
            our_params = tuple(inspect.signature(fn).parameters)[1:]
            assert our_params in real_params, f"{name}{our_params} is not one of ur_rtde's {real_params}"
            checked += 1
    assert checked >= 15


def test_move_streams_the_trajectory_and_ends_there(state):
    arm = make_arm(state)
    q0 = arm.joint_positions()
    traj = a_move(q0)
    t0 = time.monotonic()
    arm.move(traj, "motion:test")
    elapsed = time.monotonic() - t0
    assert elapsed == pytest.approx(traj.duration_s, abs=0.15)
    np.testing.assert_allclose(arm.joint_positions(), traj.end, atol=1e-9)
    sent = np.array(state.servo_targets)
    # One set-point per period; a loaded machine misses some periods (the controller interpolates).
    assert 10 <= len(sent) <= 1.3 * traj.duration_s * HZ
    assert np.all(np.diff(sent[:, 0]) >= -1e-12), "set-points go one way along the move"
    assert state.servo_stops == 1 and state.watchdog_hz == 10.0 and state.watchdog_kicks >= len(sent)
    entry = arm._clock.timeline[-1]
    assert (entry.stage, entry.kind) == ("motion:test", "motion")
    assert entry.duration_s == pytest.approx(traj.duration_s, abs=0.15)
    arm.close()


def test_envelope_refuses_before_anything_is_sent(state):
    arm = make_arm(state, envelope=SafetyEnvelope(max_tcp_speed_m_s=0.05))
    with pytest.raises(SafetyEnvelopeError, match="TCP moves too fast") as info:
        arm.move(a_move(arm.joint_positions()))
    assert info.value.details["check"] == "tcp_speed"
    assert state.servo_calls == 0 and not arm.is_moving()


def test_stop_mid_trajectory_holds_the_arm_where_it_is(state):
    arm = make_arm(state)
    q0 = arm.joint_positions()
    traj = a_move(q0, limits=JointLimits().scaled(0.2))
    arm.start(traj)
    time.sleep(0.3 * traj.duration_s)
    arm.stop()
    assert not arm.is_moving()
    stopped_at = arm.joint_positions()
    assert q0[0] + 0.02 < stopped_at[0] < traj.end[0] - 0.02
    calls = state.servo_calls
    time.sleep(0.1)
    assert state.servo_calls == calls, "no set-point after the stop"
    assert state.stopj_calls == 1 and state.servo_stops == 1
    arm.close()


def test_protective_stop_mid_motion_is_a_clear_error_and_is_cleared(state):
    arm = make_arm(state)
    state.protective_stop_after = 20
    with pytest.raises(ArmStoppedError, match="protective stop") as info:
        arm.move(a_move(arm.joint_positions()))
    assert info.value.reason == "protective_stop"
    assert not arm.is_moving() and state.servo_stops == 1
    assert arm.fault is not None
    with pytest.raises(ArmStoppedError):
        arm.start(a_move(arm.joint_positions()))
    state.protective_stop_after = None
    arm.clear_fault()
    assert arm.fault is None and state.unlocks == 1
    arm.move(a_move(arm.joint_positions(), dq=(-0.1, 0, 0, 0, 0, 0)))
    arm.close()


def test_an_emergency_stop_is_not_cleared_by_software(state):
    arm = make_arm(state)
    state.safety_mode = 7
    with pytest.raises(ArmStoppedError, match="robot emergency stop"):
        arm.clear_fault()
    assert state.unlocks == 0


def test_a_dropped_connection_ends_the_motion_with_a_clear_error(state):
    arm = make_arm(state)
    state.drop_after = 10
    with pytest.raises(URError, match="did not take a servoJ") as info:
        arm.move(a_move(arm.joint_positions()))
    assert info.value.reason == "dropped" and not arm.is_moving()
    assert state.servo_stops == 1, "the adapter still tried to stop the arm"
    with pytest.raises(URError, match="dropped"):
        arm.joint_positions()


def test_connection_errors_and_misuse_are_clear(state):
    with pytest.raises(ConfigError, match="host"):
        URArm(URConfig(), KIN, Cell().belt, WallClock())
    arm = URArm(URConfig(host="127.0.0.1"), KIN, Cell().belt, WallClock(), connector=standin.connector(state))
    with pytest.raises(URError, match="not connected"):
        arm.joint_positions()
    state.connected = False
    with pytest.raises(URError, match="does not answer") as info:
        arm.connect()
    assert info.value.reason == "connect"
    state.connected = True
    arm.connect()
    away = arm.joint_positions() + 0.05
    with pytest.raises(ValueError, match="from the arm's actual configuration"):
        arm.start(plan_point_to_point(away, away + 0.1, JointLimits()))
    arm.close()


def test_a_stop_from_another_thread_ends_the_move_with_a_clear_error(state):
    """A move() that is stopped does not report the motion done: its caller gets ArmStoppedError."""
    import threading

    arm = make_arm(state)
    traj = a_move(arm.joint_positions(), limits=JointLimits().scaled(0.2))
    raised: list[BaseException] = []

    def run() -> None:
        try:
            arm.move(traj, "motion:long")
        except BaseException as exc:  # the test inspects it below
            raised.append(exc)

    mover = threading.Thread(target=run)
    mover.start()
    time.sleep(0.3 * traj.duration_s)
    arm.stop()
    mover.join(timeout=5.0)
    assert len(raised) == 1 and isinstance(raised[0], ArmStoppedError)
    assert raised[0].reason == "stopped" and "stopped at" in str(raised[0])
    assert not arm.is_moving() and arm.joint_positions()[0] < traj.end[0] - 0.02
    arm.move(a_move(arm.joint_positions(), dq=(-0.05, 0, 0, 0, 0, 0)))  # it moves again afterwards
    arm.close()


def test_the_joint_angles_at_a_past_moment_of_a_motion_are_those_the_arm_had(state):
    # A frame exposed mid-motion is posed by the arm's angles at its exposure, not at its arrival.
    arm = make_arm(state)
    q0 = arm.joint_positions()
    traj = a_move(q0)
    start_s = arm._clock.now_s()
    arm.move(traj, "motion:test")
    period_s = 1.0 / HZ
    top_speed = float(
        np.max(np.abs(np.diff([traj.position(t) for t in np.linspace(0, traj.duration_s, 400)], axis=0)))
    )
    top_speed /= traj.duration_s / 399
    for fraction in (0.25, 0.5, 0.75):
        t = start_s + fraction * traj.duration_s
        q = arm.joint_positions_at(t)
        # The stand-in takes each set-point (one period ahead) at once; a loaded machine may miss a
        # few periods, so allow four periods of the fastest joint's motion.
        np.testing.assert_allclose(q, traj.position(t - start_s), atol=4 * period_s * top_speed)
        assert abs(q[0] - traj.end[0]) > 0.02  # not where the arm is at the end, when the frame arrives
    # A moment the readings do not cover (before the arm was connected) reads the arm anew.
    np.testing.assert_allclose(arm.joint_positions_at(start_s - 60.0), traj.end, atol=1e-9)
    arm.close()
