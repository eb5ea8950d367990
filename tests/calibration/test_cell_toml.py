"""Writing calibration results into the cell's TOML keeps the rest of the file."""

from __future__ import annotations

import pytest

from beltgrasp.calibration.cell_toml import write_values
from beltgrasp.errors import ConfigError
from beltgrasp.experiments.settings import load_settings


def test_values_land_in_their_tables_and_comments_stay(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text("# the cell\n[cell.belt]\nspeed_m_s = 0.11  # fast\n")
    write_values(
        path,
        {
            "cell.belt.top_z_m": 0.002,
            "real.arm.T_world_base": {"xyz_m": [0, 0, 0], "rotvec_rad": [0, 0, 0.1]},
        },
        "test",
    )
    text = path.read_text()
    assert "# the cell" in text and "# fast" in text and "test, " in text
    settings = load_settings(path)
    assert settings.cell.belt.speed_m_s == 0.11 and settings.cell.belt.top_z_m == 0.002
    assert settings.real.arm.T_world_base.rotvec_rad == (0.0, 0.0, 0.1)


def test_a_broken_file_is_left_alone(tmp_path):
    path = tmp_path / "cell.toml"
    path.write_text("[cell\nbroken = ")
    with pytest.raises(ConfigError, match="not valid TOML"):
        write_values(path, {"cell.belt.top_z_m": 0.0}, "test")
    assert path.read_text() == "[cell\nbroken = "
