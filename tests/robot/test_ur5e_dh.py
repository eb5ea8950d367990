"""Tests for beltgrasp.robot.ur5e_dh: the DH chain, a robot's factory calibration, and IK on it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import make_transform
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.ur5e_dh import DHCalibration, dh_frames

# Corrections of the size a UR5e's factory calibration has (tenths of a millimetre, tenths of a mrad).
CALIBRATION = DHCalibration(
    delta_theta_rad=(1.1e-5, -2.1e-4, 3.4e-4, -1.3e-4, 4.2e-5, 0.0),
    delta_a_m=(2.5e-5, 3.1e-4, 1.8e-4, 1.2e-5, 3.4e-5, 0.0),
    delta_d_m=(4.1e-4, 0.0, 0.0, 5.2e-4, -3.3e-4, 2.1e-4),
    delta_alpha_rad=(-1.1e-5, 1.2e-4, 2.3e-5, -4.5e-5, 0.0, 0.0),
)
TOOL = make_transform(translation=[0.0, 0.0, 0.2])
BASE = make_transform(translation=[0.1, -0.2, 0.05])


def _conf(tmp_path: Path, c: DHCalibration, extra: str = "") -> Path:
    def row(v: tuple[float, ...]) -> str:
        return "[ " + ", ".join(f"{x:.9g}" for x in v) + " ]"

    path = tmp_path / "calibration.conf"
    path.write_text(
        "[mounting]\n"
        f"delta_theta = {row(c.delta_theta_rad)}\n"
        f"delta_a = {row(c.delta_a_m)}\n"
        f"delta_d = {row(c.delta_d_m)}\n"
        f"delta_alpha = {row(c.delta_alpha_rad)}\n"
        "calibration_status = 2  # linearised\n" + extra
    )
    return path


def test_the_nominal_chain_is_the_analytic_libraries_fk() -> None:
    q = np.random.default_rng(0).uniform(-math.pi, math.pi, (200, 6))
    ours = dh_frames(q)[:, -1]
    theirs = np.stack([UR5eKinematics().flange_pose(qi) for qi in q])
    np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_calibrated_ik_reaches_the_pose_the_calibrated_fk_gives() -> None:
    kin = UR5eKinematics(T_flange_tcp=TOOL, T_world_base=BASE, calibration=CALIBRATION)
    nominal = UR5eKinematics(T_flange_tcp=TOOL, T_world_base=BASE)
    rng = np.random.default_rng(1)
    found, shifts = 0, []
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 6)
        T = kin.tcp_pose(q)
        shifts.append(np.linalg.norm(T[:3, 3] - nominal.tcp_pose(q)[:3, 3]))
        sols = kin.ik_all(T)
        assert len(sols) >= 1
        for s in sols:
            np.testing.assert_allclose(kin.tcp_pose(s), T, atol=1e-7)
        q_wrapped = (q + math.pi) % (2 * math.pi) - math.pi
        found += int(np.abs(sols - q_wrapped).max(axis=1).min() < 1e-6)
    # The calibration moves the TCP by about a millimetre: the nominal model would miss by that.
    assert 0.3e-3 < float(np.median(shifts)) < 3e-3
    assert found >= 196  # the configuration itself is among the branches (a few lie at singularities)
    near = kin.ik_nearest(kin.tcp_pose(q), q)
    assert near is not None and np.allclose(kin.tcp_pose(near), kin.tcp_pose(q), atol=1e-7)


def test_the_controllers_calibration_file_is_read(tmp_path: Path) -> None:
    assert DHCalibration.from_calibration_conf(_conf(tmp_path, CALIBRATION)) == CALIBRATION
    assert not CALIBRATION.is_nominal and DHCalibration().is_nominal


def test_a_bad_calibration_file_says_what_is_wrong(tmp_path: Path) -> None:
    with pytest.raises(InputDataError, match="no such calibration file"):
        DHCalibration.from_calibration_conf(tmp_path / "missing.conf")
    other = tmp_path / "other.conf"
    other.write_text("[other]\nx = 1\n")
    with pytest.raises(InputDataError, match=r"no \[mounting\] section"):
        DHCalibration.from_calibration_conf(other)
    short = _conf(tmp_path, CALIBRATION).read_text().replace("delta_alpha", "delta_beta")
    (tmp_path / "short.conf").write_text(short)
    with pytest.raises(InputDataError, match="has no delta_alpha"):
        DHCalibration.from_calibration_conf(tmp_path / "short.conf")
    five = _conf(tmp_path, CALIBRATION).read_text().replace("delta_a = [ 2.5e-05,", "delta_a = [")
    (tmp_path / "five.conf").write_text(five)
    with pytest.raises(ConfigError, match="6 finite numbers"):
        DHCalibration.from_calibration_conf(tmp_path / "five.conf")
    # Another robot's file: a UR10e's link lengths differ from a UR5e's by decimetres.
    ur10e = (
        (tmp_path / "five.conf")
        .read_text()
        .replace("delta_a = [ ", "delta_a = [ 0, -0.187, -0.18, 0, 0, 0 ]  #")
    )
    (tmp_path / "ur10e.conf").write_text(ur10e)
    with pytest.raises(ConfigError, match=r"ur10e.conf: .*another robot model"):
        DHCalibration.from_calibration_conf(tmp_path / "ur10e.conf")
    # The same corrections typed into the TOML by hand are refused as well.
    with pytest.raises(ConfigError, match="another robot model"):
        DHCalibration(delta_a_m=(0.0, -0.187, -0.18, 0.0, 0.0, 0.0))
