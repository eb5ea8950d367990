"""The speed trials in the simulator: one real trial on a chosen scenario, and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.settings import Settings
from beltgrasp.experiments.speed_study import run_speed_study, trial_scenarios


def test_one_trial_on_a_chosen_scenario(tmp_path: Path) -> None:
    # Compute is charged by CPU time, so a loaded machine does not let the clutter pass before the view
    # (under load, wall time charged 17 s to the front of the cycle and the clutter was gone).
    settings = Settings().with_overrides({"clock": {"time_measure": "process"}})
    r = run_speed_study(tmp_path, 11.0, trials=1, scenarios=["P1-C1-A1"], settings=settings)
    (trial,) = r["trials"]
    assert trial["scenario"] == "P1-C1-A1"
    assert trial["ours_cm_s"] == pytest.approx(trial["clutter_truth_cm_s"], rel=0.005)
    assert trial["p_2_error_m"] < 0.005
    assert trial["t_2_s"] > trial["t_1_s"]
    written = json.loads((tmp_path / "speed.json").read_text())
    assert {"truth_cm_s", "eq2", "ours", "p2_error_m_max", "trials"} <= set(written)
    assert {"mean_cm_s", "std_cm_s"} <= set(written["ours"])
    assert (tmp_path / "speed.png").stat().st_size > 10_000


def test_trials_vary_the_scenario_and_bad_counts_are_refused(tmp_path: Path) -> None:
    ids = trial_scenarios(10)
    assert len(set(ids)) == 10
    assert {i.split("-")[0] for i in ids} == {"P1", "P2", "P3"}
    with pytest.raises(InputDataError, match="trials"):
        run_speed_study(tmp_path, 5.5, trials=0)
