"""The UR5e over ur_rtde: joint trajectories streamed as servoJ, stops, and the controller's safety state.

A trajectory is checked against the cell's :class:`~beltgrasp.robot.safety.SafetyEnvelope` before the
first command goes out. It is then streamed as servoJ set-points at the RTDE rate from a thread, so the
call that starts it returns at once, as the pipeline expects of :meth:`URArm.start`. Each period the
thread reads the controller's state: a protective or emergency stop ends the motion with an
:class:`~beltgrasp.errors.ArmStoppedError`, and a dropped connection with a :class:`URError`.

Safety on a lost connection is the controller's: ``connect`` arms ur_rtde's watchdog, and the control
script on the controller stops the arm when the watchdog is not kicked for ``1 / watchdog_min_hz``
seconds. The streaming thread kicks it with every set-point, and a keep-alive thread kicks it between
motions.

What is tested here and what is not: nothing in this repository reaches a UR controller. The adapter's
logic (envelope, streaming, stop, protective stop, dropped connection) is tested against a stand-in with
the method signatures of ur_rtde's ``RTDEControlInterface`` and ``RTDEReceiveInterface``
(``tests/hardware/ur_rtde_standin.py``), checked against the installed ur_rtde's own signatures.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import BeltConfig
from beltgrasp.errors import ArmStoppedError, ConfigError, MissingDependencyError, ServiceUnavailableError
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.hardware.joint_history import JointHistory
from beltgrasp.interfaces import Clock
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.safety import SafetyEnvelope, check_trajectory
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory
from beltgrasp.robot.ur5e_dh import NOMINAL, DHCalibration

log = logging.getLogger(__name__)

# RTDE safety modes (ur_rtde's getSafetyMode): 1 normal, 2 reduced; 3 protective stop, 4 recovery,
# 5 safeguard stop, 6 system emergency stop, 7 robot emergency stop, 8 violation, 9 fault.
_SAFETY_OK = (1, 2)
_SAFETY_NAMES = {
    3: "protective stop",
    4: "recovery",
    5: "safeguard stop",
    6: "system emergency stop",
    7: "robot emergency stop",
    8: "safety violation",
    9: "safety fault",
}


class URError(ServiceUnavailableError):
    """The UR controller's connection failed; ``reason`` is "connect", "not_connected" or "dropped"."""

    def __init__(self, message: str, *, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class URConfig:
    """How to reach and drive the UR5e.

    Attributes:
        host: the controller's address; must be set.
        frequency_hz: RTDE control rate (500 on e-series).
        servo_lookahead_s: servoJ's look-ahead time (0.03..0.2; longer is smoother and lags more).
        servo_gain: servoJ's proportional gain (100..2000).
        start_tolerance_rad: how far the arm may be from a trajectory's first point when it starts.
        stop_decel_rad_s2: deceleration of a stop (servoStop / stopJ), rad/s².
        watchdog_min_hz: the controller stops the arm when it hears from us less often than this.
        motion_timeout_margin_s: how long past a trajectory's duration ``move`` waits before it
            calls the motion lost.
        T_world_base: the robot base in the world (belt) frame, from calibration.
        envelope: what every motion must keep, checked before it is sent.
        dh_calibration: the arm's factory corrections to the nominal DH model, from its controller's
            ``calibration.conf`` (``beltgrasp calibrate ur-kinematics``); every stage plans with them.
    """

    host: str = ""
    frequency_hz: float = 500.0
    servo_lookahead_s: float = 0.1
    servo_gain: float = 300.0
    start_tolerance_rad: float = 0.01
    stop_decel_rad_s2: float = 4.0
    watchdog_min_hz: float = 10.0
    motion_timeout_margin_s: float = 1.0
    T_world_base: PoseConfig = field(default_factory=PoseConfig)
    envelope: SafetyEnvelope = field(default_factory=SafetyEnvelope)
    dh_calibration: DHCalibration = NOMINAL

    def __post_init__(self) -> None:
        if not isinstance(self.host, str) or any(c.isspace() for c in self.host):
            raise ConfigError(f"URConfig.host must be an address without spaces, got {self.host!r}")
        if not 0.03 <= self.servo_lookahead_s <= 0.2:
            raise ConfigError(
                f"URConfig.servo_lookahead_s must be in [0.03, 0.2], got {self.servo_lookahead_s}"
            )
        if not 100.0 <= self.servo_gain <= 2000.0:
            raise ConfigError(f"URConfig.servo_gain must be in [100, 2000], got {self.servo_gain}")
        for name in (
            "frequency_hz",
            "start_tolerance_rad",
            "stop_decel_rad_s2",
            "watchdog_min_hz",
            "motion_timeout_margin_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"URConfig.{name} must be positive and finite, got {value}")


def _rtde_interfaces(host: str, frequency_hz: float) -> tuple[Any, Any, Any]:
    try:
        import dashboard_client
        import rtde_control
        import rtde_receive
    except ImportError as exc:
        raise MissingDependencyError("ur-rtde", "real", "driving a UR arm") from exc
    receive = rtde_receive.RTDEReceiveInterface(host, frequency_hz)
    control = rtde_control.RTDEControlInterface(host, frequency_hz)
    dashboard = dashboard_client.DashboardClient(host)
    dashboard.connect()
    return control, receive, dashboard


@dataclass
class _Motion:
    """One streamed trajectory: its thread, and how it ended (``error`` None: it ran to its end)."""

    duration_s: float
    thread: threading.Thread = field(default_factory=threading.Thread)
    error: Exception | None = None


Connector = Callable[[str, float], tuple[Any, Any, Any]]
"""Makes the (control, receive, dashboard) interfaces for a host and rate; ur_rtde's by default."""


class URArm:
    """A UR5e under streamed joint-trajectory control. Call :meth:`connect` first (the World does).

    Args:
        config: the connection and limits.
        kinematics: the arm's kinematics with the tool (for the envelope's TCP checks).
        belt: the belt, for the envelope's height rule.
        clock: the cell's wall clock (motions record themselves on its timeline).
        limits: the joint limits every plan keeps (``[arm]``'s, the same the twin plans with).
        connector: makes the ur_rtde interfaces (a test passes a stand-in's).
    """

    def __init__(
        self,
        config: URConfig,
        kinematics: UR5eKinematics,
        belt: BeltConfig,
        clock: Clock,
        limits: JointLimits | None = None,
        connector: Connector = _rtde_interfaces,
    ) -> None:
        if not config.host:
            raise ConfigError("URConfig.host is empty: set [real.arm] host to the UR controller's address")
        self.config = config
        self.kinematics = kinematics
        self._belt = belt
        self._clock = clock
        self._limits = limits or JointLimits()
        self._connector = connector
        self._control: Any = None
        self._receive: Any = None
        self._dashboard: Any = None
        self._lock = threading.Lock()  # one caller of the control interface at a time
        self._stop_motion = threading.Event()
        self._closing = threading.Event()
        self._motion: _Motion | None = None
        self._keepalive: threading.Thread | None = None
        self._end_s = 0.0
        self.history = JointHistory()  # every reading, to pose camera frames at their exposure

    # -- lifecycle --------------------------------------------------------------------------------
    def connect(self) -> None:
        """Connect the RTDE interfaces and the dashboard, and arm the controller's watchdog.

        Raises:
            URError: the controller does not answer (reason "connect").
        """
        c = self.config
        try:
            self._control, self._receive, self._dashboard = self._connector(c.host, c.frequency_hz)
        except MissingDependencyError:
            raise
        except Exception as exc:  # ur_rtde raises RuntimeError on a refused or timed-out connection
            raise URError(
                f"the UR controller at {c.host} does not answer RTDE ({exc}); is it on, in remote control "
                "and reachable?",
                reason="connect",
            ) from exc
        if not self._control.setWatchdog(c.watchdog_min_hz):
            raise URError("the UR controller refused the communication watchdog", reason="connect")
        self._closing.clear()
        self._keepalive = threading.Thread(target=self._keep_alive, name="ur-keepalive", daemon=True)
        self._keepalive.start()

    def close(self) -> None:
        """Stop the arm and disconnect."""
        if self._control is None:
            return
        try:
            self.stop()
        finally:
            self._closing.set()
            if self._keepalive is not None:
                self._keepalive.join(timeout=1.0)
            for iface in (self._control, self._receive, self._dashboard):
                try:
                    iface.disconnect()
                except Exception as exc:  # closing must not raise over the reason we close
                    log.warning("UR: disconnecting %s failed: %s", type(iface).__name__, exc)
            self._control = self._receive = self._dashboard = None

    def _keep_alive(self) -> None:
        period = 0.25 / self.config.watchdog_min_hz
        while not self._closing.wait(period):
            if self.is_moving():
                continue  # the motion's set-points kick the watchdog
            with self._lock:
                try:
                    if self._control is not None:
                        self._control.kickWatchdog()
                except Exception as exc:
                    log.warning("UR: the watchdog keep-alive failed: %s", exc)
                    return
                try:
                    if self._receive is not None:
                        self._read_q()  # the history that poses frames; a failed read is not fatal
                except Exception as exc:
                    log.warning("UR: reading the joints for the pose history failed: %s", exc)

    def _require(self) -> None:
        if self._control is None:
            raise URError("the UR arm is not connected: call connect() first", reason="not_connected")
        if not (self._control.isConnected() and self._receive.isConnected()):
            raise URError(
                f"the connection to the UR controller at {self.config.host} dropped", reason="dropped"
            )

    # -- the Arm protocol -------------------------------------------------------------------------
    @property
    def T_world_base(self) -> NDArray[np.float64]:
        """The base in the world frame (from calibration)."""
        return self.kinematics.T_world_base.copy()

    @property
    def limits(self) -> JointLimits:
        """The joint limits plans must keep."""
        return self._limits

    def joint_positions(self) -> NDArray[np.float64]:
        """The controller's actual joint angles (6,), radians."""
        self._require()
        return self._read_q()

    def _read_q(self) -> NDArray[np.float64]:
        q = np.asarray(self._receive.getActualQ(), dtype=float).reshape(6)
        self.history.add(self._clock.now_s(), q)
        return q

    def joint_positions_at(self, t_s: float) -> NDArray[np.float64]:
        """The joint angles at ``t_s`` on the cell's clock (a frame's exposure), from the readings
        around it; the angles now where the readings cannot tell (the arm is then read anew)."""
        q = self.history.at(t_s)
        return self.joint_positions() if q is None else q

    @property
    def fault(self) -> ArmStoppedError | None:
        """The controller's protective or emergency stop, or None (also None when not connected)."""
        if self._receive is None:
            return None
        mode = int(self._receive.getSafetyMode())
        if mode in _SAFETY_OK:
            return None
        name = _SAFETY_NAMES.get(mode, f"safety mode {mode}")
        reason = "protective_stop" if mode == 3 else name.replace(" ", "_")
        return ArmStoppedError(
            f"the UR is in a {name} (RTDE safety mode {mode}); clear its cause, then clear_fault()",
            reason=reason,
            details={"safety_mode": mode, "t_s": self._clock.now_s()},
        )

    def start(self, trajectory: JointTrajectory, stage: str = "motion") -> float:
        """Check ``trajectory`` against the envelope and begin streaming it; returns its end time.

        Raises:
            ArmStoppedError: the arm is in a protective or emergency stop.
            SafetyEnvelopeError: some point of it leaves the envelope (nothing is sent).
            ValueError: it does not start where the arm is, or a motion is still running.
            URError: the controller is not connected.
        """
        self._require()
        fault = self.fault
        if fault is not None:
            raise fault
        if self.is_moving():
            raise ValueError("a motion is still running: wait for it (move) or stop() it first")
        q = self.joint_positions()
        gap = float(np.max(np.abs(trajectory.start - q)))
        if gap > self.config.start_tolerance_rad:
            raise ValueError(
                f"trajectory starts {gap:.4f} rad from the arm's actual configuration "
                f"(tolerance {self.config.start_tolerance_rad} rad); plan from joint_positions()"
            )
        check_trajectory(trajectory, self.kinematics, self._belt, self.config.envelope)
        self._stop_motion.clear()
        start_s = self._clock.now_s()
        self._end_s = start_s + trajectory.duration_s
        motion = _Motion(trajectory.duration_s)
        motion.thread = threading.Thread(
            target=self._stream, args=(motion, trajectory, start_s), name="ur-servo", daemon=True
        )
        self._motion = motion
        motion.thread.start()
        return self._end_s

    def _stream(self, motion: _Motion, trajectory: JointTrajectory, start_s: float) -> None:
        c = self.config
        dt = 1.0 / c.frequency_hz
        t = 0.0
        try:
            while not self._stop_motion.is_set():
                with self._lock:
                    period = self._control.initPeriod()
                    t = self._clock.now_s() - start_s
                    q = trajectory.position(t + dt)
                    if not self._control.servoJ(q.tolist(), 0.0, 0.0, dt, c.servo_lookahead_s, c.servo_gain):
                        raise URError("the UR controller did not take a servoJ set-point", reason="dropped")
                    self._control.kickWatchdog()
                    self._read_q()
                    fault = self.fault
                    if fault is not None:
                        raise fault
                    if not self._receive.isConnected():
                        raise URError("the RTDE receive connection dropped mid-motion", reason="dropped")
                    self._control.waitPeriod(period)
                if t >= trajectory.duration_s:
                    break
            else:
                motion.error = ArmStoppedError(
                    f"the motion was stopped at {t:.3f} s of {trajectory.duration_s:.3f} s (by stop())",
                    reason="stopped",
                    details={"t_s": t, "duration_s": trajectory.duration_s},
                )
        except Exception as exc:  # handed to the caller of move(); the arm is stopped below
            motion.error = exc
        finally:
            with self._lock:
                try:
                    self._control.servoStop(c.stop_decel_rad_s2)
                except Exception as exc:
                    log.error("UR: servoStop failed (the controller's watchdog stops the arm): %s", exc)

    def is_moving(self) -> bool:
        """Whether a trajectory is still being streamed."""
        return self._motion is not None and self._motion.thread.is_alive()

    def move(self, trajectory: JointTrajectory, stage: str = "motion") -> None:
        """Execute ``trajectory`` and return when it is done.

        Raises:
            ArmStoppedError: a protective or emergency stop came before or during it, or :meth:`stop`
                was called from another thread (reason "stopped").
            URError: the connection dropped, or the motion did not end in time (the arm is stopped).
            SafetyEnvelopeError, ValueError: as :meth:`start`.
        """
        start_s = self._clock.now_s()
        end_s = self.start(trajectory)
        motion = self._motion
        assert motion is not None
        motion.thread.join(
            timeout=max(0.0, end_s - self._clock.now_s()) + self.config.motion_timeout_margin_s
        )
        if motion.thread.is_alive():
            self.stop()
            raise URError(f"{stage}: the motion did not end in time; the arm was stopped", reason="dropped")
        self._record(stage, start_s)
        if motion.error is not None:
            raise motion.error

    def _record(self, stage: str, start_s: float) -> None:
        record = getattr(self._clock, "record", None)
        if record is not None:
            record(stage, start_s, self._clock.now_s() - start_s, "motion")

    def stop(self) -> None:
        """Stop any motion now (the streaming thread ends with servoStop) and hold still."""
        if self._motion is not None and self._motion.thread.is_alive():
            self._stop_motion.set()
            self._motion.thread.join(timeout=1.0)
        if self._control is not None:
            with self._lock:
                try:
                    self._control.stopJ(self.config.stop_decel_rad_s2, False)
                except Exception as exc:
                    log.error("UR: stopJ failed: %s", exc)

    def clear_fault(self) -> None:
        """Unlock a protective stop through the dashboard server (an emergency stop needs a person).

        Raises:
            ArmStoppedError: the arm is still stopped afterwards (its cause is still there).
        """
        self._require()
        fault = self.fault
        if fault is None:
            return
        if fault.reason == "protective_stop":
            self._dashboard.closeSafetyPopup()
            self._dashboard.unlockProtectiveStop()
        still = self.fault
        if still is not None:
            raise ArmStoppedError(
                f"{still}; beltgrasp can only unlock a protective stop (after the 5 s the controller needs)",
                reason=still.reason,
                details=still.details,
            )
