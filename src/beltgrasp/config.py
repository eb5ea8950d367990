"""Stage configs: frozen dataclasses loaded from TOML, with unknown keys an error.

Every stage owns one frozen dataclass with the paper's values as defaults and units in its field names.
A TOML file overrides any field; a table nests a sub-config. Unknown keys raise :class:`ConfigError`
naming the full dotted key, so a typo never silently falls back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

from beltgrasp.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

T = TypeVar("T")


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _coerce(value: Any, tp: Any, key: str) -> Any:
    """Convert a TOML value to the annotated field type, or raise naming the key."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        errors = []
        for member in members:
            try:
                return _coerce(value, member, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(f"config key '{key}': {value!r} fits none of {members} ({'; '.join(errors)})")
    if _is_dataclass_type(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{key}' must be a table, got {type(value).__name__}")
        return from_dict(tp, value, prefix=f"{key}.")
    if origin in (tuple,):
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{key}' must be a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(args) != len(value):
            raise ConfigError(f"config key '{key}' must have {len(args)} entries, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin is typing.Literal:
        allowed = typing.get_args(tp)
        if value not in allowed:
            raise ConfigError(f"config key '{key}' must be one of {list(allowed)}, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key '{key}' must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"config key '{key}' must be a finite number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key '{key}' must be an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"config key '{key}' must be true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{key}' must be a string, got {value!r}")
        return value
    if tp is Path:
        if not isinstance(value, str):
            raise ConfigError(f"config key '{key}' must be a path string, got {value!r}")
        return Path(value)
    return value


def from_dict(cls: type[T], data: dict[str, Any], prefix: str = "") -> T:
    """Build config dataclass ``cls`` from its defaults with the fields in ``data`` overridden.

    Args:
        cls: a frozen dataclass type whose fields all have defaults.
        data: mapping of field name to value; nested dataclass fields take nested mappings.
        prefix: dotted path of ``data`` inside the whole config, used in error messages.

    Raises:
        ConfigError: on an unknown key (named in full) or a value of the wrong type.
    """
    if not _is_dataclass_type(cls):
        raise TypeError(f"{cls!r} is not a dataclass")
    return replace_from_dict(cls(), data, prefix=prefix)


def _nested_home(instance: Any, key: str, prefix: str) -> str | None:
    """The dotted path of a sub-config one level down that has a field ``key`` (for a hint), or None."""
    for f in dataclasses.fields(instance):
        child = getattr(instance, f.name)
        is_config = dataclasses.is_dataclass(child) and not isinstance(child, type)
        if is_config and key in {g.name for g in dataclasses.fields(child)}:
            return f"{prefix}{f.name}.{key}"
    return None


def replace_from_dict(instance: T, data: dict[str, Any], prefix: str = "") -> T:
    """Return a copy of config ``instance`` with the fields in ``data`` replaced (nested tables merge)."""
    cls = type(instance)
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(instance)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - fields)
    if unknown:
        hint = _nested_home(instance, unknown[0], prefix)
        raise ConfigError(
            f"unknown config key '{prefix}{unknown[0]}'; known keys here: {', '.join(sorted(fields))}"
            + (f" (did you mean '{hint}'?)" if hint else "")
        )
    changes: dict[str, Any] = {}
    for name, value in data.items():
        current = getattr(instance, name)
        if dataclasses.is_dataclass(current) and not isinstance(current, type) and isinstance(value, dict):
            changes[name] = replace_from_dict(current, value, prefix=f"{prefix}{name}.")
        else:
            changes[name] = _coerce(value, hints[name], f"{prefix}{name}")
    try:
        return dataclasses.replace(instance, **changes)  # type: ignore[type-var]
    except ValueError as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"config '{prefix.rstrip('.') or cls.__name__}': {exc}") from exc


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file, with a clear error when it is missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc


def to_dict(instance: Any) -> dict[str, Any]:
    """A config as plain JSON-able values (for writing next to results)."""
    out = dataclasses.asdict(instance)

    def clean(v: Any) -> Any:
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v

    return clean(out)
