"""The ``beltgrasp`` command."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from beltgrasp.errors import BeltgraspError

if TYPE_CHECKING:
    from beltgrasp.world.config import WorkcellConfig

log = logging.getLogger("beltgrasp")


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )


def _workcell_config(args: argparse.Namespace) -> WorkcellConfig:
    from beltgrasp.config import from_dict, load_toml
    from beltgrasp.world.config import WorkcellConfig

    data = load_toml(args.config) if getattr(args, "config", None) else {}
    return from_dict(WorkcellConfig, data)


def _cmd_scene(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.scene import run_scene
    from beltgrasp.objects.database import open_database

    result = run_scene(
        Path(args.out),
        open_database(args.database),
        speed_m_s=args.speed_cm_s / 100.0,
        seconds=args.seconds,
        seed=args.seed,
        config=_workcell_config(args),
    )
    for o in result["objects"]:
        dx = o["displacement_m"][0]
        log.info("%-28s moved %+.4f m along x%s", o["name"], dx, "" if o["on_belt"] else "  (left the belt)")
    log.info("wrote %s", ", ".join(sorted(p.name for p in Path(args.out).iterdir())))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job on the built-in defaults."""
    args.speed_cm_s = 11.0
    args.seconds = 3.0
    args.seed = 0
    args.database = "builtin"
    args.config = None
    log.info("beltgrasp demo: the workcell twin (scene) into %s", args.out)
    return _cmd_scene(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    p = argparse.ArgumentParser(
        prog="beltgrasp",
        description="Grasping moving objects in dense clutter on a conveyor belt (UR5e, 2F-140, D435).",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("--database", default="builtin", help="object database: 'builtin' or a YCB folder")
        sp.add_argument("--config", type=Path, default=None, help="TOML file overriding workcell settings")

    sp = sub.add_parser("scene", help="build the workcell, take the observation views, run the belt")
    sp.add_argument("--out", required=True, help="output directory")
    sp.add_argument("--speed-cm-s", type=float, default=11.0, help="belt speed in cm/s (default 11)")
    sp.add_argument("--seconds", type=float, default=3.0, help="simulated seconds of belt motion (default 3)")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    common(sp)
    sp.set_defaults(func=_cmd_scene)

    sp = sub.add_parser("demo", help="the main job on the built-in defaults (the README's first command)")
    sp.add_argument("--out", default="out/demo", help="output directory (default out/demo)")
    sp.set_defaults(func=_cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``beltgrasp`` console script."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    args = build_parser().parse_args(argv)
    _setup_logging(args.verbose)
    try:
        return int(args.func(args))
    except BeltgraspError as exc:
        log.error("%s", exc)
        return 2
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
