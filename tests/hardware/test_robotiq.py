"""Tests for beltgrasp.hardware.robotiq against a stand-in URCap over a real socket on 127.0.0.1.

No real gripper is involved: these check the protocol, the waits, the stroke mapping and the failures
against the stand-in's model of the fingers (tests/hardware/robotiq_standin.py).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable, Iterator

import pytest
from robotiq_standin import STROKE_M, RobotiqStandIn, register_at_width

from beltgrasp.config import from_dict
from beltgrasp.errors import ConfigError, ServiceUnavailableError
from beltgrasp.hardware.robotiq import (
    ObjectStatus,
    RobotiqConfig,
    RobotiqError,
    RobotiqGripper,
    _reply_state,
)
from beltgrasp.interfaces import Gripper

STEP_M = STROKE_M / 255  # one position register step, ~0.55 mm
FAST = {"reply_timeout_s": 0.3, "activation_timeout_s": 0.5, "motion_timeout_s": 0.5, "poll_period_s": 0.002}
BOUND_S = 1.5  # every failure must surface within this (the timeouts above are at most 0.5 s)


def config_for(standin: RobotiqStandIn, **overrides: float) -> RobotiqConfig:
    return RobotiqConfig(host="127.0.0.1", port=standin.port, **{**FAST, **overrides})


@pytest.fixture
def standin() -> Iterator[RobotiqStandIn]:
    with RobotiqStandIn() as s:
        yield s


@pytest.fixture
def gripper(standin: RobotiqStandIn) -> Iterator[RobotiqGripper]:
    with RobotiqGripper(config_for(standin)) as g:
        yield g


def raises_quickly(reason: str, call: Callable[[], object], match: str | None = None) -> RobotiqError:
    """``call()`` raises RobotiqError with ``reason`` (and a message matching ``match``) within BOUND_S."""
    t0 = time.monotonic()
    with pytest.raises(RobotiqError, match=match) as info:
        call()
    elapsed = time.monotonic() - t0
    assert elapsed < BOUND_S, f"took {elapsed:.2f} s to raise"
    assert info.value.reason == reason, str(info.value)
    return info.value


def test_is_a_gripper(gripper: RobotiqGripper) -> None:
    assert isinstance(gripper, Gripper)
    assert gripper.spec.stroke_m == pytest.approx(STROKE_M)


def test_activation_waits_for_status_3_and_is_not_repeated() -> None:
    with RobotiqStandIn(activation_s=0.15) as standin:
        t0 = time.monotonic()
        with RobotiqGripper(config_for(standin)):
            assert time.monotonic() - t0 >= 0.15 - 0.01
            assert standin.register("STA") == 3
        assert standin.commands.count("SET ACT 1") == 1
        with RobotiqGripper(config_for(standin)):  # a new connection to an active gripper
            pass
        assert standin.commands.count("SET ACT 1") == 1


def test_a_faulted_gripper_is_reset_before_activating(standin: RobotiqStandIn) -> None:
    standin.leave_faulted()
    with RobotiqGripper(config_for(standin)) as g:
        assert standin.register("STA") == 3
        assert g.close() == pytest.approx(0.0, abs=STEP_M)
    assert standin.commands.index("SET ACT 0") < standin.commands.index("SET ACT 1")


@pytest.mark.parametrize("width_m", [0.02, 0.07, 0.1375])
def test_open_to_a_width_reads_back_within_one_step(
    gripper: RobotiqGripper, standin: RobotiqStandIn, width_m: float
) -> None:
    gripper.close()
    gripper.open(width_m)
    # open() returned only after the fingers stopped, where the stand-in's own mapping puts the width.
    assert standin.register("OBJ") == ObjectStatus.AT_REQUEST
    assert abs(standin.position_register - register_at_width(width_m)) <= 0.5 + 1e-9
    assert abs(gripper.width_m() - width_m) <= STEP_M
    assert gripper.object_status() is ObjectStatus.AT_REQUEST


def test_default_open_is_the_full_stroke_and_nonblocking_returns_while_moving() -> None:
    standin = RobotiqStandIn(full_speed_reg_s=400.0)  # a full stroke takes ~0.64 s here
    with standin, RobotiqGripper(config_for(standin, motion_timeout_s=2.0)) as g:
        g.close()
        g.open(blocking=False)
        assert standin.position_register > 100  # still mostly closed: open() did not wait
        deadline = time.monotonic() + 2.0
        while standin.position_register > 0.0 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert g.width_m() == pytest.approx(STROKE_M, abs=STEP_M)


def test_motion_is_one_set_with_speed_and_force() -> None:
    with RobotiqStandIn() as standin:
        cfg = config_for(standin, speed_fraction=0.5, force_fraction=0.25)
        with RobotiqGripper(cfg) as g:
            g.close()
        assert "SET POS 255 SPE 128 FOR 64 GTO 1" in standin.commands


@pytest.mark.parametrize(
    ("line_end", "split"), [(b"\n", False), (b"", False), (b"\n", True)], ids=["newline", "bare", "split"]
)
def test_close_on_a_60_mm_object(line_end: bytes, split: bool) -> None:
    standin = RobotiqStandIn(object_width_m=0.060, line_end=line_end, split_replies=split)
    with standin, RobotiqGripper(config_for(standin)) as g:
        g.open()
        width = g.close()
        assert abs(width - 0.060) <= STEP_M
        assert g.object_detected()
        assert g.object_status() is ObjectStatus.STOPPED_CLOSING
        g.open()  # releasing: the object does not hold the fingers from opening
        assert g.width_m() == pytest.approx(STROKE_M, abs=STEP_M)
        assert not g.object_detected()


def test_close_on_nothing(gripper: RobotiqGripper) -> None:
    gripper.open()
    width = gripper.close()
    assert abs(width) <= STEP_M
    assert not gripper.object_detected()
    assert gripper.object_status() is ObjectStatus.AT_REQUEST


def test_opening_against_an_inner_object_is_a_grasp() -> None:
    standin = RobotiqStandIn(object_width_m=0.100, inner_object=True)
    with standin, RobotiqGripper(config_for(standin)) as g:
        g.close()
        g.open()
        assert abs(g.width_m() - 0.100) <= STEP_M
        assert g.object_status() is ObjectStatus.STOPPED_OPENING
        assert g.object_detected()


def test_a_width_that_is_not_a_number_is_refused(gripper: RobotiqGripper) -> None:
    with pytest.raises(ValueError, match="width_m"):
        gripper.open(float("nan"))


# -- failures -------------------------------------------------------------------------------------------


def test_connection_refused_names_the_address_and_the_urcap() -> None:
    with socket.create_server(("127.0.0.1", 0)) as s:
        port = s.getsockname()[1]  # closed below: nothing listens there any more
    cfg = RobotiqConfig(host="127.0.0.1", port=port, **FAST)
    err = raises_quickly("connect", RobotiqGripper(cfg).connect, match=f"127.0.0.1:{port}")
    assert "URCap installed" in str(err)
    assert isinstance(err, ServiceUnavailableError)


def test_connection_timeout_names_the_address() -> None:
    # A listener that never accepts: once its backlog is full the kernel leaves new SYNs unanswered.
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(0)
        port = server.getsockname()[1]
        fillers = []
        try:
            for _ in range(8):
                f = socket.socket()
                f.setblocking(False)
                f.connect_ex(("127.0.0.1", port))
                fillers.append(f)
            time.sleep(0.05)
            cfg = RobotiqConfig(host="127.0.0.1", port=port, connect_timeout_s=0.2, **FAST)
            raises_quickly("connect", RobotiqGripper(cfg).connect, match=r"timed out after 0\.2 s")
        finally:
            for f in fillers:
                f.close()


def test_a_dropped_socket_raises_and_reconnect_works(
    gripper: RobotiqGripper, standin: RobotiqStandIn
) -> None:
    standin.fail_after(2, "drop")
    raises_quickly("dropped", gripper.close, match="dropped")
    raises_quickly("not_connected", gripper.width_m, match="connect")
    standin.clear_faults()
    gripper.connect()
    assert gripper.close() == pytest.approx(0.0, abs=STEP_M)


def test_a_garbage_reply_raises(gripper: RobotiqGripper, standin: RobotiqStandIn) -> None:
    standin.fail_after(0, "garbage")
    raises_quickly("bad_reply", gripper.width_m, match="does not parse")
    raises_quickly("not_connected", gripper.width_m)  # the stream is out of step: no more commands on it


def test_a_mute_controller_raises_after_the_reply_timeout(
    gripper: RobotiqGripper, standin: RobotiqStandIn
) -> None:
    standin.fail_after(1, "mute")
    t0 = time.monotonic()
    raises_quickly("no_reply", gripper.close, match=r"within 0\.3 s")
    assert time.monotonic() - t0 >= 0.3 - 0.01
    raises_quickly("not_connected", gripper.width_m)  # a late reply must not answer the next command


def test_activation_that_never_completes_raises() -> None:
    with RobotiqStandIn() as standin:
        standin.activation_completes = False
        g = RobotiqGripper(config_for(standin))
        raises_quickly("activation", g.connect, match=r"did not finish activating within 0\.5 s \(STA 1")
        g.disconnect()


def test_a_jammed_motion_raises_after_the_motion_timeout(
    gripper: RobotiqGripper, standin: RobotiqStandIn
) -> None:
    standin.jammed = True
    raises_quickly("motion", gripper.close, match=r"did not finish closing within 0\.5 s")
    standin.jammed = False
    assert gripper.close() == pytest.approx(0.0, abs=STEP_M)  # the socket survived the timeout


# -- config ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("speed_fraction", 1.5),
        ("force_fraction", -0.1),
        ("port", 0),
        ("reply_timeout_s", 0.0),
        ("motion_timeout_s", float("inf")),
        ("closed_register", 256),
        ("open_register", 255),
        ("host", "10.0.0.1 "),
    ],
)
def test_a_bad_config_value_is_refused_naming_the_field(field: str, value: object) -> None:
    values = {"host": "10.0.0.1", field: value}
    with pytest.raises(ConfigError, match=rf"RobotiqConfig\.{field} must be"):
        RobotiqConfig(**values)  # type: ignore[arg-type]  # wrong types on purpose
    with pytest.raises(ConfigError, match=rf"\b{field}\b"):  # the same through a TOML table
        from_dict(RobotiqConfig, values)


def test_an_unset_host_is_refused_on_connect() -> None:
    with pytest.raises(ConfigError, match=r"RobotiqConfig\.host is empty"):
        RobotiqGripper(RobotiqConfig()).connect()


def test_the_stroke_mapping_follows_the_calibrated_ends() -> None:
    g = RobotiqGripper(RobotiqConfig(host="x", open_register=3, closed_register=228))
    assert g.width_for_register(3) == pytest.approx(STROKE_M)
    assert g.width_for_register(228) == 0.0
    assert g.width_for_register(255) == 0.0  # past the calibrated end: clipped, never negative
    assert g.register_for_width(STROKE_M / 2) == round((3 + 228) / 2)


@pytest.mark.parametrize(
    ("buf", "var", "state", "value"),
    [
        (b"ack", None, "complete", 0),
        (b"ack\r\n", None, "ended", 0),
        (b"\nack", None, "complete", 0),  # a late line end of the reply before
        (b"ac", None, "partial", 0),
        (b"POS 12", "POS", "complete", 12),  # may still grow: taken only after a quiet moment
        (b"POS 128\n", "POS", "ended", 128),
        (b"PO", "POS", "partial", 0),
        (b"POS 12\r", "POS", "complete", 12),
        (b"POS 12x", "POS", "bad", 0),
        (b"OBJ 2\n", "POS", "bad", 0),  # the answer to another question: the stream is out of step
        (b"ack\nack\n", None, "bad", 0),
        (b"POS -1\n", "POS", "bad", 0),
        (b"\xff", None, "bad", 0),
    ],
)
def test_reply_framing(buf: bytes, var: str | None, state: str, value: int) -> None:
    assert _reply_state(buf, var) == (state, value)


@pytest.mark.parametrize(
    ("object_width_m", "miss"),
    [(None, True), (0.002, True), (0.060, False)],
    ids=["nothing", "a 2 mm sliver", "a 60 mm box"],
)
def test_the_pipeline_reads_a_miss_from_the_gripper(object_width_m: float | None, miss: bool) -> None:
    # The task cycle's miss rule on the real gripper client: no detection is a miss; a stall on a
    # sliver is detected by the gripper, and is still a miss by the width it closed to.
    from types import SimpleNamespace

    from beltgrasp.grasping.dynamic_planner import DynamicAttempt
    from beltgrasp.pipeline.config import PipelineConfig
    from beltgrasp.pipeline.cycle import is_miss

    standin = RobotiqStandIn(object_width_m=object_width_m)
    with standin, RobotiqGripper(config_for(standin)) as g:
        g.open()
        g.close()
        assert g.object_detected() is (object_width_m is not None)
        attempt = DynamicAttempt(object="o", t_2_s=0.0, width_m=0.06)
        assert is_miss(SimpleNamespace(gripper=g), attempt, PipelineConfig()) is miss  # type: ignore[arg-type]
