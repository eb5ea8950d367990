"""SweepConfig: every bad field is a ConfigError naming it; good values are normalised and frozen."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.experiments.sweep_config import PRESCREENS, SweepConfig
from beltgrasp.matching.prescreen import PRESCREEN_KINDS
from beltgrasp.objects.scenarios import ARRANGEMENTS, CLUTTERS, PATTERNS


def test_defaults_are_the_papers_table1() -> None:
    config = SweepConfig()
    assert config.speeds_cm_s == (5.5, 11.0)
    assert (config.patterns, config.clutters, config.arrangements) == (PATTERNS, CLUTTERS, ARRANGEMENTS)
    assert config.episodes == 300
    assert (config.prescreen, config.workers, config.seed, config.videos) == ("offline", None, 0, 3)
    assert PRESCREENS == PRESCREEN_KINDS


def test_values_are_normalised_and_frozen() -> None:
    overrides: dict[str, Any] = {"clock": {"time_measure": "process"}}
    config = SweepConfig(speeds_cm_s=[5.5, 11], patterns=["P2"], config_overrides=overrides)  # type: ignore[arg-type]
    assert config.speeds_cm_s == (5.5, 11.0) and isinstance(config.speeds_cm_s[1], float)
    assert config.patterns == ("P2",)
    overrides["clock"]["time_measure"] = "wall"  # the caller's dict is not the config's
    assert config.config_overrides == {"clock": {"time_measure": "process"}}
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.workers = 4  # type: ignore[misc]


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"workers": 0}, "workers"),
        ({"workers": -2}, "workers"),
        ({"workers": 1.5}, "workers"),
        ({"workers": True}, "workers"),
        ({"speeds_cm_s": ()}, "speeds_cm_s is empty"),
        ({"speeds_cm_s": (5.5, 0.0)}, "positive"),
        ({"speeds_cm_s": (-1.0,)}, "positive"),
        ({"speeds_cm_s": (math.nan,)}, "finite"),
        ({"speeds_cm_s": (math.inf,)}, "finite"),
        ({"speeds_cm_s": ("fast",)}, "numbers"),
        ({"speeds_cm_s": (11, 11.0)}, "repeats 11"),
        ({"patterns": ()}, "patterns is empty"),
        ({"patterns": ("P4",)}, "unknown patterns"),
        ({"patterns": "P1"}, "string"),
        ({"clutters": ("C1", "C1")}, "twice"),
        ({"clutters": ()}, "clutters is empty"),
        ({"arrangements": ("A11",)}, "unknown arrangements"),
        ({"arrangements": ()}, "arrangements is empty"),
        ({"prescreen": "gpt"}, "pre-screener 'gpt'"),
        ({"seed": -1}, "seed"),
        ({"videos": -1}, "videos"),
        ({"targets": 0}, "targets"),
        ({"database": ""}, "database"),
        ({"ray_address": ""}, "ray_address"),
        ({"config_overrides": {"pipeline": {"no_such_stage": 1}}}, "pipeline.no_such_stage"),
        ({"config_overrides": ["x"]}, "config_overrides"),
    ],
)
def test_bad_fields_are_config_errors_naming_them(changes: dict[str, Any], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SweepConfig(**changes)


def test_object_families_and_their_databases() -> None:
    config = SweepConfig(objects=("builtin", "real", "real"), patterns=("P1",), clutters=("C1",))
    assert config.objects == ("builtin", "real")
    assert config.episodes == 2 * 2 * 10
    assert config.database_of("builtin") == "builtin" and config.database_of("real") == "ycb"
    assert SweepConfig(database="/y", objects=("real",)).database_of("real") == "/y"
    assert SweepConfig(databases={"real": "/y"}).database_of("builtin") == "builtin"
    for bad, match in (
        ({"objects": ()}, "objects"),
        ({"objects": ("scans",)}, "objects"),
        ({"objects": "real"}, "objects"),
        ({"databases": {"scans": "/y"}}, "databases"),
        ({"databases": {"real": ""}}, "databases"),
    ):
        with pytest.raises(ConfigError, match=match):
            SweepConfig(**bad)  # type: ignore[arg-type]
