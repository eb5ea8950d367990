"""The belt: a fixed belt's rules, and a Modbus drive against pymodbus's own server."""

from __future__ import annotations

import pytest

from beltgrasp.config import from_dict
from beltgrasp.errors import ConfigError, ServiceUnavailableError
from beltgrasp.hardware.belt_drive import BeltDriveConfig, FixedBelt, ModbusBelt
from beltgrasp.interfaces import Belt

pytest.importorskip("pymodbus")
from modbus_standin import ModbusDrive, free_port


def test_fixed_belt_reports_its_speed_and_refuses_another():
    belt = FixedBelt(BeltDriveConfig(speed_m_s=0.11))
    assert isinstance(belt, Belt)
    assert belt.speed_m_s() == 0.11
    belt.set_speed(0.11)
    belt.set_speed(0.0)  # a warning: a person stops it at the panel
    with pytest.raises(ConfigError, match="panel"):
        belt.set_speed(0.055)


def test_modbus_drive_takes_the_set_point_in_mm_s():
    with ModbusDrive(device_id=3) as drive:
        cfg = from_dict(
            BeltDriveConfig,
            {
                "kind": "modbus",
                "host": "127.0.0.1",
                "port": drive.port,
                "device_id": 3,
                "setpoint_register": 2,
            },
        )
        with ModbusBelt(cfg) as belt:
            assert isinstance(belt, Belt)
            belt.set_speed(0.055)
            assert drive.register(2) == 55
            assert belt.speed_m_s() == pytest.approx(0.055)
            belt.set_speed(0.0)
            assert drive.register(2) == 0


def test_modbus_drive_reads_the_actual_speed_register():
    with ModbusDrive() as drive:
        cfg = BeltDriveConfig(kind="modbus", host="127.0.0.1", port=drive.port, actual_register=5)
        with ModbusBelt(cfg) as belt:
            belt.set_speed(0.11)
            drive.set_register(5, 108)  # the drive reports what the belt really does
            assert belt.speed_m_s() == pytest.approx(0.108)


def test_modbus_refuses_bad_speeds_without_sending():
    with ModbusDrive() as drive:
        cfg = BeltDriveConfig(kind="modbus", host="127.0.0.1", port=drive.port, max_speed_m_s=0.2)
        with ModbusBelt(cfg) as belt:
            belt.set_speed(0.1)
            for bad in (-0.01, 0.25, float("nan")):
                with pytest.raises(ConfigError, match="refused"):
                    belt.set_speed(bad)
            assert drive.register(0) == 100


def test_modbus_errors_are_clear():
    with pytest.raises(ConfigError, match="host must be set"):
        BeltDriveConfig(kind="modbus")
    cfg = BeltDriveConfig(kind="modbus", host="127.0.0.1", port=free_port(), timeout_s=0.3)
    belt = ModbusBelt(cfg)
    with pytest.raises(ServiceUnavailableError, match="not connected"):
        belt.speed_m_s()
    with pytest.raises(ServiceUnavailableError, match="does not answer"):
        belt.connect()
    with ModbusDrive() as drive:
        cfg = BeltDriveConfig(kind="modbus", host="127.0.0.1", port=drive.port, device_id=9, timeout_s=0.5)
        with ModbusBelt(cfg) as belt, pytest.raises(ServiceUnavailableError, match="belt drive"):
            belt.set_speed(0.05)  # no device 9 on this server
