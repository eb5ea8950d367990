"""A stand-in for a UR controller behind ur_rtde: the three interfaces, with ur_rtde's method signatures.

Test helper, not shipped. Nothing here can reach a UR controller, so the arm adapter is tested against
this: ``RTDEControlStandIn``, ``RTDEReceiveStandIn`` and ``DashboardStandIn`` share one
:class:`ControllerState`, whose joints follow the servoJ set-points at once (the real controller tracks
them within its look-ahead). ``tests/hardware/test_ur_rtde_standin.py`` checks every method here against
the installed ur_rtde's own signatures, so the adapter cannot call one that does not exist.

Faults the tests can cause: a protective stop after N set-points, a dropped connection after N
set-points, and an emergency stop.
"""

from __future__ import annotations

import datetime
import threading
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class ControllerState:
    """What the controller knows; the three interfaces read and write it."""

    q: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0]))
    safety_mode: int = 1
    connected: bool = True
    watchdog_hz: float | None = None
    watchdog_kicks: int = 0
    servo_calls: int = 0
    servo_targets: list[list[float]] = field(default_factory=list)
    servo_stops: int = 0
    stopj_calls: int = 0
    unlocks: int = 0
    protective_stop_after: int | None = None
    drop_after: int | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def servo(self, q: list[float]) -> bool:
        with self.lock:
            if not self.connected or self.safety_mode != 1:
                return False
            self.servo_calls += 1
            if self.drop_after is not None and self.servo_calls > self.drop_after:
                self.connected = False
                return False
            if self.protective_stop_after is not None and self.servo_calls > self.protective_stop_after:
                self.safety_mode = 3
                return True  # the set-point was sent; the controller stops on its own
            self.q = np.asarray(q, dtype=float).copy()
            self.servo_targets.append(list(q))
            return True


class RTDEControlStandIn:
    """ur_rtde's ``RTDEControlInterface``, as far as the arm adapter uses it."""

    def __init__(self, state: ControllerState, frequency: float) -> None:
        self._s = state
        self._dt = 1.0 / frequency

    def initPeriod(self) -> datetime.timedelta:
        return datetime.timedelta(seconds=time.monotonic())

    def waitPeriod(self, arg0: datetime.timedelta) -> None:
        remaining = arg0.total_seconds() + self._dt - time.monotonic()
        if remaining > 0.0:
            time.sleep(remaining)

    def servoJ(
        self, arg0: list[float], arg1: float, arg2: float, arg3: float, arg4: float, arg5: float
    ) -> bool:
        assert 0.03 <= arg4 <= 0.2 and 100 <= arg5 <= 2000, "servoJ look-ahead or gain out of ur_rtde's range"
        return self._s.servo(arg0)

    def servoStop(self, a: float = 10.0) -> bool:
        with self._s.lock:
            self._s.servo_stops += 1
            return self._s.connected

    def stopJ(self, a: float = 2.0, asynchronous: bool = False) -> None:
        with self._s.lock:
            self._s.stopj_calls += 1

    def setWatchdog(self, min_frequency: float = 10.0) -> bool:
        self._s.watchdog_hz = min_frequency
        return True

    def kickWatchdog(self) -> bool:
        with self._s.lock:
            self._s.watchdog_kicks += 1
            return self._s.connected

    def isConnected(self) -> bool:
        return self._s.connected

    def disconnect(self) -> None:
        self._s.connected = False


class RTDEReceiveStandIn:
    """ur_rtde's ``RTDEReceiveInterface``, as far as the arm adapter uses it."""

    def __init__(self, state: ControllerState) -> None:
        self._s = state

    def getActualQ(self) -> list[float]:
        with self._s.lock:
            return [float(v) for v in self._s.q]

    def getSafetyMode(self) -> int:
        return self._s.safety_mode

    def isConnected(self) -> bool:
        return self._s.connected

    def disconnect(self) -> None:
        self._s.connected = False


class DashboardStandIn:
    """ur_rtde's ``DashboardClient``, as far as the arm adapter uses it."""

    def __init__(self, state: ControllerState) -> None:
        self._s = state

    def connect(self, timeout_ms: int = 2000) -> None:
        pass

    def closeSafetyPopup(self) -> None:
        pass

    def unlockProtectiveStop(self) -> None:
        if self._s.safety_mode == 3:  # an emergency stop needs a person
            self._s.unlocks += 1
            self._s.safety_mode = 1

    def isConnected(self) -> bool:
        return self._s.connected

    def disconnect(self) -> None:
        pass


def connector(state: ControllerState):
    """A ``URArm`` connector that hands out the stand-in's three interfaces over ``state``."""

    def connect(host: str, frequency_hz: float):
        if not state.connected:
            raise RuntimeError(f"One of the RTDE input registers is already in use! ({host})")
        return RTDEControlStandIn(state, frequency_hz), RTDEReceiveStandIn(state), DashboardStandIn(state)

    return connect
