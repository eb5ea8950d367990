"""``beltgrasp calibrate ur-kinematics``: the controller's calibration file into the cell's TOML."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from beltgrasp.cli import main
from beltgrasp.experiments.settings import load_settings
from beltgrasp.robot.ur5e_dh import DHCalibration

CONF = """# a UR controller's calibration.conf (other sections elided)
[mounting]
delta_theta = [ 1.1e-05, -0.00021, 0.00034, -0.00013, 4.2e-05, 0.0 ]
delta_a = [ 2.5e-05, 0.00031, 0.00018, 1.2e-05, 3.4e-05, 0.0 ]
delta_d = [ 0.00041, 0.0, 0.0, 0.00052, -0.00033, 0.00021 ]
delta_alpha = [ -1.1e-05, 0.00012, 2.3e-05, -4.5e-05, 0.0, 0.0 ]
calibration_status = 2
"""


def test_the_calibration_lands_in_the_cell_toml_and_every_stage_reads_it(tmp_path: Path) -> None:
    conf = tmp_path / "calibration.conf"
    conf.write_text(CONF)
    cell = tmp_path / "cell.toml"
    cell.write_text("# our cell\n[arm]\nspeed_fraction = 0.5\n")
    rc = main(
        ["calibrate", "ur-kinematics", "--from", str(conf), "--cell", str(cell), "--out", str(tmp_path / "o")]
    )
    assert rc == 0
    text = cell.read_text()
    assert "# our cell" in text and "speed_fraction = 0.5" in text  # the rest of the file is kept
    settings = load_settings(cell)
    assert settings.real.arm.dh_calibration == DHCalibration.from_calibration_conf(conf)
    assert settings.arm.dh_calibration.is_nominal  # the twin's arm is not the real one
    assert settings.arm.speed_fraction == 0.5
    record = json.loads((tmp_path / "o" / "calibration.json").read_text())
    assert 0.3 < record["flange_shift_vs_nominal_mm"]["median"] < 3.0


def test_a_missing_file_is_a_clear_error(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    rc = main(["calibrate", "ur-kinematics", "--from", str(tmp_path / "nope.conf"), "--out", str(tmp_path)])
    assert rc != 0
    assert "no such calibration file" in caplog.text
