"""The ``beltgrasp`` command: one sub-command tree, each leaf a function of the parsed arguments.

``beltgrasp.cli.episode`` holds the episode commands (``run``, ``demo``, ``scene``, ``scenarios``,
``speed``, ``match``, ``plan``), ``beltgrasp.cli.grasps`` the database's grasps,
``beltgrasp.cli.database`` its preparation and ``beltgrasp.cli.experiment`` the sweeps. Every
command reads the same ``--config`` layout (:mod:`beltgrasp.experiments.settings`); a bad value is one
line and exit status 2.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Sequence

from beltgrasp.errors import BeltgraspError

log = logging.getLogger("beltgrasp")


def _setup_logging(verbose: bool) -> None:
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and docs)."""
    from beltgrasp.cli import calibrate, database, episode, experiment, grasps

    p = argparse.ArgumentParser(
        prog="beltgrasp",
        description="Grasping moving objects in dense clutter on a conveyor belt (UR5e, 2F-140, D435).",
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)
    episode.register(sub)
    grasps.register(sub)
    database.register(sub)
    experiment.register(sub)
    calibrate.register(sub)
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
    except (FileExistsError, NotADirectoryError) as exc:
        # An output folder whose path is taken by a file (``--out`` pointing at one).
        log.error("%s exists and is not a folder: give --out a folder path", exc.filename)
        return 2
    except KeyboardInterrupt:
        log.error("interrupted")
        return 130


if __name__ == "__main__":
    sys.exit(main())
