"""``beltgrasp grasps {plan,show,validate,stats}``: the database's antipodal grasps."""

from __future__ import annotations

import argparse
import json
import logging
from dataclasses import replace

from beltgrasp.cli.common import config_arg, settings_from
from beltgrasp.grasping.database_grasps import (
    DEFAULT_WORKERS,
    database_spec,
    grasp_stats,
    plan_database,
    show_model,
)

log = logging.getLogger(__name__)


def _add_database_args(sp: argparse.ArgumentParser) -> None:
    config_arg(sp)
    sp.add_argument("--database", default="builtin", help="object database: 'builtin' or a YCB folder")
    sp.add_argument(
        "--ycb-root", default=None, help="a YCB folder (<root>/<name>/google_16k); overrides --database"
    )
    sp.add_argument(
        "--cache-dir", default=None, help="cache root (default $BELTGRASP_CACHE_DIR or ~/.cache/beltgrasp)"
    )


def _gripper(args: argparse.Namespace) -> str:
    """``--gripper``, else the config's ``[cell] gripper``."""
    return str(args.gripper or settings_from(args).cell.gripper)


def _cmd_plan(args: argparse.Namespace) -> int:
    cfg = settings_from(args).pipeline.antipodal
    if args.friction_cone_deg is not None:
        cfg = replace(cfg, friction_cone_deg=args.friction_cone_deg)
    res = plan_database(
        args.database, args.ycb_root, _gripper(args), cfg, args.workers, args.cache_dir, args.model or None
    )
    if args.json:
        print(json.dumps(res, indent=1))
    else:
        for model_id, r in res.items():
            status = "planned" if r.get("planned") else "cached"
            extra = f"  ({r['shortfall']})" if r.get("shortfall") else ""
            print(f"{model_id:32s} {r.get('n_grasps', 0):5d} grasps  {status}{extra}")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    res = show_model(
        args.model, args.out, args.database, args.ycb_root, _gripper(args), args.n, args.cache_dir
    )
    log.info("drew %d of %d grasps of %s to %s", res["n_drawn"], res["n_grasps"], res["model"], res["out"])
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.grasp_validation import validate_model

    settings = settings_from(args)
    res = validate_model(
        args.model,
        args.n,
        database_spec(args.database, args.ycb_root),
        args.cache_dir,
        args.details,
        settings.workcell,
        settings.pipeline,
    )
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['model']}: held {res['held']} of {res['n']} ({res['fraction_held']:.0%})")
    return 0


def _cmd_stats(args: argparse.Namespace) -> int:
    res = grasp_stats(args.database, args.ycb_root, _gripper(args), args.workers, args.cache_dir)
    if args.json:
        print(json.dumps(res))
    else:
        for model_id, n in res.items():
            print(f"{model_id:32s} {n:5d}")
    return 0


def register(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse.ArgumentParser:
    """Add ``grasps {plan,show,validate,stats}`` to the main parser's sub-commands.

    Each leaf sets ``func`` (namespace -> exit status).
    """
    gp = subparsers.add_parser("grasps", help="antipodal grasp pre-planning on database models")
    sub = gp.add_subparsers(dest="grasps_command", required=True)

    sp = sub.add_parser("plan", help="plan (or load from the cache) the grasps of every model")
    _add_database_args(sp)
    sp.add_argument("--gripper", default=None, help="gripper preset (default: the config's [cell] gripper)")
    sp.add_argument("--workers", type=int, default=DEFAULT_WORKERS, help="processes (default 2)")
    sp.add_argument("--model", action="append", default=[], help="only this model (repeatable)")
    sp.add_argument("--friction-cone-deg", type=float, default=None, help="friction cone half-angle")
    sp.add_argument("--json", action="store_true", help="print the per-model results as JSON")
    sp.set_defaults(func=_cmd_plan)

    sp = sub.add_parser("show", help="draw a model with its grasps to a PNG")
    sp.add_argument("model", help="model id, e.g. 005_tomato_soup_can")
    sp.add_argument("--out", required=True, help="output PNG file")
    sp.add_argument("--n", type=int, default=30, help="grasps to draw, best first (default 30)")
    sp.add_argument("--gripper", default=None, help="gripper preset (default: the config's [cell] gripper)")
    _add_database_args(sp)
    sp.set_defaults(func=_cmd_show)

    sp = sub.add_parser(
        "validate", help="execute a model's top grasps in the simulator; report the fraction held"
    )
    sp.add_argument("--model", required=True, help="model id, e.g. 005_tomato_soup_can")
    sp.add_argument("--n", type=int, default=30, help="grasps to execute (default 30)")
    sp.add_argument(
        "--json", action="store_true", help="print one JSON object: model, n, held, fraction_held"
    )
    sp.add_argument("--details", action="store_true", help="add outcome counts and per-grasp trials")
    _add_database_args(sp)
    sp.set_defaults(func=_cmd_validate)

    sp = sub.add_parser("stats", help="number of grasps per model")
    sp.add_argument("--json", action="store_true", help="print {model id: number of grasps}")
    sp.add_argument("--gripper", default=None, help="gripper preset (default: the config's [cell] gripper)")
    sp.add_argument("--workers", type=int, default=DEFAULT_WORKERS, help="processes (default 2)")
    _add_database_args(sp)
    sp.set_defaults(func=_cmd_stats)
    return gp
