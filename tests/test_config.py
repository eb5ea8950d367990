"""Tests for beltgrasp.config: TOML overrides of frozen dataclass configs, unknown keys an error."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from beltgrasp.config import from_dict, load_toml, replace_from_dict, to_dict
from beltgrasp.errors import BeltgraspError, ConfigError

# Defined at module level: the loader resolves the (string) annotations in this module's namespace.


@dataclass(frozen=True)
class MotorConfig:
    ramp_s: float = 0.2
    max_torque_nm: float = 3.0


@dataclass(frozen=True)
class BeltConfig:
    speed_m_s: float = 0.055
    length_m: float = 2.0
    running: bool = True
    motor: MotorConfig = field(default_factory=MotorConfig)

    def __post_init__(self) -> None:
        if self.length_m <= 0.0:
            raise ValueError(f"length_m must be positive, got {self.length_m}")


@dataclass(frozen=True)
class CameraConfig:
    fov_deg: tuple[float, float] = (69.0, 42.0)
    exposures_s: tuple[float, ...] = (0.01,)
    name: str = "d435"
    mode: Literal["rgb", "rgbd"] = "rgbd"
    width_px: int = 640


@dataclass(frozen=True)
class CellConfig:
    belt: BeltConfig = field(default_factory=BeltConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    seed: int = 0
    cache_dir: Path | None = None
    label: str | None = None


def test_empty_table_gives_the_defaults() -> None:
    assert from_dict(CellConfig, {}) == CellConfig()


def test_overrides_top_level_and_nested_fields() -> None:
    cfg = from_dict(CellConfig, {"seed": 3, "belt": {"speed_m_s": 0.11}, "camera": {"mode": "rgb"}})
    assert cfg.seed == 3
    assert cfg.belt.speed_m_s == 0.11
    assert cfg.camera.mode == "rgb"
    # Everything not named keeps its default.
    assert cfg.belt.length_m == 2.0
    assert cfg.belt.motor == MotorConfig()
    assert cfg.camera.fov_deg == (69.0, 42.0)


def test_nested_tables_merge_into_an_existing_instance() -> None:
    base = CellConfig(belt=BeltConfig(speed_m_s=0.11, length_m=3.0, motor=MotorConfig(ramp_s=0.5)), seed=9)
    cfg = replace_from_dict(base, {"belt": {"motor": {"max_torque_nm": 5.0}}})
    assert cfg.belt.motor == MotorConfig(ramp_s=0.5, max_torque_nm=5.0)
    assert cfg.belt.speed_m_s == 0.11  # from the instance, not the class default
    assert cfg.belt.length_m == 3.0
    assert cfg.seed == 9
    assert base.belt.motor.max_torque_nm == 3.0  # the original is untouched


def test_values_are_coerced() -> None:
    cfg = from_dict(
        CellConfig,
        {
            "belt": {"speed_m_s": 1},  # TOML integer for a float field
            "camera": {"fov_deg": [70, 43.5], "exposures_s": [0.01, 0.02, 0.04]},
            "cache_dir": "/tmp/cache",
            "label": "run-1",
        },
    )
    assert cfg.belt.speed_m_s == 1.0 and isinstance(cfg.belt.speed_m_s, float)
    assert cfg.camera.fov_deg == (70.0, 43.5)
    assert cfg.camera.exposures_s == (0.01, 0.02, 0.04)
    assert cfg.cache_dir == Path("/tmp/cache")
    assert cfg.label == "run-1"


@pytest.mark.parametrize(
    ("data", "dotted"),
    [
        ({"sed": 1}, "sed"),
        ({"belt": {"sped_m_s": 0.1}}, "belt.sped_m_s"),
        ({"belt": {"motor": {"ramp": 0.1}}}, "belt.motor.ramp"),
        ({"camera": {"fov_deg": [69.0, 42.0], "fov": 1}}, "camera.fov"),
    ],
)
def test_unknown_key_raises_naming_the_full_dotted_key(data: dict, dotted: str) -> None:
    with pytest.raises(ConfigError) as info:
        from_dict(CellConfig, data)
    assert f"'{dotted}'" in str(info.value)
    assert "unknown" in str(info.value)


def test_unknown_key_message_lists_the_known_keys() -> None:
    with pytest.raises(ConfigError, match="length_m, motor, running, speed_m_s"):
        from_dict(CellConfig, {"belt": {"sped_m_s": 0.1}})


@pytest.mark.parametrize(
    ("data", "dotted"),
    [
        ({"belt": {"speed_m_s": "fast"}}, "belt.speed_m_s"),
        ({"belt": {"speed_m_s": True}}, "belt.speed_m_s"),  # a bool is not a number here
        ({"belt": {"running": 1}}, "belt.running"),
        ({"belt": {"motor": {"ramp_s": [0.2]}}}, "belt.motor.ramp_s"),
        ({"belt": 0.1}, "belt"),  # a scalar where a table belongs
        ({"seed": 1.5}, "seed"),
        ({"seed": False}, "seed"),
        ({"camera": {"name": 435}}, "camera.name"),
        ({"camera": {"mode": "depth"}}, "camera.mode"),
        ({"camera": {"width_px": "640"}}, "camera.width_px"),
        ({"camera": {"fov_deg": [69.0]}}, "camera.fov_deg"),
        ({"camera": {"fov_deg": 69.0}}, "camera.fov_deg"),
        ({"camera": {"fov_deg": [69.0, "wide"]}}, "camera.fov_deg[1]"),
        ({"camera": {"exposures_s": [0.01, "x"]}}, "camera.exposures_s[1]"),
        ({"cache_dir": 5}, "cache_dir"),
        ({"label": 5}, "label"),
    ],
)
def test_wrong_type_raises_naming_the_key(data: dict, dotted: str) -> None:
    with pytest.raises(ConfigError) as info:
        from_dict(CellConfig, data)
    assert f"'{dotted}'" in str(info.value)


def test_validation_in_post_init_becomes_a_config_error() -> None:
    with pytest.raises(ConfigError, match=r"belt.*length_m must be positive"):
        from_dict(CellConfig, {"belt": {"length_m": -1.0}})


def test_config_error_is_a_beltgrasp_error_and_a_value_error() -> None:
    with pytest.raises(BeltgraspError):
        from_dict(CellConfig, {"nope": 1})
    with pytest.raises(ValueError):
        from_dict(CellConfig, {"nope": 1})


def test_from_dict_rejects_a_non_dataclass() -> None:
    with pytest.raises(TypeError):
        from_dict(dict, {})  # type: ignore[type-var]


def test_load_toml_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "cell.toml"
    path.write_text(
        'seed = 4\nlabel = "fast belt"\n\n[belt]\nspeed_m_s = 0.11\n\n[belt.motor]\nramp_s = 0.3\n\n'
        "[camera]\nfov_deg = [58.0, 87.0]\n",
        encoding="utf-8",
    )
    cfg = from_dict(CellConfig, load_toml(path))
    assert cfg == CellConfig(
        belt=BeltConfig(speed_m_s=0.11, motor=MotorConfig(ramp_s=0.3)),
        camera=CameraConfig(fov_deg=(58.0, 87.0)),
        seed=4,
        label="fast belt",
    )
    # load_toml takes a str as well as a Path.
    assert load_toml(str(path)) == load_toml(path)


def test_to_dict_round_trips_through_from_dict() -> None:
    cfg = CellConfig(camera=CameraConfig(exposures_s=(0.01, 0.03)), cache_dir=Path("/x/y"), seed=2)
    plain = to_dict(cfg)
    assert plain["cache_dir"] == "/x/y"
    assert plain["camera"]["fov_deg"] == [69.0, 42.0]
    assert from_dict(CellConfig, plain) == cfg
    assert dataclasses.asdict(from_dict(CellConfig, plain)) == dataclasses.asdict(cfg)


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(missing)
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path)  # a directory is not a config file


@pytest.mark.parametrize(
    "content",
    [b"seed = \n", b"[belt\nspeed_m_s = 1\n", b"seed = 1\nseed = 2\n", b'label = "\xff\xfe"\n'],
)
def test_bad_toml_is_a_config_error(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "bad.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match="not valid TOML") as info:
        load_toml(path)
    assert str(path) in str(info.value)
