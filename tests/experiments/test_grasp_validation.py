"""Physical check: the top-ranked grasps of built-in models hold in the simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from beltgrasp.experiments.grasp_validation import ValidationConfig, _lowest_box_point_z, validate_grasps
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.cache import load_or_plan
from beltgrasp.objects import open_database
from beltgrasp.robot.gripper import ROBOTIQ_2F140


@pytest.fixture(scope="module")
def soup(tmp_path_factory: pytest.TempPathFactory):
    model = open_database("builtin").get("005_tomato_soup_can")
    root: Path = tmp_path_factory.mktemp("grasp-cache")
    return model, load_or_plan(model, ROBOTIQ_2F140, AntipodalConfig(), root=root).grasps


def test_top_grasps_of_the_soup_can_hold(soup) -> None:
    model, grasps = soup
    result = validate_grasps(model, grasps, 3)
    assert result.n_executed == 3
    assert result.n_held == 3, result.to_dict()["trials"]
    d = result.to_dict()
    assert {"model", "n", "held", "fraction_held"} <= set(d)
    assert d["fraction_held"] == 1.0
    # Grasps skipped before the executed ones are the ones the rig cannot execute, with a reason.
    skipped = [t for t in result.trials if not t.executed]
    assert all(t.outcome in ("from_below", "hits_belt", "unreachable") for t in skipped)
    executed = [t for t in result.trials if t.executed]
    assert all(t.rise_m >= ValidationConfig().min_rise_m for t in executed)


def test_grasps_from_below_or_into_the_belt_are_skipped(soup) -> None:
    _, grasps = soup
    cfg = ValidationConfig()
    up = grasps.approach_dirs[:, 2] > 0.5
    assert up.any()
    # A grasp whose approach points up is screened out before any simulation.
    from beltgrasp.experiments.grasp_validation import _plan_trial
    from beltgrasp.robot.kinematics import UR5eKinematics

    kin = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
    i = int(np.flatnonzero(up)[0])
    reason, _, _ = _plan_trial(
        grasps.T_frame_grasp[i], float(grasps.width_m[i]), ROBOTIQ_2F140, kin, np.zeros(6), cfg
    )
    assert reason == "from_below"
    # The box test: a TCP at the belt surface puts the fingertips below it.
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    assert _lowest_box_point_z(T, ROBOTIQ_2F140, 0.08) == pytest.approx(-ROBOTIQ_2F140.pad_length_m / 2.0)


@pytest.mark.slow
@pytest.mark.parametrize("model_id", ["005_tomato_soup_can", "004_sugar_box", "006_mustard_bottle"])
def test_thirty_top_grasps_hold_85_percent(model_id: str, tmp_path: Path) -> None:
    model = open_database("builtin").get(model_id)
    grasps = load_or_plan(model, ROBOTIQ_2F140, AntipodalConfig(), root=tmp_path).grasps
    result = validate_grasps(model, grasps, 30)
    assert result.n_executed == 30
    assert result.fraction_held >= 0.85, result.counts
