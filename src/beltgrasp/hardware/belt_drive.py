"""The conveyor on the real cell: a belt at a fixed, configured speed, or a drive spoken to over Modbus TCP.

Many cells run the belt from its own panel: beltgrasp then only needs its speed (``kind = "fixed"``), and
measures it anyway, as the paper does (the local view's speed estimate). A drive on the network
(``kind = "modbus"``) takes the speed set-point in one holding register and may report the actual speed
in another; the register numbers and the unit (mm/s by default) are the drive's and are config fields.
pymodbus is an optional dependency (the ``real`` extra).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Any, Literal

from beltgrasp.errors import ConfigError, MissingDependencyError, ServiceUnavailableError

log = logging.getLogger(__name__)

_REGISTER_MAX = 0xFFFF


@dataclass(frozen=True)
class BeltDriveConfig:
    """How beltgrasp reaches the conveyor.

    Attributes:
        kind: "fixed" (the belt runs at ``speed_m_s``, set on its panel) or "modbus" (a drive on Modbus TCP).
        speed_m_s: the fixed belt's speed along +x, m/s (kind "fixed").
        host: the drive's address (kind "modbus"); must be set for it.
        port: its Modbus TCP port (502 is the standard one).
        device_id: the Modbus unit / device id of the drive.
        setpoint_register: holding register that takes the speed set-point.
        actual_register: holding register that reports the actual speed, or -1 to read the set-point back.
        units_per_m_s: register counts per m/s (1000: the register is in mm/s).
        max_speed_m_s: the fastest set-point beltgrasp sends; faster requests are refused.
        timeout_s: how long one Modbus request may take.
    """

    kind: Literal["fixed", "modbus"] = "fixed"
    speed_m_s: float = 0.055
    host: str = ""
    port: int = 502
    device_id: int = 1
    setpoint_register: int = 0
    actual_register: int = -1
    units_per_m_s: float = 1000.0
    max_speed_m_s: float = 0.5
    timeout_s: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in ("fixed", "modbus"):
            raise ConfigError(f'BeltDriveConfig.kind must be "fixed" or "modbus", got {self.kind!r}')
        if self.kind == "modbus" and not self.host:
            raise ConfigError("BeltDriveConfig.host must be set for a Modbus drive: give the drive's address")
        if not 0 < self.port < 65536:
            raise ConfigError(f"BeltDriveConfig.port must be in 1..65535, got {self.port}")
        if not (self.setpoint_register >= 0 and self.actual_register >= -1):
            raise ConfigError(
                "BeltDriveConfig registers must be >= 0 (actual_register -1 reads the set-point)"
            )
        for name in ("units_per_m_s", "max_speed_m_s", "timeout_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"BeltDriveConfig.{name} must be positive and finite, got {value}")
        if not (math.isfinite(self.speed_m_s) and 0.0 <= self.speed_m_s <= self.max_speed_m_s):
            raise ConfigError(
                f"BeltDriveConfig.speed_m_s must be in [0, max_speed_m_s={self.max_speed_m_s}], "
                f"got {self.speed_m_s}"
            )


class FixedBelt:
    """A belt run from its own panel at a known speed: beltgrasp reads the speed and cannot change it."""

    def __init__(self, config: BeltDriveConfig) -> None:
        self._speed = config.speed_m_s

    def speed_m_s(self) -> float:
        """The configured speed, m/s."""
        return self._speed

    def set_speed(self, speed_m_s: float) -> None:
        """Only the configured speed (or 0, which a person does at the panel) can be asked for.

        Raises:
            ConfigError: another speed was asked for; set it on the belt's panel and in the cell config.
        """
        if math.isclose(speed_m_s, self._speed, abs_tol=1e-6):
            return
        if speed_m_s == 0.0:
            log.warning("this belt is run from its panel: stop it there (beltgrasp cannot)")
            return
        raise ConfigError(
            f"the belt runs at its panel's {self._speed:.4f} m/s and beltgrasp cannot set "
            f"{speed_m_s:.4f} m/s; "
            'change it on the panel and in [real.belt] speed_m_s, or use a Modbus drive (kind = "modbus")'
        )


class ModbusBelt:
    """A conveyor drive on Modbus TCP. Use as a context manager, or call :meth:`connect` and :meth:`close`."""

    def __init__(self, config: BeltDriveConfig) -> None:
        if config.kind != "modbus":
            raise ConfigError(f'ModbusBelt needs BeltDriveConfig.kind = "modbus", got {config.kind!r}')
        self.config = config
        self._client: Any = None

    def connect(self) -> None:
        """Open the connection to the drive.

        Raises:
            MissingDependencyError: pymodbus is not installed.
            ServiceUnavailableError: the drive does not answer.
        """
        try:
            from pymodbus.client import ModbusTcpClient
        except ImportError as exc:
            raise MissingDependencyError("pymodbus", "real", "driving the belt over Modbus TCP") from exc
        c = self.config
        self._client = ModbusTcpClient(c.host, port=c.port, timeout=c.timeout_s, retries=1)
        if not self._client.connect():
            self._client = None
            raise ServiceUnavailableError(
                f"the belt drive at {c.host}:{c.port} does not answer on Modbus TCP; "
                "is it on and on the network?"
            )

    def close(self) -> None:
        """Close the connection (the belt keeps its last set-point: stop it first if it must stop)."""
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> ModbusBelt:
        self.connect()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _call(self, what: str, method: str, *args: Any, **kwargs: Any) -> Any:
        if self._client is None:
            raise ServiceUnavailableError("the belt drive is not connected: call connect() first")
        c = self.config
        try:
            reply = getattr(self._client, method)(*args, device_id=c.device_id, **kwargs)
        except Exception as exc:  # pymodbus raises its own ModbusException and OS errors alike
            raise ServiceUnavailableError(f"belt drive {c.host}:{c.port}: {what} failed: {exc}") from exc
        if reply.isError():
            raise ServiceUnavailableError(f"belt drive {c.host}:{c.port}: {what} refused: {reply}")
        return reply

    def set_speed(self, speed_m_s: float) -> None:
        """Send the speed set-point.

        Raises:
            ConfigError: a negative speed, or one above ``max_speed_m_s``.
            ServiceUnavailableError: the drive did not take it.
        """
        c = self.config
        if not (math.isfinite(speed_m_s) and 0.0 <= speed_m_s <= c.max_speed_m_s):
            raise ConfigError(
                f"belt speed {speed_m_s} m/s refused: it must be in [0, {c.max_speed_m_s}] m/s "
                "([real.belt] max_speed_m_s)"
            )
        counts = round(speed_m_s * c.units_per_m_s)
        if counts > _REGISTER_MAX:
            raise ConfigError(f"belt speed {speed_m_s} m/s is {counts} counts, beyond a 16-bit register")
        self._call("set-point", "write_register", c.setpoint_register, counts)

    def speed_m_s(self) -> float:
        """The drive's actual speed (or its set-point, when it reports no actual speed), m/s."""
        c = self.config
        register = c.actual_register if c.actual_register >= 0 else c.setpoint_register
        reply = self._call("speed read", "read_holding_registers", register, count=1)
        return float(reply.registers[0]) / c.units_per_m_s
