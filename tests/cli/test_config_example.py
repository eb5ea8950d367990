"""The README's configuration example works for every command that takes ``--config``, and bad values
on the command line are one clear line and exit status 2, before anything is simulated."""

from __future__ import annotations

import argparse
import logging
import re
from pathlib import Path

import pytest

from beltgrasp.cli import build_parser, main
from beltgrasp.cli.common import settings_from

README = Path(__file__).resolve().parents[2] / "README.md"


def _readme_config() -> str:
    section = README.read_text().split("### Configuration", 1)[1]
    match = re.search(r"```toml\n(.*?)```", section, re.S)
    assert match, "README's Configuration section has no TOML example"
    return match.group(1)


def _commands_with_config(
    parser: argparse.ArgumentParser, prefix: tuple[str, ...] = ()
) -> list[tuple[str, ...]]:
    """Every leaf command path that accepts --config."""
    out: list[tuple[str, ...]] = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out += _commands_with_config(sub, (*prefix, name))
    if not out and any("--config" in a.option_strings for a in parser._actions):
        out.append(prefix)
    return out


REQUIRED = {"--out": "x", "--scenario": "P1-C1-A1", "--model": "005_tomato_soup_can", "--episodes": "3"}


def _argv(parser: argparse.ArgumentParser, path: tuple[str, ...], config: Path) -> list[str]:
    sub = parser
    for name in path:
        sub = next(a for a in sub._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    argv = [*path, "--config", str(config)]
    for action in sub._actions:
        if action.required and action.option_strings:
            argv += [action.option_strings[0], REQUIRED[action.option_strings[0]]]
        elif not action.option_strings and action.dest not in ("help",) and action.nargs is None:
            argv.append("P1-C1-A1" if action.dest == "scenario" else "x")
    return argv


def test_the_readme_example_is_valid_for_every_command_with_config(tmp_path: Path) -> None:
    config = tmp_path / "cell.toml"
    config.write_text(_readme_config())
    parser = build_parser()
    commands = _commands_with_config(parser)
    assert {("run",), ("scene",), ("plan",), ("match",), ("speed",), ("experiment", "table1")} <= set(
        commands
    )
    for path in commands:
        args = parser.parse_args(_argv(parser, path, config))
        settings = settings_from(args) if path[0] != "experiment" else None
        if settings is not None:
            assert settings.cell.belt.width_m == 0.45 and settings.cell.gripper == "robotiq_2f85", path
            assert settings.clock.compute_time_scale == 0.0, path


def test_the_experiment_commands_check_the_config_before_running(tmp_path: Path) -> None:
    from beltgrasp.cli.experiment import sweep_config

    config = tmp_path / "cell.toml"
    config.write_text(_readme_config())
    args = build_parser().parse_args(
        ["experiment", "table1", "--out", str(tmp_path / "o"), "--config", str(config)]
    )
    overrides = sweep_config(args).config_overrides
    assert overrides["cell"]["belt"]["width_m"] == 0.45


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--speed-cm-s", "0"], "above 0"),
        (["run", "--speed-cm-s", "-5"], "above 0"),
        (["run", "--speed-cm-s", "nan"], "finite"),
        (["run", "--targets", "-1"], "0 or more"),
        (["speed", "--trials", "0", "--out", "x"], "1 or more"),
    ],
)
def test_bad_numbers_are_one_line_and_exit_2(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and "Traceback" not in "\n".join(err)


def test_an_old_style_config_says_where_the_key_belongs(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    config = tmp_path / "old.toml"
    config.write_text("[belt]\nwidth_m = 0.45\n")
    with caplog.at_level(logging.ERROR):
        rc = main(["run", "--config", str(config), "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "unknown config key 'belt'" in caplog.text and "cell.belt" in caplog.text
    assert not (tmp_path / "o").exists()  # nothing was simulated or written
