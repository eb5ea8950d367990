"""Hand-eye calibration: the solver on exact poses, and the whole procedure on board views in the twin."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from beltgrasp.calibration.hand_eye import HandEyeConfig, solve_hand_eye
from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.experiments.calibrate import run_hand_eye
from beltgrasp.experiments.settings import Settings, load_settings
from beltgrasp.geometry.pose_config import PoseConfig
from beltgrasp.geometry.se3 import invert, rotation_angle


def _pose(rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 0.4 * scale, 3)).as_matrix()
    T[:3, 3] = rng.normal(0, 0.2 * scale, 3)
    return T


def test_the_solver_recovers_a_known_mount_from_exact_poses():
    rng = np.random.default_rng(3)
    X = _pose(rng, 0.3)  # the camera on the flange
    T_world_board = _pose(rng)
    flanges = [_pose(rng) for _ in range(8)]
    boards = [invert(F @ X) @ T_world_board for F in flanges]
    got, spread_m, spread_deg = solve_hand_eye(flanges, boards)
    np.testing.assert_allclose(got, X, atol=1e-6)
    assert spread_m < 1e-6 and spread_deg < 1e-4


def test_the_solver_needs_three_views():
    rng = np.random.default_rng(0)
    with pytest.raises(InputDataError, match="3 or more"):
        solve_hand_eye([_pose(rng)] * 2, [_pose(rng)] * 2)
    with pytest.raises(ConfigError, match="views"):
        HandEyeConfig(views=2)
    with pytest.raises(ConfigError, match="method"):
        HandEyeConfig(method="magic")


def test_hand_eye_in_the_twin_recovers_the_mount_and_writes_the_cell(tmp_path):
    """Acceptance: within 2 mm and 0.5° of the twin's mount, from board views rendered in the twin."""
    cell = tmp_path / "cell.toml"
    cell.write_text('# our cell\n[real.arm]\nhost = "192.168.1.10"  # the controller\n')
    # A mount that is off, as real ones are: 8 mm along x, 1.5-3 degrees about each axis.
    mount = {"mount_xyz_m": [0.083, -0.004, 0.121], "mount_rotvec_rad": [0.03, -0.05, 0.04]}
    settings = Settings().with_overrides({"camera": mount})
    record = run_hand_eye(settings, "sim", tmp_path / "out", cell, config=HandEyeConfig(views=8))
    assert record["views_used"] >= 6
    assert record["error_vs_twin_mm"] < 2.0 and record["error_vs_twin_deg"] < 0.5
    assert record["residual_position_mm"] < 2.0
    assert (tmp_path / "out" / "hand_eye_view.png").stat().st_size > 10_000
    assert json.loads((tmp_path / "out" / "calibration.json").read_text())["calibration"] == "hand-eye"
    text = cell.read_text()
    assert "# the controller" in text and "# our cell" in text, "the cell's comments are kept"
    written = load_settings(cell)
    assert written.real.arm.host == "192.168.1.10"
    np.testing.assert_allclose(
        written.real.camera.T_flange_camera.xyz_m, record["T_flange_camera"]["xyz_m"], atol=1e-6
    )
    truth = PoseConfig(tuple(mount["mount_xyz_m"]), tuple(mount["mount_rotvec_rad"])).matrix()
    got = written.real.camera.T_flange_camera.matrix()
    assert np.linalg.norm(got[:3, 3] - truth[:3, 3]) < 0.002
    assert np.degrees(rotation_angle(got[:3, :3], truth[:3, :3])) < 0.5


def test_hand_eye_on_the_real_cell_needs_the_board_position(tmp_path):
    with pytest.raises(ConfigError, match="--board-at"):
        run_hand_eye(Settings(), "real", tmp_path)
