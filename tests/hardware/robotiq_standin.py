"""A stand-in for the Robotiq URCap's gripper socket: a real TCP server on 127.0.0.1 that models the fingers.

Test helper, not shipped. It speaks the URCap's ASCII protocol (``SET <VAR> <v> ...`` -> ``ack``,
``GET <VAR>`` -> ``<VAR> <v>``) and models a 2F-140:

- ``SET ACT 1`` (a rising edge) makes ``STA`` 1 for ``activation_s``, then 3; ``SET ACT 0`` resets to 0.
- With ``GTO`` 1 and the gripper active, a position request takes effect ``latch_delay_s`` later (until then
  ``PRE`` and ``OBJ`` still describe the previous motion, as on the real gripper's status cycle).
- The fingers move towards the request at a rate set by ``SPE`` and stop early at an optional object:
  ``OBJ`` 2 when closing on an object between the pads, 1 when opening against an inner one, 3 at the
  request, 0 while moving.
- Faults: drop the connection, reply garbage or stay mute after N more commands; never finish activation;
  jammed fingers (they never move, ``OBJ`` stays 0); replies split across TCP segments.

Widths are mapped here on their own (0 = open at 140 mm, 255 = closed, linear) so the tests do not lean on
the adapter's mapping.
"""

from __future__ import annotations

import math
import socket
import threading
import time

REGISTER_MAX = 255
STROKE_M = 0.140  # the 2F-140's


def register_at_width(width_m: float) -> float:
    """Position register (not rounded) at which the pads are ``width_m`` apart."""
    return REGISTER_MAX * (1.0 - width_m / STROKE_M)


class RobotiqStandIn:
    """The stand-in server; ``port`` is its ephemeral port on 127.0.0.1. Use as a context manager.

    Args:
        object_width_m: width of an object between the pads (it stops closing), or None.
        inner_object: the object is inside the fingers' ring instead (it stops opening).
        full_speed_reg_s: finger speed at SPE 255, registers per second.
        slowest_fraction: speed at SPE 0 as a fraction of the full speed (2F-140: ~30 of 250 mm/s).
        activation_s: how long activation takes.
        latch_delay_s: delay before a position request takes effect.
        line_end: what ends each reply (b"\\n", or b"" like a URCap that sends none).
        split_replies: send each reply in two TCP segments, the first two bytes 10 ms ahead.
    """

    def __init__(
        self,
        *,
        object_width_m: float | None = None,
        inner_object: bool = False,
        full_speed_reg_s: float = 4000.0,
        slowest_fraction: float = 0.12,
        activation_s: float = 0.05,
        latch_delay_s: float = 0.02,
        line_end: bytes = b"\n",
        split_replies: bool = False,
    ) -> None:
        self.object_register = None if object_width_m is None else register_at_width(object_width_m)
        self.inner_object = inner_object
        self.full_speed_reg_s = full_speed_reg_s
        self.slowest_fraction = slowest_fraction
        self.activation_s = activation_s
        self.latch_delay_s = latch_delay_s
        self.line_end = line_end
        self.split_replies = split_replies
        self.activation_completes = True
        self.jammed = False
        self.commands: list[str] = []  # every command line received, in order
        self._fail_mode: str | None = None
        self._fail_at = 0
        self._lock = threading.Lock()
        self._regs = {"ACT": 0, "GTO": 0, "STA": 0, "PRE": 0, "OBJ": 0, "SPE": 255, "FOR": 150, "FLT": 0}
        self._request = 0  # the POS last SET
        self._pos = 0.0  # the fingers, in (fractional) register units
        self._target = 0
        self._speed_reg_s = full_speed_reg_s
        self._moving = False
        self._activated_at = math.inf
        self._pending: tuple[float, int, int] | None = None  # (takes effect at, request, SPE)
        self._t_last = time.monotonic()
        self._stop = threading.Event()
        self._server = socket.create_server(("127.0.0.1", 0))
        self._server.settimeout(0.02)
        self.port: int = self._server.getsockname()[1]
        self._thread = threading.Thread(target=self._serve, name="robotiq-standin", daemon=True)
        self._thread.start()

    # -- test controls ------------------------------------------------------------------------------

    def fail_after(self, n_commands: int, mode: str) -> None:
        """After ``n_commands`` more commands, ``mode`` every later one: "drop", "garbage" or "mute"."""
        assert mode in ("drop", "garbage", "mute")
        with self._lock:
            self._fail_mode, self._fail_at = mode, len(self.commands) + n_commands

    def clear_faults(self) -> None:
        with self._lock:
            self._fail_mode = None

    def leave_faulted(self) -> None:
        """Leave the gripper as a fault does: ACT still 1 but not active, so only a reset re-activates it."""
        with self._lock:
            self._regs.update(ACT=1, STA=0, GTO=0)
            self._moving, self._pending, self._activated_at = False, None, math.inf

    @property
    def position_register(self) -> float:
        """Where the fingers are now, in (fractional) register units."""
        with self._lock:
            self._advance(time.monotonic())
            return self._pos

    def register(self, name: str) -> int:
        """A status register now (``STA``, ``OBJ``, ``PRE``, ...)."""
        with self._lock:
            self._advance(time.monotonic())
            return self._regs[name]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._server.close()

    def __enter__(self) -> RobotiqStandIn:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the server ---------------------------------------------------------------------------------

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self._server.accept()
            except TimeoutError:
                continue
            with conn:
                self._talk(conn)

    def _talk(self, conn: socket.socket) -> None:
        conn.settimeout(0.02)
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = conn.recv(256)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                reply = self._handle(line.decode("ascii", errors="replace").strip())
                if reply == "drop":
                    return  # closes the connection without answering
                if reply is not None:
                    data = reply.encode("ascii") + self.line_end
                    try:
                        if self.split_replies:
                            conn.sendall(data[:2])
                            time.sleep(0.01)
                            data = data[2:]
                        conn.sendall(data)
                    except OSError:  # the client went away (a test that gave up on a reply)
                        return

    def _handle(self, line: str) -> str | None:
        with self._lock:
            self.commands.append(line)
            if self._fail_mode is not None and len(self.commands) > self._fail_at:
                return {"drop": "drop", "garbage": "err 0x7f?", "mute": None}[self._fail_mode]
            now = time.monotonic()
            self._advance(now)
            words = line.split()
            if len(words) >= 3 and words[0] == "SET" and len(words) % 2 == 1:
                try:
                    values = {words[i]: int(words[i + 1]) for i in range(1, len(words), 2)}
                except ValueError:
                    return "?"
                self._apply(values, now)
                return "ack"
            if len(words) == 2 and words[0] == "GET":
                if words[1] == "POS":
                    return f"POS {round(self._pos)}"
                if words[1] in self._regs:
                    return f"{words[1]} {self._regs[words[1]]}"
            return "?"

    def _apply(self, values: dict[str, int], now: float) -> None:
        if values.get("ACT") == 1 and self._regs["ACT"] == 0:
            self._regs["STA"] = 1
            self._activated_at = now + self.activation_s if self.activation_completes else math.inf
        if values.get("ACT") == 0:
            self._regs.update(STA=0, GTO=0)
            self._moving, self._pending, self._activated_at = False, None, math.inf
        if "POS" in values:
            self._request = max(0, min(REGISTER_MAX, values["POS"]))
        for name in ("ACT", "GTO", "SPE", "FOR"):
            if name in values:
                self._regs[name] = values[name]
        if self._regs["GTO"] == 0:
            self._moving, self._pending = False, None
        elif ("POS" in values or "GTO" in values) and self._regs["STA"] == 3:
            self._pending = (now + self.latch_delay_s, self._request, self._regs["SPE"])

    def _advance(self, now: float) -> None:
        if self._regs["STA"] == 1 and now >= self._activated_at:
            self._integrate(self._activated_at)
            self._regs["STA"] = 3
            self._pos = 0.0  # activation leaves the fingers open
        if self._pending is not None and now >= self._pending[0]:
            self._integrate(self._pending[0])
            _, self._target, speed = self._pending
            self._pending = None
            self._speed_reg_s = self.full_speed_reg_s * (
                self.slowest_fraction + (1.0 - self.slowest_fraction) * speed / REGISTER_MAX
            )
            self._regs.update(PRE=self._target, OBJ=0)
            self._moving = True
        self._integrate(now)

    def _integrate(self, t: float) -> None:
        dt, self._t_last = max(0.0, t - self._t_last), max(t, self._t_last)
        if not self._moving or self.jammed:
            return
        direction = math.copysign(1.0, self._target - self._pos)
        stop_at, obj = float(self._target), 3
        o = self.object_register
        if o is not None and direction > 0 and not self.inner_object and self._pos <= o <= self._target:
            stop_at, obj = o, 2
        if o is not None and direction < 0 and self.inner_object and self._target <= o <= self._pos:
            stop_at, obj = o, 1
        if abs(stop_at - self._pos) <= self._speed_reg_s * dt:
            self._pos, self._moving = stop_at, False
            self._regs["OBJ"] = obj
        else:
            self._pos += direction * self._speed_reg_s * dt
