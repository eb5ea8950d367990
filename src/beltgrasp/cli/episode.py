"""The episode commands: ``scene``, ``scenarios``, ``speed``, ``run``, ``match``, ``plan`` and ``demo``."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from beltgrasp.cli.common import (
    cell_settings,
    common,
    config_arg,
    finite_positive,
    non_negative_float,
    non_negative_int,
    positive_int,
    settings_from,
)

if TYPE_CHECKING:
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects.database import ObjectDatabase

log = logging.getLogger("beltgrasp")


def belt_speed_cm_s(args: argparse.Namespace, settings: Settings) -> float:
    """``--speed-cm-s``, or the configured belt's running speed when it is not given."""
    if getattr(args, "speed_cm_s", None) is not None:
        return float(args.speed_cm_s)
    return 100.0 * settings.cell.belt.speed_m_s


def _cmd_scene(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.scene import run_scene
    from beltgrasp.objects import open_database

    settings = settings_from(args)
    placed = None
    if getattr(args, "scenario", None):
        from beltgrasp.experiments.scenarios import load_scenario

        placed = load_scenario(args.scenario, settings.workcell).placed()
    result = run_scene(
        Path(args.out),
        open_database(args.database),
        speed_m_s=belt_speed_cm_s(args, settings) / 100.0,
        seconds=args.seconds,
        seed=args.seed,
        config=settings.workcell,
        placed=placed,
        pipeline=settings.pipeline,
    )
    for o in result["objects"]:
        dx = o["displacement_m"][0]
        log.info("%-28s moved %+.4f m along x%s", o["name"], dx, "" if o["on_belt"] else "  (left the belt)")
    log.info("wrote %s", ", ".join(sorted(p.name for p in Path(args.out).iterdir())))
    return 0


def _scans_arg(sp: argparse.ArgumentParser) -> None:
    sp.add_argument(
        "--database",
        default=None,
        help="real-scan scenarios: the YCB folder their scans come from (default: shared/ycb beside the "
        "checkout)",
    )


def _scans(args: argparse.Namespace) -> ObjectDatabase | None:
    from beltgrasp.objects import open_database

    return open_database(args.database) if getattr(args, "database", None) else None


def _cmd_scenarios_list(args: argparse.Namespace) -> int:
    from beltgrasp.objects.scenarios import scenario_ids

    print("\n".join(scenario_ids(args.objects)))
    return 0


def _cmd_scenarios_show(args: argparse.Namespace) -> int:
    import json

    import imageio.v3 as iio

    from beltgrasp.experiments.scenarios import load_scenario
    from beltgrasp.objects.scenarios import neighbour_gaps_m
    from beltgrasp.world.sim import SimWorld

    cfg = settings_from(args).workcell
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario = load_scenario(args.scenario, cfg, database=_scans(args))
    data = scenario.to_json()
    gaps = neighbour_gaps_m(scenario)
    for entry, gap in zip(data["objects"], gaps, strict=True):
        entry["nearest_gap_m"] = round(float(gap), 5)
    (out / "scenario.json").write_text(json.dumps(data, indent=2))
    with SimWorld(cfg, scenario.placed()) as world:
        center = np.mean([o.T_world_object[:3, 3] for o in scenario.objects], axis=0)
        iio.imwrite(
            out / "scenario.png", world.render_lookat(center + np.array([0.0, 0.0, 0.05]), 0.75, 60.0, -45.0)
        )
        iio.imwrite(out / "scenario_top.png", world.render_lookat(center, 0.6, 90.0, -89.9))
    for o, gap in zip(scenario.objects, gaps, strict=True):
        log.info("%-6s %-24s %-7s nearest gap %.1f mm", o.name, o.model.model_id, o.model.category, gap * 1e3)
    log.info("wrote %s/scenario.json, scenario.png, scenario_top.png", out)
    return 0


def _cmd_scenarios_sheet(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from beltgrasp.experiments.scenario_views import contact_sheet
    from beltgrasp.experiments.scenarios import load_scenario
    from beltgrasp.objects.scenarios import scenario_ids

    cfg = settings_from(args).workcell
    ids = scenario_ids(args.objects)
    scans = _scans(args)
    scenarios = [
        load_scenario(i, cfg, database=scans)
        for i in tqdm(ids, desc="arranging and settling", unit="scenario")
    ]
    contact_sheet(scenarios, Path(args.out), cfg.belt)
    log.info("wrote %s (%d scenarios)", args.out, len(scenarios))
    return 0


def _cmd_speed(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.speed_study import run_speed_study

    scenarios = [t.strip() for t in args.scenarios.split(",") if t.strip()] if args.scenarios else None
    settings = settings_from(args)
    r = run_speed_study(
        Path(args.out),
        belt_speed_cm_s(args, settings),
        args.trials,
        scenarios=scenarios,
        settings=settings,
        database=args.database,
    )
    log.info(
        "truth %.2f cm/s (clutter %.3f): eq. 2 %.3f ± %.3f, ours %.3f ± %.3f cm/s; p_2 error max %.1f mm",
        r["truth_cm_s"],
        r["clutter_truth_cm_s"],
        r["eq2"]["mean_cm_s"],
        r["eq2"]["std_cm_s"],
        r["ours"]["mean_cm_s"],
        r["ours"]["std_cm_s"],
        1e3 * r["p2_error_m_max"],
    )
    if "paper" in r:
        log.info("paper: %.2f ± %.2f cm/s", r["paper"]["mean_cm_s"], r["paper"]["std_cm_s"])
    log.info("wrote %s/speed.json and speed.png", args.out)
    return 0


def _cmd_run_real(args: argparse.Namespace) -> int:
    from beltgrasp.errors import ConfigError
    from beltgrasp.experiments.real_cell import real_segmenter, run_on_cell
    from beltgrasp.objects import open_database
    from beltgrasp.pipeline.prepare import prepare_database
    from beltgrasp.robot.gripper import gripper_preset

    settings, _ = cell_settings(args)
    if args.recording:
        settings = settings.with_overrides({"real": {"camera": {"recording": args.recording}}})
    if not args.dry_run and settings.real.camera.recording:
        raise ConfigError(
            "a recording cannot drive a real run: add --dry-run, or clear [real.camera] recording"
        )
    if not args.dry_run and not settings.real.arm.host:
        raise ConfigError("[real.arm] host is empty: set it in --cell FILE to the UR controller's address")
    real_segmenter(args.segmenter, settings)  # a bad --segmenter fails before any device is touched
    database = open_database(args.database)
    # The real belt does not wait: the database is prepared before anything starts.
    prepare_database(database, settings.pipeline, gripper_preset(settings.cell.gripper), progress=True)
    targets = 2 if args.targets is None else args.targets
    out = Path(args.out)
    what = "dry run (nothing is sent to the arm or the gripper)" if args.dry_run else "RUN ON THE REAL CELL"
    log.info("%s -> %s", what, out)
    record = run_on_cell(settings, database, out, args.segmenter, targets, dry_run=args.dry_run)
    log.info(
        "detected %d, matched %d, planned %d%s",
        record["n_detected"],
        sum(1 for m in record["matches"] if m.get("reference")),
        0 if record["plan"] is None else len(record["plan"]["sequence"]),
        f"; stopped: {record['error']}" if record["error"] else "",
    )
    if args.dry_run:
        log.info(
            "%d motions checked against the safety envelope and not sent", len(record["motions_not_sent"])
        )
    log.info("wrote %s in %s", ", ".join(["cycle.json", *record["pictures"]]), out)
    return 0 if record["error"] is None else 1


def _cmd_run(args: argparse.Namespace) -> int:
    if args.world == "real":
        return _cmd_run_real(args)
    if args.dry_run or args.cell or args.recording:
        from beltgrasp.errors import ConfigError

        raise ConfigError("--dry-run, --cell and --recording are for the real cell: add --world real")
    from beltgrasp.experiments.episode import run_episode
    from beltgrasp.objects import open_database
    from beltgrasp.pipeline.prepare import prepare_database
    from beltgrasp.robot.gripper import gripper_preset

    database = open_database(args.database)
    settings = settings_from(args)
    # The database is prepared offline (grasps, features, descriptors; cached after the first run), as
    # in the paper: here with a progress bar, then again (from memory) by the episode before its belt.
    prepare_database(database, settings.pipeline, gripper_preset(settings.cell.gripper), progress=True)
    speed = belt_speed_cm_s(args, settings)
    log.info("episode %s at %.1f cm/s -> %s", args.scenario, speed, args.out)
    ep = run_episode(args.scenario, speed, database, Path(args.out), args.targets, args.seed, settings)
    for a in ep["attempts"]:
        log.info(
            "attempt on %s: %s (t_p %s s, t_m %s s, wait %s s)",
            a.get("object"),
            a.get("outcome"),
            a.get("t_p"),
            a.get("t_m"),
            a.get("wait"),
        )
    for p in ep.get("passed_over", []):
        log.info("passed over %s: %s", p["object"], p["reason"])
    log.info(
        "targets %d, performed %d (closed on the target %d), successes %d%s",
        ep["targets"],
        ep["performed"],
        ep["closed_on_target"],
        ep["successes"],
        f"; stopped early: {ep['error']}" if ep.get("error") else "",
    )
    rec = settings.episode
    written = ["episode.json", "timeline.png"] + ([rec.video_name] if rec.record_video else [])
    log.info("wrote %s in %s", ", ".join(written), args.out)
    return 0


def _cmd_match(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.inspect import run_match
    from beltgrasp.objects import open_database

    settings = settings_from(args)
    out = run_match(
        Path(args.out),
        args.scenario,
        open_database(args.database),
        belt_speed_cm_s(args, settings),
        settings,
        args.seed,
    )
    for o in out["objects"]:
        log.info(
            "%-8s S_c %.2f -> %-24s S_f %.2f score %.2f %s",
            o["category"],
            o["S_c"],
            o["reference"],
            o["S_f"],
            o["score"],
            o.get("error") or "",
        )
    log.info("wrote %s/match.json and match.png", args.out)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.inspect import run_plan
    from beltgrasp.objects import open_database

    settings = settings_from(args)
    out = run_plan(
        Path(args.out),
        args.scenario,
        open_database(args.database),
        belt_speed_cm_s(args, settings),
        settings,
        args.seed,
    )
    for e in out["plan"]["sequence"]:
        log.info(
            "%d. %-12s P %.3f |G_p| %d |G_u| %d S_c %.2f S_f %.2f%s",
            e["rank"] + 1,
            e["object"],
            e["P"],
            e["G_p"],
            e["G_u"],
            e["S_c"],
            e["S_f"],
            "" if e["reason"] is None else f"  ({e['reason']})",
        )
    for u in out["unplanned"]:
        log.info("not planned: %s (%s)", u["category"], u["reason"])
    log.info("wrote %s/plan.json and plan.png", args.out)
    return 0


_RUN_PARSER: argparse.ArgumentParser | None = None
"""The ``run`` command's parser: the demo takes every one of its defaults from it."""


def _cmd_demo(args: argparse.Namespace) -> int:
    """The main job on the built-in defaults: one episode of the paper's task cycle.

    The episode's settings are ``run``'s own defaults, parsed by its parser, so an option added to
    ``run`` is never missing here (one was: ``--world``, and the demo stopped with an AttributeError).
    """
    assert _RUN_PARSER is not None, "register() builds the run parser"
    # Compute timed by CPU: on a loaded machine the wall clock let the clutter travel on while the
    # process waited for a core, and the demo's outcome depended on the load (1 of 2 placed under
    # two sweeps at 8455f7e, 2 of 2 by CPU time on the same machine).
    run_args = _RUN_PARSER.parse_args(
        ["--scenario", "P1-C2-A1", "--speed-cm-s", "5.5", "--time-measure", "process", "--out", str(args.out)]
    )
    for name, value in vars(run_args).items():
        if name != "func":
            setattr(args, name, value)
    if args.scene_only:
        args.speed_cm_s, args.seconds, args.scenario = 11.0, 3.0, None
        log.info("beltgrasp demo --scene-only: the workcell twin into %s", args.out)
        return _cmd_scene(args)
    log.info("beltgrasp demo: the task cycle on scenario %s at %.1f cm/s", args.scenario, args.speed_cm_s)
    return _cmd_run(args)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the episode commands to the main parser's sub-commands."""
    sp = sub.add_parser("scene", help="build the workcell, take the observation views, run the belt")
    sp.add_argument("--out", required=True, help="output directory")
    sp.add_argument(
        "--speed-cm-s",
        type=finite_positive,
        default=None,
        help="belt speed in cm/s (default: the config's [cell.belt] speed_m_s, 5.5 cm/s)",
    )
    sp.add_argument(
        "--seconds",
        type=non_negative_float,
        default=3.0,
        help="simulated seconds of belt motion (default 3)",
    )
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sp.add_argument("--scenario", default=None, help="scenario id (P1-C1-A1 ...) or scenario file")
    common(sp)
    sp.set_defaults(func=_cmd_scene)

    sc = sub.add_parser("scenarios", help="the paper's 150 clutter scenarios").add_subparsers(
        dest="scenarios_command", required=True
    )
    sp = sc.add_parser("list", help="print the 150 scenario ids")
    sp.add_argument(
        "--objects",
        choices=("builtin", "real"),
        default="builtin",
        help="builtin (parametric novel objects, default) or real (scaled real scans, real-P1-C1-A1)",
    )
    sp.set_defaults(func=_cmd_scenarios_list)
    sp = sc.add_parser("show", help="write scenario.json and pictures of one scenario")
    sp.add_argument(
        "scenario",
        help="scenario id (e.g. P2-C3-A7, or real-P2-C3-A7 for real scans) or a scenario file (.toml/.json)",
    )
    sp.add_argument("--out", required=True, help="output directory")
    _scans_arg(sp)
    config_arg(sp)
    sp.set_defaults(func=_cmd_scenarios_show)
    sp = sc.add_parser("sheet", help="draw a contact sheet of all 150 scenarios from above")
    sp.add_argument("--out", required=True, help="output PNG file")
    sp.add_argument("--objects", choices=("builtin", "real"), default="builtin", help="scenario family")
    _scans_arg(sp)
    config_arg(sp)
    sp.set_defaults(func=_cmd_scenarios_sheet)

    sp = sub.add_parser("speed", help="belt-speed estimation trials (the paper's Fig. 5 right)")
    sp.add_argument(
        "--speed-cm-s",
        type=finite_positive,
        default=None,
        help="belt speed in cm/s (default: the config's [cell.belt] speed_m_s, 5.5 cm/s)",
    )
    sp.add_argument("--trials", type=positive_int, default=10, help="number of trials (default 10)")
    sp.add_argument(
        "--scenarios",
        default=None,
        help="comma-separated scenario ids or files to cycle through (default: patterns, sets and "
        "arrangements varied)",
    )
    sp.add_argument("--out", required=True, help="output directory")
    common(sp)
    sp.set_defaults(func=_cmd_speed)

    global _RUN_PARSER
    sp = sub.add_parser("run", help="one episode of the paper's task cycle (the main job)")
    _RUN_PARSER = sp
    sp.add_argument(
        "--scenario",
        default="P1-C2-A1",
        help="scenario id (P1-C2-A1; real-P1-C2-A1: real scans from --database) or file (default P1-C2-A1)",
    )
    sp.add_argument(
        "--speed-cm-s",
        type=finite_positive,
        default=None,
        help="belt speed in cm/s (default: the config's [cell.belt] speed_m_s, 5.5 cm/s)",
    )
    sp.add_argument(
        "--targets", type=non_negative_int, default=None, help="objects to grasp (default 2 at 5.5, 1 at 11)"
    )
    sp.add_argument("--out", default="out/run", help="output directory (default out/run)")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sp.add_argument("--prescreen", choices=("offline", "llm", "none"), default=None, help="pre-screener")
    sp.add_argument(
        "--compute-time-scale",
        type=non_negative_float,
        default=None,
        help="world seconds charged per compute second (1 default; 0 freezes the world: exact replay)",
    )
    sp.add_argument(
        "--time-measure",
        choices=("wall", "process"),
        default=None,
        help="how compute is timed: wall, or the process's CPU time (load does not change the outcome); "
        "default: the config's [clock] time_measure (wall)",
    )
    sp.add_argument("--no-video", action="store_true", help="skip the episode video")
    sp.add_argument(
        "--execution",
        choices=("closed", "paper"),
        default=None,
        help="closed (ours: look again, check, retry) or paper (open loop after t_2); default: the config's",
    )
    sp.add_argument(
        "--world",
        choices=("sim", "real"),
        default="sim",
        help="sim (the MuJoCo twin, default) or real (the cell in --cell's [real] table)",
    )
    sp.add_argument(
        "--dry-run",
        action="store_true",
        help="real cell: connect only the camera, plan, check every motion against the envelope, send none",
    )
    sp.add_argument(
        "--cell", default=None, help="real cell: the cell's TOML ([cell], [arm], [real]); as --config"
    )
    sp.add_argument("--recording", default=None, help="real cell, dry run: play this RealSense recording")
    sp.add_argument(
        "--segmenter",
        default="geometric",
        help="real cell: geometric (RGB-D, no training; default) or model:<module>:<function>",
    )
    common(sp)
    sp.set_defaults(func=_cmd_run)

    for name, func, text in (
        ("match", _cmd_match, "global detection and similarity matching, as an episode does them"),
        ("plan", _cmd_plan, "matching plus static grasp planning, as an episode does them"),
    ):
        sp = sub.add_parser(name, help=text)
        sp.add_argument(
            "--scenario",
            required=True,
            help="scenario id (P3-C1-A1 ...; real-P3-C1-A1: real scans from --database) or scenario file",
        )
        sp.add_argument(
            "--speed-cm-s",
            type=finite_positive,
            default=None,
            help="belt speed in cm/s (default: the config's [cell.belt] speed_m_s, 5.5 cm/s)",
        )
        sp.add_argument("--out", required=True, help="output directory")
        sp.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
        sp.add_argument("--prescreen", choices=("offline", "llm", "none"), default=None, help="pre-screener")
        sp.add_argument(
            "--compute-time-scale",
            type=non_negative_float,
            default=None,
            help="world seconds per compute second (0: what an episode with the same setting plans)",
        )
        common(sp)
        sp.set_defaults(func=func)

    sp = sub.add_parser("demo", help="the main job on the built-in defaults (the README's first command)")
    sp.add_argument("--out", default="out/demo", help="output directory (default out/demo)")
    sp.add_argument("--scene-only", action="store_true", help="only the workcell scene demo (fast)")
    sp.set_defaults(func=_cmd_demo)
