"""``beltgrasp experiment ...``: Table 1, the ablation, the speed study, speed estimation, reports.

The command line's part: presets, selections, and flags to a
:class:`~beltgrasp.experiments.sweep_config.SweepConfig`; the work is :mod:`beltgrasp.experiments`'.

Selections accept lists and ranges: ``--clutters C1-C5``, ``--clutters C1,C3``, ``--arrangements
A1-A3,A7``; speeds are comma-separated cm/s values (``--speeds 5.5,11``).
"""

from __future__ import annotations

import argparse
import logging
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from beltgrasp.errors import ConfigError

if TYPE_CHECKING:
    from beltgrasp.experiments.sweep_config import SweepConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Preset:
    """A named sweep.

    Attributes:
        name: the preset's name (the CLI sub-command).
        speeds_cm_s: belt speeds in [cm/s].
        prescreen: pre-screener kind.
        description: one line for ``--help``.
    """

    name: str
    speeds_cm_s: tuple[float, ...]
    prescreen: str
    description: str


PRESETS: dict[str, Preset] = {
    "table1": Preset(
        "table1", (5.5, 11.0), "offline", "the paper's Table 1: P1-P3 x C1-C5 x A1-A10 at 5.5 and 11 cm/s"
    ),
    "ablation": Preset(
        "ablation", (5.5, 11.0), "none", "Table 1 without the similarity pre-screen (the paper's ablation)"
    ),
    "speed-study": Preset(
        "speed-study",
        (5.5, 11.0, 16.5, 22.0, 33.0),
        "offline",
        "beyond the paper: 5.5-33 cm/s (one target above 11 cm/s)",
    ),
}


_LIMITS = {"P": 3, "C": 5, "A": 10}
_NAMES = {"P": "pattern", "C": "clutter set", "A": "arrangement"}


def parse_selection(text: str, prefix: str) -> list[str]:
    """Ids from a list/range expression: ``"C1-C5"``, ``"C1,C3"``, ``"A1-A3,A7"`` (order kept, no repeats).

    Args:
        text: the expression.
        prefix: "P", "C" or "A".

    Raises:
        ConfigError: a token that is not ``<prefix><n>`` or ``<prefix><n>-<prefix><m>`` within the
            paper's range (P1-P3, C1-C5, A1-A10).
    """
    limit, name = _LIMITS[prefix], _NAMES[prefix]
    token_re = re.compile(rf"^{prefix}(\d+)(?:-{prefix}?(\d+))?$", re.IGNORECASE)
    out: list[str] = []
    for raw in text.split(","):
        token = raw.strip()
        m = token_re.match(token)
        if not m:
            raise ConfigError(
                f"bad {name} selection '{token}' in '{text}': use e.g. {prefix}1, {prefix}1-{prefix}{limit} "
                f"or {prefix}1,{prefix}3"
            )
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) else lo
        if not 1 <= lo <= hi <= limit:
            raise ConfigError(
                f"{name} range '{token}' must lie within {prefix}1-{prefix}{limit}, low to high"
            )
        for i in range(lo, hi + 1):
            if f"{prefix}{i}" not in out:
                out.append(f"{prefix}{i}")
    return out


def parse_speeds(text: str) -> list[float]:
    """Comma-separated positive speeds in cm/s: ``"5.5,11"`` → [5.5, 11.0]."""
    try:
        speeds = [float(t) for t in text.split(",") if t.strip()]
    except ValueError as exc:
        raise ConfigError(f"bad speed list '{text}': use comma-separated cm/s values like 5.5,11") from exc
    if not speeds or any(s <= 0 for s in speeds):
        raise ConfigError(f"bad speed list '{text}': speeds must be positive cm/s values")
    return speeds


def parse_executions(text: str) -> list[str]:
    """Comma-separated executions: ``"closed,paper"`` → ["closed", "paper"] (order kept, no repeats)."""
    from beltgrasp.experiments.metrics import EXECUTIONS

    out = list(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    bad = [e for e in out if e not in EXECUTIONS]
    if not out or bad:
        raise ConfigError(f"bad executions '{text}': use closed, paper or closed,paper")
    return out


def parse_objects(text: str) -> list[str]:
    """Comma-separated object families: ``"builtin,real"`` → ["builtin", "real"] (order kept, no repeats)."""
    from beltgrasp.objects.real_scans import OBJECT_FAMILIES

    out = list(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))
    bad = [f for f in out if f not in OBJECT_FAMILIES]
    if not out or bad:
        raise ConfigError(
            f"bad --objects '{text}': use builtin (parametric novel objects), real (scaled real scans) "
            "or builtin,real"
        )
    return out


def parse_databases(text: str) -> tuple[str, dict[str, str]]:
    """``--database``: one spec for every family, or ``FAMILY=SPEC`` pairs, comma-separated.

    ``"builtin"`` → ("builtin", {}); ``"real=/data/ycb"`` → ("builtin", {"real": "/data/ycb"});
    ``"builtin=builtin,real=../shared/ycb"`` → ("builtin", {"builtin": "builtin", "real": "../shared/ycb"}).
    """
    if "=" not in text:
        return text, {}
    pairs: dict[str, str] = {}
    for token in (t.strip() for t in text.split(",") if t.strip()):
        family, sep, spec = token.partition("=")
        if not sep or not family.strip() or not spec.strip():
            raise ConfigError(
                f"bad --database '{text}': give one database (builtin or a YCB folder) or FAMILY=SPEC "
                "pairs, e.g. real=../shared/ycb or builtin=builtin,real=../shared/ycb"
            )
        pairs[family.strip()] = spec.strip()
    return "builtin", pairs


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The ``Settings`` overrides of ``--config`` and the clock flags (checked by ``SweepConfig``)."""
    from beltgrasp.config import load_toml

    data: dict[str, Any] = load_toml(args.config) if args.config else {}
    clock: dict[str, Any] = {}
    if args.time_measure:
        clock["time_measure"] = args.time_measure
    if args.compute_time_scale is not None:
        clock["compute_time_scale"] = args.compute_time_scale
    if clock:
        data.setdefault("clock", {}).update(clock)
    if getattr(args, "segmenter", None):
        data["segmenter"] = args.segmenter
    return data


def sweep_config(args: argparse.Namespace) -> SweepConfig:
    """The :class:`~beltgrasp.experiments.sweep_config.SweepConfig` of an ``experiment <preset>`` command."""
    from beltgrasp.experiments.sweep_config import SweepConfig

    preset = PRESETS[args.preset]
    database, databases = parse_databases(args.database)
    return SweepConfig(
        speeds_cm_s=tuple(parse_speeds(args.speeds)) if args.speeds else preset.speeds_cm_s,
        patterns=tuple(parse_selection(args.patterns, "P")),
        clutters=tuple(parse_selection(args.clutters, "C")),
        arrangements=tuple(parse_selection(args.arrangements, "A")),
        prescreen=args.prescreen or preset.prescreen,
        workers=args.workers,
        ray_address=args.ray_address,
        database=database,
        databases=databases,
        objects=tuple(parse_objects(args.objects)),
        seed=args.seed,
        videos=args.videos,
        targets=args.targets,
        config_overrides=_overrides(args),
        retry_crashed=args.retry_crashed,
        executions=tuple(parse_executions(args.executions)),
    )


def _cmd_sweep(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.metrics import latest_records, load_records, table1_rows
    from beltgrasp.experiments.report import EPISODES_FILE, table1_markdown
    from beltgrasp.experiments.sweep import run_sweep

    out = Path(args.out)
    result = run_sweep(out, sweep_config(args))
    rows = table1_rows(latest_records(load_records(out / EPISODES_FILE)))
    print(table1_markdown(rows))
    print(
        f"{result.finished} episodes run ({result.crashed} crashed), {result.skipped} already done, "
        f"wall {result.wall_s / 60.0:.1f} min"
    )
    if result.report is not None:
        print(f"wrote {result.report.table_md}, {result.report.table_csv}, {result.report.html}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.report import EPISODES_FILE, render_report

    out = Path(args.dir)
    if not (out / EPISODES_FILE).is_file():
        raise ConfigError(f"{out / EPISODES_FILE} does not exist: point at a sweep folder")
    files = render_report(out, videos=args.videos)
    print(files.table_md.read_text())
    print(f"wrote {files.table_md}, {files.table_csv}, {files.html}")
    return 0


def _cmd_speed(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.settings import load_settings
    from beltgrasp.experiments.speed_study import run_speed_trials

    summary = run_speed_trials(
        Path(args.out), parse_speeds(args.speeds), args.trials, load_settings(args.config)
    )
    for r in summary["speeds"]:
        print(
            f"{r['speed_cm_s']:6.2f} cm/s: eq. 2 {r['eq2']['mean_cm_s']:.3f} ± {r['eq2']['std_cm_s']:.3f}, "
            f"ours {r['ours']['mean_cm_s']:.3f} ± {r['ours']['std_cm_s']:.3f} cm/s"
        )
    print(f"wrote {args.out}/speed_summary.json and speed_summary.png")
    return 0


def _cmd_soak(args: argparse.Namespace) -> int:
    from beltgrasp.experiments.soak import SoakConfig, parse_faults, run_soak
    from beltgrasp.experiments.soak_summary import soak_markdown

    config = SoakConfig(
        episodes=args.episodes,
        faults=parse_faults(args.faults),
        workers=args.workers,
        seed=args.seed,
        speeds_cm_s=tuple(parse_speeds(args.speeds)),
        execution=args.execution,
        segment=args.segment,
        config_overrides=_overrides(args),
        retry_crashed=args.retry_crashed,
    )
    result = run_soak(Path(args.out), config)
    print(soak_markdown(result.summary))
    print(f"wrote {Path(args.out) / 'soak.json'} and {Path(args.out) / 'report.html'}")
    j = result.summary["journal"]
    return 1 if result.summary["crashed"] or j["missing"] or j["duplicated"] else 0


def _add_soak_args(sp: argparse.ArgumentParser) -> None:
    from beltgrasp.experiments.faults import FAULTS

    sp.add_argument("--out", required=True, help="soak folder (episodes.jsonl, soak.json, report.html)")
    sp.add_argument("--episodes", type=int, required=True, help="episodes to run")
    sp.add_argument(
        "--faults",
        default="all",
        help=f"'all' or a comma-separated list of {', '.join(FAULTS)}, none (default all); each "
        "episode gets one, in turn",
    )
    sp.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    sp.add_argument("--seed", type=int, default=0, help="seeds the draws of scenarios, speeds and faults")
    sp.add_argument("--speeds", default="5.5,11", help="belt speeds drawn from, cm/s (default 5.5,11)")
    sp.add_argument("--execution", default="closed", help="closed (ours, default) or paper")
    sp.add_argument(
        "--segment", type=int, default=25, help="episodes between journal cuts (journal_cut; default 25)"
    )
    sp.add_argument("--retry-crashed", action="store_true", help="run crashed episodes again on resume")
    _add_settings_args(sp)
    sp.set_defaults(func=_cmd_soak)


def _add_settings_args(sp: argparse.ArgumentParser) -> None:
    """``--config`` and the clock flags, read by :func:`_overrides`."""
    sp.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML settings file (the layout of every command's --config)",
    )
    sp.add_argument(
        "--time-measure",
        choices=("wall", "process"),
        default=None,
        help="how compute is timed (default wall)",
    )
    sp.add_argument(
        "--compute-time-scale",
        type=float,
        default=None,
        help="world s per compute s (1 default; 0 freezes the world)",
    )
    sp.add_argument(
        "--segmenter",
        choices=("sim", "geometric"),
        default=None,
        help="sim (the simulator's masks, default) or geometric (from RGB-D alone, as on the real cell)",
    )


def _add_sweep_args(sp: argparse.ArgumentParser, preset: str) -> None:
    p = PRESETS[preset]
    speeds = ",".join(f"{s:g}" for s in p.speeds_cm_s)
    sp.add_argument("--out", required=True, help="sweep folder (episodes.jsonl, tables, plots, report.html)")
    sp.add_argument("--speeds", default=None, help=f"belt speeds in cm/s, comma-separated (default {speeds})")
    sp.add_argument("--patterns", default="P1-P3", help="patterns, e.g. P1-P3 or P1,P3 (default P1-P3)")
    sp.add_argument("--clutters", default="C1-C5", help="clutter sets, e.g. C1-C5 or C1,C3 (default C1-C5)")
    sp.add_argument("--arrangements", default="A1-A10", help="arrangements, e.g. A1-A10 (default A1-A10)")
    sp.add_argument(
        "--prescreen",
        choices=("offline", "llm", "none"),
        default=None,
        help=f"pre-screener (default {p.prescreen})",
    )
    sp.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    sp.add_argument(
        "--ray-address", default=None, help="run on this existing Ray cluster (pip install 'beltgrasp[ray]')"
    )
    sp.add_argument(
        "--objects",
        default="builtin",
        help="scenario families, comma-separated: builtin (parametric novel objects, P1-C1-A1) and/or "
        "real (real scans of each category made novel by scaling, real-P1-C1-A1); each is a full set of "
        "episodes, side by side in the report (default builtin)",
    )
    sp.add_argument(
        "--database",
        default="builtin",
        help="object database: 'builtin' or a YCB folder, for every family; or FAMILY=SPEC pairs "
        "(real=../shared/ycb). The real family takes its scans from its database; left at builtin it "
        "uses the YCB folder found beside the checkout (default builtin)",
    )
    sp.add_argument("--videos", type=int, default=3, help="record videos of the first N episodes (default 3)")
    sp.add_argument("--seed", type=int, default=0, help="episode seed (default 0)")
    sp.add_argument(
        "--targets", type=int, default=None, help="objects per episode (default 2 at 5.5 cm/s, 1 faster)"
    )
    _add_settings_args(sp)
    sp.add_argument("--retry-crashed", action="store_true", help="run crashed episodes again on resume")
    sp.add_argument(
        "--executions",
        default="closed",
        help="how grasps are executed, comma-separated: closed (ours) and/or paper (the paper's, open "
        "loop after t_2); each is a full set of episodes, side by side in the tables (default closed)",
    )
    sp.set_defaults(func=_cmd_sweep, preset=preset)


def register(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
) -> argparse.ArgumentParser:
    """Add ``experiment {table1,ablation,speed-study,speed,soak,report}`` to the parser's sub-commands."""
    ep = subparsers.add_parser("experiment", help="the paper's experiments: Table 1, ablation, speed studies")
    sub = ep.add_subparsers(dest="experiment_command", required=True)
    for name, preset in PRESETS.items():
        _add_sweep_args(sub.add_parser(name, help=preset.description), name)
    sp = sub.add_parser(
        "speed", help="speed-estimation trials at several belt speeds, with a combined summary"
    )
    sp.add_argument("--out", required=True, help="output folder (one sub-folder per speed)")
    sp.add_argument("--speeds", default="5.5,11,20,30", help="belt speeds in cm/s (default 5.5,11,20,30)")
    sp.add_argument("--trials", type=int, default=10, help="trials per speed (default 10)")
    sp.add_argument("--config", type=Path, default=None, help="TOML settings file")
    sp.set_defaults(func=_cmd_speed)
    _add_soak_args(
        sub.add_parser("soak", help="episodes with injected faults: nothing may crash, nothing be lost")
    )
    sp = sub.add_parser("report", help="re-render tables, plots and report.html from DIR/episodes.jsonl")
    sp.add_argument("dir", help="a sweep folder")
    sp.add_argument("--videos", type=int, default=4, help="episode videos shown in the page (default 4)")
    sp.set_defaults(func=_cmd_report)
    return ep
