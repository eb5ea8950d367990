"""Belt calibration: the frame from a plane and a track, and the whole procedure in the twin."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from beltgrasp.calibration.belt import belt_calibration, fit_plane
from beltgrasp.errors import InputDataError
from beltgrasp.experiments.calibrate import run_belt
from beltgrasp.experiments.settings import Settings, load_settings


def test_a_tilted_turned_belt_gives_the_base_pose_that_undoes_it():
    """A belt measured in the base's frame, 2° tilted and 5° turned: the base's pose in the belt frame."""
    R_true = Rotation.from_euler("zyx", [5.0, 2.0, 0.0], degrees=True).as_matrix()  # base <- belt
    rng = np.random.default_rng(1)
    local = np.column_stack(
        [rng.uniform(-0.3, 0.3, 4000), rng.uniform(-0.2, 0.2, 4000), rng.normal(0, 0.0005, 4000)]
    )
    height = -0.012
    points = (local + np.array([0.0, 0.5, height])) @ R_true.T
    normal, offset, rms = fit_plane(points, inlier_m=0.003)
    start, end = R_true @ np.array([-0.1, 0.5, height]), R_true @ np.array([0.1, 0.5, height])
    cal = belt_calibration(normal, offset, start, end, 2.0, np.eye(4), rms)
    np.testing.assert_allclose(cal.T_world_base[:3, :3], R_true.T, atol=2e-4)
    assert cal.top_z_m == pytest.approx(height, abs=2e-4)
    assert cal.speed_m_s == pytest.approx(0.1, rel=1e-6)
    assert cal.heading_deg == pytest.approx(5.0, abs=0.02) and cal.tilt_deg == pytest.approx(2.0, abs=0.02)
    assert rms == pytest.approx(0.0005, rel=0.2)


def test_no_plane_is_a_clear_error():
    with pytest.raises(InputDataError, match="depth points"):
        fit_plane(np.zeros((10, 3)), 0.003)
    with pytest.raises(InputDataError, match="did not move"):
        belt_calibration(np.array([0, 0, 1.0]), 0.0, np.zeros(3), np.zeros(3), 1.0, np.eye(4))


def test_belt_calibration_in_the_twin_finds_the_belt_frame(tmp_path):
    settings = Settings().with_overrides({"cell": {"belt": {"speed_m_s": 0.11}}})
    cell = tmp_path / "cell.toml"
    record = run_belt(settings, "sim", tmp_path / "out", cell)
    assert abs(record["top_z_m"] - settings.cell.belt.top_z_m) < 0.001
    assert record["tilt_deg"] < 0.2 and abs(record["heading_deg"]) < 0.3
    assert record["measured_speed_m_s"] == pytest.approx(0.11, rel=0.02)
    written = load_settings(cell)
    R = written.real.arm.T_world_base.matrix()[:3, :3]
    assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) < 0.3
    assert (tmp_path / "out" / "belt_view.png").is_file()
