"""What every ``beltgrasp`` command shares: argument types, ``--config`` and ``--database``, the settings."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from beltgrasp.experiments.settings import Settings


def settings_from(args: argparse.Namespace) -> Settings:
    """``--config`` (if given) over the defaults, then the command line's own overrides."""
    from beltgrasp.experiments.settings import load_settings

    overrides: dict[str, Any] = {}
    if getattr(args, "compute_time_scale", None) is not None:
        overrides["clock"] = {"compute_time_scale": args.compute_time_scale}
    if getattr(args, "time_measure", None):
        overrides.setdefault("clock", {})["time_measure"] = args.time_measure
    if getattr(args, "prescreen", None):
        overrides.setdefault("pipeline", {})["prescreen"] = {"kind": args.prescreen}
    if getattr(args, "execution", None):
        overrides.setdefault("pipeline", {})["execution"] = {"mode": args.execution}
    if getattr(args, "no_video", False):
        overrides["episode"] = {"record_video": False}
    return load_settings(getattr(args, "config", None), overrides)


def finite_positive(text: str) -> float:
    """argparse type: a finite number above 0 (a belt speed)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number above 0, got {text}")
    return value


def non_negative_int(text: str) -> int:
    """argparse type: an integer 0 or above."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer 1 or above."""
    value = non_negative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be 1 or more, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite number 0 or above."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number 0 or above, got {text}")
    return value


def config_arg(sp: argparse.ArgumentParser) -> None:
    """``--config FILE.toml``: one settings layout for every command (beltgrasp.experiments.settings)."""
    sp.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML settings file ([cell], [cell.belt], [cell.box], [camera], [arm], [sim], [clock], "
        "[pipeline.*], [episode]); an unknown key is an error",
    )


def database_arg(sp: argparse.ArgumentParser) -> None:
    """``--database builtin|DIR``."""
    sp.add_argument("--database", default="builtin", help="object database: 'builtin' or a YCB folder")


def common(sp: argparse.ArgumentParser) -> None:
    """``--database`` and ``--config``."""
    database_arg(sp)
    config_arg(sp)


def cell_settings(args: argparse.Namespace, may_be_new: bool = False) -> tuple[Settings, Path | None]:
    """The settings of the cell's TOML, given as ``--cell FILE`` or ``--config FILE`` (once), and its path.

    With ``may_be_new`` a file that does not exist yet gives the defaults (a calibration creates it).

    Raises:
        ConfigError: both flags were given.
    """
    from beltgrasp.errors import ConfigError

    if args.cell is not None and args.config is not None:
        raise ConfigError("give the cell's TOML once: --cell FILE (or its other name, --config FILE)")
    path = args.cell if args.cell is not None else args.config
    path = None if path is None else Path(path)
    args.config = None if path is None or (may_be_new and not path.exists()) else path
    return settings_from(args), path
