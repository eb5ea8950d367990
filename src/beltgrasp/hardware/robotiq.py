"""The Robotiq 2F-140 on a UR, through the Robotiq Grippers URCap's ASCII socket (TCP 63352).

The URCap runs a small text server on the UR controller. ``SET <VAR> <value> [<VAR> <value> ...]`` (one
line) answers ``ack``; ``GET <VAR>`` answers ``<VAR> <value>``. The variables are the gripper's registers:

- ``ACT``: activation request (1 activates; 0 resets, which also clears a latched fault).
- ``GTO``: 1 goes to the requested position, 0 stops.
- ``POS``: SET the requested position, GET the actual one; 0 fully open .. 255 fully closed.
- ``SPE``, ``FOR``: speed and force of the motion, 0..255.
- ``STA``: 0 reset, 1 activating, 3 active.
- ``PRE``: echo of the position request the gripper is executing.
- ``OBJ``: 0 moving; 1 stopped before the request while opening; 2 the same while closing; 3 at the request.

Widths: the manual's nominal mapping is 0 = open at the full stroke and 255 = closed, and this adapter takes
the opening as linear in the register between ``open_register`` and ``closed_register``. Public clients
auto-calibrate where a unit's fingers really stop (a range inside 0..255), so both ends are config fields;
the defaults are the nominal ones and have not been checked on a gripper.
"""

from __future__ import annotations

import logging
import math
import re
import socket
import threading
import time
from dataclasses import dataclass, fields
from enum import IntEnum

from beltgrasp.errors import ConfigError, ServiceUnavailableError
from beltgrasp.robot.gripper import ROBOTIQ_2F140, GripperSpec

log = logging.getLogger(__name__)

REGISTER_MAX = 255
"""Largest value of the position, speed and force registers."""

_STA_ACTIVE = 3
# A reply with no line end (the URCap's "ack" seems to have none: clients in the wild compare it to b"ack")
# could still be cut inside a number by TCP; such a reply is taken once the line has been quiet this long.
_QUIET_S = 0.005
_HINT = "is the UR controller on, the Robotiq Grippers URCap installed and the gripper activated?"


class RobotiqError(ServiceUnavailableError):
    """The gripper or its URCap socket failed; ``reason`` says how.

    Reasons: "connect" (no connection), "not_connected" (used before ``connect()`` or after a dropped
    connection), "dropped" (the socket closed mid-command), "no_reply" (none within the reply timeout),
    "bad_reply" (a reply that does not parse), "activation" (not complete in time), "motion" (an open or
    close did not finish in time).
    """

    def __init__(self, message: str, *, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class ObjectStatus(IntEnum):
    """The gripper's ``OBJ`` register: how the last motion ended (meaningful once a motion was requested).

    STOPPED_OPENING: the fingers stopped short of the request while opening (something holds them from
    inside); STOPPED_CLOSING: the same while closing (something is between the pads); AT_REQUEST: they
    reached it (nothing in the way, or an object held before was lost).
    """

    MOVING = 0
    STOPPED_OPENING = 1
    STOPPED_CLOSING = 2
    AT_REQUEST = 3


@dataclass(frozen=True)
class RobotiqConfig:
    """How to reach the gripper and how it moves.

    Attributes:
        host: the UR controller's IP address or host name (the URCap serves the gripper there); must be set.
        port: the URCap's gripper socket (Robotiq's fixed port is 63352).
        connect_timeout_s: how long to wait for the TCP connection.
        reply_timeout_s: how long to wait for the answer to one command.
        activation_timeout_s: how long activation may take (it sweeps the fingers; a few seconds).
        motion_timeout_s: how long one open or close may take (140 mm at the slowest ~30 mm/s is ~4.7 s).
        poll_period_s: pause between status queries while waiting for activation or a motion.
        speed_fraction: finger speed, 0 slowest .. 1 fastest (the SPE register, scaled).
        force_fraction: grip force, 0 least .. 1 most (the FOR register, scaled; not newtons).
        open_register: POS value at which the pads are the spec's full stroke apart.
        closed_register: POS value at which the pads meet.
    """

    host: str = ""
    port: int = 63352
    connect_timeout_s: float = 2.0
    reply_timeout_s: float = 1.0
    activation_timeout_s: float = 10.0
    motion_timeout_s: float = 6.0
    poll_period_s: float = 0.01
    speed_fraction: float = 1.0
    force_fraction: float = 0.5
    open_register: int = 0
    closed_register: int = REGISTER_MAX

    def __post_init__(self) -> None:
        def bad(name: str, need: str, todo: str) -> ConfigError:
            return ConfigError(f"RobotiqConfig.{name} must be {need}, got {getattr(self, name)!r}; {todo}")

        if not isinstance(self.host, str) or any(c.isspace() for c in self.host):
            raise bad("host", "an IP address or host name without spaces", "give the UR controller's address")
        if not isinstance(self.port, int) or isinstance(self.port, bool) or not 0 < self.port < 65536:
            raise bad("port", "an integer in 1..65535", "the URCap listens on 63352")
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("_s") and not (isinstance(value, (int, float)) and 0 < value < math.inf):
                raise bad(f.name, "a positive, finite number of seconds", f"the default is {f.default} s")
        for name in ("speed_fraction", "force_fraction"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 1.0):
                raise bad(name, "a fraction in [0, 1]", "0 is the gripper's least, 1 its most")
        for name in ("open_register", "closed_register"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= REGISTER_MAX:
                raise bad(name, f"an integer in 0..{REGISTER_MAX}", "nominally 0 is open, 255 closed")
        if self.open_register >= self.closed_register:
            raise bad("open_register", f"below closed_register ({self.closed_register})", "0 is open")


def _reply_state(buf: bytes, var: str | None) -> tuple[str, int]:
    """Where a reply stands, and its value (a GET's; 0 for a SET's "ack").

    Args:
        buf: bytes received so far for this command.
        var: the variable asked for by GET, or None for SET.

    Returns:
        "ended" (a whole line), "complete" (a whole reply with no line end yet), "partial" (the start of
        one) or "bad"; and the value once the reply is whole.
    """
    try:
        text = buf.decode("ascii").lstrip("\r\n")  # a late line end of the previous reply is not data
    except UnicodeDecodeError:
        return "bad", 0
    full = "ack" if var is None else rf"{var} (\d+)"
    match = re.fullmatch(full, text.removesuffix("\n").removesuffix("\r"))
    if match is not None:
        return ("ended" if text.endswith("\n") else "complete"), int(match.group(1)) if var else 0
    head = "ack" if var is None else f"{var} "  # a GET reply that got past its head has matched by now
    return ("partial" if head.startswith(text) else "bad"), 0


class RobotiqGripper:
    """A Robotiq 2F gripper (the 2F-140 by default) on a UR, through the Robotiq URCap's socket.

    Implements :class:`beltgrasp.interfaces.Gripper`. ``with RobotiqGripper(config) as gripper:`` connects,
    activates, and releases the socket at the end; :meth:`connect` and :meth:`disconnect` do the same by
    hand (the protocol's :meth:`close` closes the fingers, so releasing the socket is ``disconnect``). One
    command is on the socket at a time, so a second thread may ask :meth:`width_m` during a motion.

    Every failure raises :class:`RobotiqError` naming what was wrong and what to do. After a dropped
    socket, a missing or unreadable reply the connection is closed (the stream may be out of step) and
    every call raises until :meth:`connect` is called again.
    """

    def __init__(self, config: RobotiqConfig, spec: GripperSpec = ROBOTIQ_2F140) -> None:
        self.config = config
        self.address = f"{config.host}:{config.port}"  # of the URCap socket, for messages
        self._spec = spec
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()

    @property
    def spec(self) -> GripperSpec:
        """The gripper geometry (its stroke maps the position register to metres)."""
        return self._spec

    # -- connection ------------------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the socket (unless open) and activate the gripper (unless active).

        Raises:
            ConfigError: ``config.host`` is not set.
            RobotiqError: no connection (reason "connect"), or activation failed (see :meth:`activate`).
        """
        if not self.config.host:
            raise ConfigError("RobotiqConfig.host is empty; set it to the UR controller's IP address")
        with self._lock:
            if self._sock is None:
                c = self.config
                try:
                    sock = socket.create_connection((c.host, c.port), timeout=c.connect_timeout_s)
                except TimeoutError as exc:
                    raise RobotiqError(
                        f"connecting to the Robotiq URCap at {self.address} timed out after "
                        f"{c.connect_timeout_s} s: check the host and port; {_HINT}",
                        reason="connect",
                    ) from exc
                except OSError as exc:
                    raise RobotiqError(
                        f"cannot connect to the Robotiq URCap at {self.address} ({exc}): {_HINT}",
                        reason="connect",
                    ) from exc
                # One small command waits for each reply: Nagle's algorithm would only delay them.
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._sock = sock
                log.info("connected to the Robotiq URCap at %s", self.address)
        self.activate()

    def disconnect(self) -> None:
        """Release the socket (the gripper keeps its state and its grip). Safe to call twice."""
        with self._lock:
            self._drop()

    def __enter__(self) -> RobotiqGripper:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.disconnect()

    def _drop(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def activate(self) -> None:
        """Activate unless active: reset (``SET ACT 0`` until ``STA`` 0), then ``SET ACT 1`` until ``STA`` 3.

        Activation moves the fingers (the gripper finds its stroke): keep the jaws clear.

        Raises:
            RobotiqError: reason "activation" if ``STA`` is not 3 within ``activation_timeout_s``.
        """
        if self._get("STA") == _STA_ACTIVE:
            return
        # Activation starts on a rising edge of ACT, and resetting also clears a latched fault. The reset
        # must show (STA 0) before ACT goes back to 1, as the URCap's own rq_activate script waits for it.
        deadline = time.monotonic() + self.config.activation_timeout_s
        for act, wanted in ((0, 0), (1, _STA_ACTIVE)):
            self._set(ACT=act)
            while (status := self._get("STA")) != wanted:
                if time.monotonic() > deadline:
                    raise RobotiqError(
                        f"the gripper at {self.address} did not finish activating within "
                        f"{self.config.activation_timeout_s} s (STA {status}; 3 is active): look for a fault "
                        "on its LED or the URCap's gripper dashboard, clear it, keep the fingers free, then "
                        "connect again",
                        reason="activation",
                    )
                time.sleep(self.config.poll_period_s)
        log.info("gripper at %s activated", self.address)

    # -- the Gripper protocol --------------------------------------------------------------------------

    def open(self, width_m: float | None = None, blocking: bool = True) -> None:
        """Move the fingers to ``width_m`` (default: the full stroke), clipped to the stroke.

        Args:
            width_m: target opening between the pads, metres.
            blocking: wait until the fingers stop; otherwise return once the gripper took the command.

        Raises:
            ValueError: ``width_m`` is not a finite number.
            RobotiqError: reason "motion" if the fingers do not stop within ``motion_timeout_s``.
        """
        if width_m is not None and not math.isfinite(width_m):
            raise ValueError(f"width_m must be a finite number of metres, got {width_m}")
        width = self._spec.stroke_m if width_m is None else self._spec.clamp_width(width_m)
        register = self.register_for_width(width)
        self._go_to(register)
        if blocking:
            self._wait_motion(register, f"opening to {width * 1000:.1f} mm")

    def close(self) -> float:
        """Close under force control until the fingers stop; returns the final opening in metres.

        Requests POS 255 (not ``closed_register``) so the fingers squeeze until an object or their own
        end stops them; the returned width is read from ``POS`` after they stopped.

        Raises:
            RobotiqError: reason "motion" if the fingers do not stop within ``motion_timeout_s``.
        """
        self._go_to(REGISTER_MAX)
        self._wait_motion(REGISTER_MAX, "closing")
        return self.width_m()

    def width_m(self) -> float:
        """Current opening between the pads, metres (from the ``POS`` register)."""
        return self.width_for_register(self._get("POS"))

    def object_status(self) -> ObjectStatus:
        """The gripper's own object detection (``OBJ``) for the current or last motion."""
        return ObjectStatus(self._get("OBJ"))

    def object_detected(self) -> bool:
        """Whether the last motion stopped on something (``OBJ`` 1 or 2).

        It is the gripper's inference from fingers that stopped short of the request at the set force: it
        cannot tell an object from debris or a jam, it misses an object thinner than one register step,
        and it becomes False when a held object slips out (the fingers close on to the request, ``OBJ`` 3)
        or a new motion starts (``OBJ`` 0 while moving).
        """
        return self.object_status() in (ObjectStatus.STOPPED_OPENING, ObjectStatus.STOPPED_CLOSING)

    # -- the stroke mapping ----------------------------------------------------------------------------

    def width_for_register(self, register: int) -> float:
        """Opening between the pads (m) at position register ``register``, clipped to ``[0, stroke]``."""
        c = self.config
        fraction = (c.closed_register - register) / (c.closed_register - c.open_register)
        return self._spec.clamp_width(fraction * self._spec.stroke_m)

    def register_for_width(self, width_m: float) -> int:
        """Position register (nearest step) for an opening of ``width_m`` metres, within the two ends."""
        c = self.config
        fraction = self._spec.clamp_width(width_m) / self._spec.stroke_m
        return round(c.closed_register - fraction * (c.closed_register - c.open_register))

    # -- commands ---------------------------------------------------------------------------------------

    def _go_to(self, register: int) -> None:
        # One SET line, so the gripper never starts the motion with a stale speed or force.
        speed = round(self.config.speed_fraction * REGISTER_MAX)
        force = round(self.config.force_fraction * REGISTER_MAX)
        self._set(POS=register, SPE=speed, FOR=force, GTO=1)

    def _wait_motion(self, register: int, what: str) -> None:
        deadline = time.monotonic() + self.config.motion_timeout_s
        # Until PRE echoes the new request, OBJ still tells how the previous motion ended (often "at the
        # request"), and waiting on it alone would return before the fingers moved.
        while self._get("PRE") != register or self._get("OBJ") == ObjectStatus.MOVING:
            if time.monotonic() > deadline:
                raise RobotiqError(
                    f"the gripper at {self.address} did not finish {what} within "
                    f"{self.config.motion_timeout_s} s (position register {self._get('POS')}, requested "
                    f"{register}): the fingers may be jammed or the gripper faulted; check, then open again",
                    reason="motion",
                )
            time.sleep(self.config.poll_period_s)

    def _set(self, **values: int) -> None:
        self._exchange("SET " + " ".join(f"{name} {value}" for name, value in values.items()), None)

    def _get(self, var: str) -> int:
        return self._exchange(f"GET {var}", var)

    def _exchange(self, command: str, var: str | None) -> int:
        """Send one command and read its one reply; returns the GET value (0 for a SET)."""
        with self._lock:
            sock = self._sock
            if sock is None:
                raise RobotiqError(
                    f"not connected to the gripper at {self.address}: call connect() first (or use "
                    "'with RobotiqGripper(config)'), and again after a dropped connection",
                    reason="not_connected",
                )
            buf = b""
            try:
                sock.settimeout(self.config.reply_timeout_s)
                sock.sendall(command.encode("ascii") + b"\n")
                deadline = time.monotonic() + self.config.reply_timeout_s
                while (reply := _reply_state(buf, var))[0] not in ("ended", "bad"):
                    wait = deadline - time.monotonic()
                    if reply[0] == "complete":
                        wait = min(_QUIET_S, wait)
                    try:
                        if wait <= 0.0:
                            raise TimeoutError
                        sock.settimeout(wait)
                        chunk = sock.recv(256)
                    except TimeoutError:
                        if reply[0] == "complete":
                            return reply[1]
                        raise
                    if not chunk:
                        raise ConnectionResetError("the controller closed the connection")
                    buf += chunk
            except TimeoutError as exc:
                self._drop()
                raise RobotiqError(
                    f"no reply from the URCap at {self.address} to {command!r} within "
                    f"{self.config.reply_timeout_s} s (got {buf!r}): {_HINT}",
                    reason="no_reply",
                ) from exc
            except OSError as exc:
                self._drop()
                raise RobotiqError(
                    f"the connection to the URCap at {self.address} dropped during {command!r} ({exc}): "
                    f"check the network and the controller, then connect() again; {_HINT}",
                    reason="dropped",
                ) from exc
            if reply[0] == "bad":
                self._drop()
                raise RobotiqError(
                    f"the URCap at {self.address} answered {command!r} with {buf!r}, which does not parse: "
                    "is port 63352 the Robotiq URCap's? Reconnect to resynchronise",
                    reason="bad_reply",
                )
            return reply[1]
