"""``beltgrasp experiment ...``: selections, presets, flags to a SweepConfig, the speed summary."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from beltgrasp.cli.experiment import parse_selection, parse_speeds
from beltgrasp.errors import ConfigError
from beltgrasp.experiments.sweep_config import SweepConfig


def test_parse_selection_ranges_and_lists() -> None:
    assert parse_selection("C1-C5", "C") == ["C1", "C2", "C3", "C4", "C5"]
    assert parse_selection("C1,C3", "C") == ["C1", "C3"]
    assert parse_selection("A1-A3,A7,a2", "A") == ["A1", "A2", "A3", "A7"]
    assert parse_selection("P2", "P") == ["P2"]
    assert parse_selection("A1-10", "A") == [f"A{i}" for i in range(1, 11)]
    for bad, prefix in (("C6", "C"), ("C3-C1", "C"), ("X1", "C"), ("C1-", "C"), ("", "P"), ("A0", "A")):
        with pytest.raises(ConfigError):
            parse_selection(bad, prefix)
    assert parse_speeds("5.5,11") == [5.5, 11.0]
    for bad in ("5.5,fast", "", "-1"):
        with pytest.raises(ConfigError):
            parse_speeds(bad)


def test_experiment_parser_presets_and_speed_summary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from beltgrasp.cli import experiment as commands
    from beltgrasp.experiments import speed_study

    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        ["experiment", "ablation", "--out", "x", "--clutters", "C1,C3", "--workers", "2"]
    )
    assert (args.preset, args.clutters, args.workers, args.prescreen) == ("ablation", "C1,C3", 2, None)
    assert args.func is commands._cmd_sweep
    assert parser.parse_args(["experiment", "report", "d"]).func is commands._cmd_report

    def fake_study(out_dir: Path, speed_cm_s: float, trials: int = 10, **_: Any) -> dict[str, Any]:
        out_dir.mkdir(parents=True)
        stats = {"mean_cm_s": speed_cm_s * 1.01, "std_cm_s": 0.1}
        return {"clutter_truth_cm_s": speed_cm_s, "eq2": stats, "ours": stats, "p2_error_m_max": 0.002}

    monkeypatch.setattr(speed_study, "run_speed_study", fake_study)
    summary = speed_study.run_speed_trials(tmp_path, [5.5, 20.0], trials=2)
    assert [r["speed_cm_s"] for r in summary["speeds"]] == [5.5, 20.0]
    assert (tmp_path / "5.5").is_dir() and (tmp_path / "20").is_dir()
    assert json.loads((tmp_path / "speed_summary.json").read_text())["trials"] == 2
    assert (tmp_path / "speed_summary.png").is_file()


def test_command_line_becomes_a_sweep_config() -> None:
    import argparse

    from beltgrasp.cli import experiment as commands

    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="command"))
    argv = ["experiment", "speed-study", "--out", "x", "--patterns", "P2", "--arrangements", "A1-A3"]
    argv += ["--seed", "4", "--videos", "0", "--time-measure", "process", "--retry-crashed"]
    config = commands.sweep_config(parser.parse_args(argv))
    assert config == SweepConfig(
        speeds_cm_s=(5.5, 11.0, 16.5, 22.0, 33.0),
        patterns=("P2",),
        arrangements=("A1", "A2", "A3"),
        seed=4,
        videos=0,
        config_overrides={"clock": {"time_measure": "process"}},
        retry_crashed=True,
    )
    ablation = commands.sweep_config(parser.parse_args(["experiment", "ablation", "--out", "x"]))
    assert (ablation.prescreen, ablation.episodes) == ("none", 300)
    with pytest.raises(ConfigError, match="workers"):
        commands.sweep_config(parser.parse_args(["experiment", "table1", "--out", "x", "--workers", "0"]))


# ---------------------------------------------------------------------------------------------- running


def test_soak_flags_are_checked_before_anything_runs(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    from beltgrasp.cli import main

    out = tmp_path / "soak"
    assert main(["experiment", "soak", "--out", str(out), "--episodes", "3", "--faults", "frame_dorp"]) == 2
    assert "unknown fault(s) frame_dorp" in caplog.text and "frame_drop" in caplog.text
    assert main(["experiment", "soak", "--out", str(out), "--episodes", "0"]) == 2
    assert not (out / "episodes.jsonl").exists()


def test_objects_and_per_family_databases_on_the_command_line() -> None:
    import argparse

    from beltgrasp.cli import experiment as commands

    parser = argparse.ArgumentParser()
    commands.register(parser.add_subparsers(dest="command"))
    base = ["experiment", "table1", "--out", "x", "--objects", "builtin,real"]
    both = commands.sweep_config(parser.parse_args(base))
    assert both.objects == ("builtin", "real") and both.episodes == 600
    assert (both.database_of("builtin"), both.database_of("real")) == ("builtin", "ycb")
    pairs = commands.sweep_config(parser.parse_args([*base, "--database", "real=/data/ycb"]))
    assert (pairs.database_of("builtin"), pairs.database_of("real")) == ("builtin", "/data/ycb")
    one = commands.sweep_config(parser.parse_args([*base, "--database", "/data/ycb"]))
    assert (one.database_of("builtin"), one.database_of("real")) == ("/data/ycb", "/data/ycb")
    assert commands.parse_databases("builtin=builtin,real=../y") == (
        "builtin",
        {"builtin": "builtin", "real": "../y"},
    )
    with pytest.raises(ConfigError, match="--objects"):
        commands.parse_objects("builtin,scans")
    with pytest.raises(ConfigError, match="FAMILY=SPEC"):
        commands.parse_databases("real=")
    with pytest.raises(ConfigError, match="databases maps families"):
        commands.sweep_config(parser.parse_args([*base, "--database", "scans=/data/ycb"]))
