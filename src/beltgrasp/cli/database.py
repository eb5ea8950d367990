"""``beltgrasp database prepare``: every model's mesh, grasps, features and pre-screen descriptors, cached.

The offline work of the paper's database, done once and stored on disk
(:func:`beltgrasp.pipeline.prepare.prepare_database`). Episodes and sweeps prepare the database too,
before their belts start, so this command is never required; it does the work ahead of time (the
58 YCB scans take about a minute the first time) and says what is missing or broken.
"""

from __future__ import annotations

import argparse
import json
import logging

from beltgrasp.cli.common import common, positive_int, settings_from

log = logging.getLogger("beltgrasp")


def _cmd_prepare(args: argparse.Namespace) -> int:
    from beltgrasp.objects import open_database
    from beltgrasp.paths import cache_dir
    from beltgrasp.pipeline.prepare import prepare_database
    from beltgrasp.robot.gripper import gripper_preset

    settings = settings_from(args)
    database = open_database(args.database)  # a bad --database fails here, saying what to pass
    gripper = gripper_preset(args.gripper or settings.cell.gripper)
    log.info(
        "preparing %s (%d models) for the %s -> %s",
        args.database,
        len(args.model) if args.model else len(database),
        gripper.name,
        cache_dir(),
    )
    prep = prepare_database(
        args.database if args.workers > 1 else database,
        settings.pipeline,
        gripper,
        model_ids=args.model or None,
        workers=args.workers,
        progress=not args.json,
    )
    if args.json:
        print(json.dumps(prep.to_json(), indent=1))
    else:
        for m in prep.models:
            parts = ", ".join(f"{k} {v}" for k, v in m.sources.items() if v != "memory")
            status = f"FAILED: {m.error}" if m.error else f"{m.n_grasps:4d} grasps  {parts}"
            print(f"{m.model_id:32s} {m.seconds:6.2f} s  {status}")
        print(prep.summary())
    return 1 if prep.failed else 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``database prepare`` to the main parser's sub-commands."""
    dp = sub.add_parser("database", help="the object database: prepare it ahead of the episodes")
    dsub = dp.add_subparsers(dest="database_command", required=True)
    sp = dsub.add_parser(
        "prepare",
        help="compute and cache every model's mesh, grasps, registration features and pre-screen "
        "descriptors (episodes and sweeps also do this, before their belts start)",
    )
    sp.add_argument("--model", action="append", default=[], help="only this model (repeatable)")
    sp.add_argument("--gripper", default=None, help="gripper preset (default: the config's [cell] gripper)")
    sp.add_argument(
        "--prescreen",
        choices=("offline", "llm", "none"),
        default=None,
        help="pre-screener the episodes will use (default: the config's)",
    )
    sp.add_argument(
        "--workers", type=positive_int, default=1, help="processes (default 1: prepare in this one)"
    )
    sp.add_argument("--json", action="store_true", help="print the preparation record as JSON")
    common(sp)
    sp.set_defaults(func=_cmd_prepare)
