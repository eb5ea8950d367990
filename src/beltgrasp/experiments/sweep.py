"""Sweeps of episodes (Table 1, the pre-screen ablation, a speed study): planned, resumable, reported.

A sweep (:class:`~beltgrasp.experiments.sweep_config.SweepConfig`) is the list scenario x speed.
:func:`run_sweep` plans that list, skips the episodes its folder's journal already holds
(:mod:`beltgrasp.experiments.journal`; same scenario, speed, pre-screen and seed), prepares the
database once in the parent (grasps, meshes, features, pre-screen descriptors), hands the rest to the
workers
(:mod:`beltgrasp.experiments.pool`) and appends each record to the journal as it arrives; so an
interrupted sweep resumes where it stopped. ``sweep.json`` keeps one entry per run (its wall time,
workers and counts, rewritten after every episode). At the end
:func:`beltgrasp.experiments.report.render_report` writes Table 1, the plots and ``report.html``.

The clock's ``time_measure`` ("wall" or "process") can be chosen through ``config_overrides``
(``{"clock": {"time_measure": "process"}}``) for results comparable across machines.
Each record keeps the clock's charges per stage (``stage_totals_s``) plus the episode's own wall and
CPU seconds (``wall_s``, ``cpu_s``).

Per-episode outputs go to ``DIR/episodes/<scenario>_<speed>/`` (``_s<seed>`` appended for seeds other
than 0); videos are recorded only for the first ``videos`` episodes of the list.

The real-scan family (``objects`` "real") needs a YCB-layout folder with a scan of each category a
clutter set holds; where there is none (``../shared/ycb`` missing, say) its episodes are skipped, the
reason logged, kept in ``sweep.json`` (``skipped_reasons``) and shown in the report.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from beltgrasp.errors import ConfigError
from beltgrasp.experiments.journal import Journal, json_default
from beltgrasp.experiments.metrics import episode_counts, episode_key, latest_records, speed_label
from beltgrasp.experiments.pool import EpisodeFn, EpisodeTask, episode_config, run_local, run_ray
from beltgrasp.experiments.report import EPISODES_FILE, SWEEP_FILE, ReportFiles, render_report
from beltgrasp.experiments.sweep_config import SweepConfig
from beltgrasp.objects.scenarios import CLUTTER_SETS, family_prefix

if TYPE_CHECKING:
    pass

if TYPE_CHECKING:
    from beltgrasp.pipeline.prepare import DatabasePreparation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out_dir: the sweep folder.
        planned: episodes in the sweep.
        skipped: episodes found finished in ``episodes.jsonl``.
        finished: episodes run now (crashed ones included).
        crashed: episodes run now that crashed.
        wall_s: wall time of this run in [s].
        report: the rendered report's files (None if not rendered).
    """

    out_dir: Path
    planned: int
    skipped: int
    finished: int
    crashed: int
    wall_s: float
    report: ReportFiles | None


def plan_episodes(config: SweepConfig) -> list[tuple[str, float, str]]:
    """(scenario id, speed in cm/s, execution) triples, speed-major (a scenario's two speeds are far
    apart in the list), the object families and executions of one scenario and speed next to each
    other (so a sweep cut short still compares them on the same scenarios)."""
    return [
        (f"{family_prefix(f)}{p}-{c}-{a}", s, e)
        for s in config.speeds_cm_s
        for p in config.patterns
        for c in config.clutters
        for a in config.arrangements
        for f in config.objects
        for e in config.executions
    ]


def family_of_id(scenario: str) -> str:
    """The object family of a planned scenario id ("real" or "builtin")."""
    from beltgrasp.objects.scenarios import family_of

    return family_of(scenario)


def unavailable(config: SweepConfig) -> dict[str, str]:
    """Why some of the sweep's clutter sets cannot run: ``{"<family>:<pattern>-<clutter>": reason}``.

    Only the real-scan family can be unavailable: its database must be a YCB-layout folder (it takes
    its scans from it) holding a scan of every category of the clutter set. Nothing is loaded but
    the folder's list of items.
    """
    if "real" not in config.objects:
        return {}
    from beltgrasp.errors import InputDataError
    from beltgrasp.objects import open_database
    from beltgrasp.objects.real_scans import missing_categories
    from beltgrasp.objects.ycb import YcbDatabase

    spec = config.database_of("real")
    sets = [(p, c) for p in config.patterns for c in config.clutters]
    reason = None
    try:
        database = open_database(spec)
    except InputDataError as exc:
        reason = f"the real-scan family needs a YCB folder: {exc}"
    else:
        if not isinstance(database, YcbDatabase):
            reason = (
                f"the real-scan family takes its scans from its database, and '{spec}' has none: "
                "pass --database DIR (a YCB-layout folder) or --database real=DIR"
            )
    if reason is not None:
        return {f"real:{p}-{c}": reason for p, c in sets}
    out = {}
    for p, c in sets:
        missing = missing_categories(database, set(CLUTTER_SETS[p][c]))
        if missing:
            out[f"real:{p}-{c}"] = (
                f"the YCB folder {spec} has no scan of category {', '.join(missing)}, which real-scan "
                f"clutter set {p}-{c} needs"
            )
    return out


def _skip_key(scenario: str) -> str:
    family = family_of_id(scenario)
    base = scenario[len(family_prefix(family)) :]
    return f"{family}:{base.rsplit('-', 1)[0]}"


def episode_dir_name(scenario: str, speed_cm_s: float, seed: int, execution: str = "paper") -> str:
    """The episode's folder under ``DIR/episodes/``: ``P1-C1-A1_5.5``, with ``_s<seed>`` for seeds but 0
    and ``_<execution>`` for executions but the paper's (the folder names of older sweeps)."""
    name = f"{scenario}_{speed_label(speed_cm_s)}"
    name = name if seed == 0 else f"{name}_s{seed}"
    return name if execution == "paper" else f"{name}_{execution}"


def plan_tasks(
    config: SweepConfig, out: Path, finished: set[str], skipped: dict[str, str] | None = None
) -> tuple[int, list[EpisodeTask]]:
    """The sweep's episodes less the ``finished`` keys and the ``skipped`` clutter sets, as tasks
    writing under ``out``.

    Args:
        skipped: clutter sets not to run, as :func:`unavailable` gives them.

    Returns:
        (episodes planned, the tasks to run). Videos go to the first ``config.videos`` episodes of the
        whole list, so a resumed sweep records the same videos as an uninterrupted one.
    """
    plan = plan_episodes(config)
    tasks: list[EpisodeTask] = []
    for index, (scenario, speed, execution) in enumerate(plan):
        key = episode_key(scenario, speed, config.prescreen, config.seed, execution)
        if key in finished or (skipped and _skip_key(scenario) in skipped):
            continue
        rel = f"episodes/{episode_dir_name(scenario, speed, config.seed, execution)}"
        tasks.append(
            EpisodeTask(
                key=key,
                scenario=scenario,
                speed_cm_s=speed,
                targets=config.targets_at(speed),
                seed=config.seed,
                prescreen=config.prescreen,
                database=config.database_of(family_of_id(scenario)),
                out_dir=str((out / rel).resolve()),
                rel_dir=rel,
                record_video=index < config.videos,
                config_overrides=dict(config.config_overrides),
                execution=execution,
            )
        )
    return len(plan), tasks


def prepare_sweep_database(
    config: SweepConfig, workers: int = 1, progress: bool = True
) -> list[DatabasePreparation]:
    """Prepare every model of the sweep's databases once (or find it all in the disk caches): one
    preparation per database its object families use.

    Runs in the parent before the workers start: grasps, loaded meshes, registration features and
    pre-screen descriptors (:func:`beltgrasp.pipeline.prepare.prepare_database`), with the gripper,
    planner, matcher and pre-screen settings the episodes use
    (:func:`beltgrasp.experiments.pool.episode_config`). The workers then find every model on disk
    instead of racing to compute the same ones, and each of their episodes reads them into memory
    before its belt starts. (With Ray, the nodes read the cache of their own
    ``$BELTGRASP_CACHE_DIR``; share it, or each node's first episode prepares, still off the clock.)

    Args:
        config: the sweep (its database, pre-screen and config overrides).
        workers: preparing processes; 1 prepares in this process.
        progress: show a progress bar.
    """
    from beltgrasp.pipeline.prepare import prepare_database
    from beltgrasp.robot.gripper import gripper_preset

    cfg = episode_config(config.config_overrides, config.prescreen)
    skipped = unavailable(config)
    specs = dict.fromkeys(
        config.database_of(f)
        for f in config.objects
        if not all(k in skipped for k in (f"{f}:{p}-{c}" for p in config.patterns for c in config.clutters))
    )
    preparations = []
    for spec in specs:
        log.info(
            "preparing database '%s' for the %s (models already cached are read)", spec, cfg.cell.gripper
        )
        preparations.append(
            prepare_database(
                spec, cfg.pipeline, gripper_preset(cfg.cell.gripper), workers=workers, progress=progress
            )
        )
    return preparations


def run_sweep(
    out_dir: Path | str,
    config: SweepConfig,
    *,
    episode_fn: EpisodeFn | None = None,
    prepare: bool = True,
    render: bool = True,
    progress: bool = True,
) -> SweepResult:
    """Run (or resume) a sweep into ``out_dir`` and render its report.

    Args:
        out_dir: the sweep folder (``episodes.jsonl``, ``episodes/``, tables, plots, ``report.html``).
        config: what to run.
        episode_fn: a picklable top-level function run per task instead of the real episode (tests).
        prepare: prepare the database before the workers start (:func:`prepare_sweep_database`);
            off only for episode functions that need no database.
        render: write the report at the end.
        progress: show progress bars.

    Raises:
        ConfigError: the folder holds another pre-screener's episodes, or another sweep is writing it.
        InputDataError: ``episodes.jsonl`` has a corrupt line before its last.
        MissingDependencyError: ``config.ray_address`` given but Ray not installed.
    """
    out = Path(out_dir)
    with Journal(out / EPISODES_FILE, retry_crashed=config.retry_crashed) as journal:
        existing = latest_records(journal.records)
        other = sorted({str(r.get("prescreen") or "offline") for r in existing} - {config.prescreen})
        if other:
            raise ConfigError(
                f"{out} already holds episodes with pre-screen {', '.join(other)}; use another --out for "
                f"pre-screen '{config.prescreen}' so the tables do not mix them"
            )
        skipped = unavailable(config)
        for where, reason in sorted(skipped.items()):
            log.warning("skipping %s: %s", where, reason)
        planned, tasks = plan_tasks(config, out, journal.finished_keys(), skipped)
        local_workers = config.workers or os.cpu_count() or 1
        workers = None if config.ray_address and config.workers is None else local_workers
        log.info(
            "sweep %s: %d episodes, %d already done, %d to run on %s",
            out,
            planned,
            planned - len(tasks),
            len(tasks),
            f"Ray at {config.ray_address}" if config.ray_address else f"{workers} worker processes",
        )
        run = _RunLog(out, config, planned, len(tasks), workers, progress, skipped)

        def on_record(record: dict[str, Any]) -> None:
            journal.append(record)
            run.add(record)

        try:
            with _sigterm_as_exit():
                if tasks and prepare:
                    prepare_sweep_database(config, workers=local_workers, progress=progress)
                if tasks and config.ray_address:
                    run_ray(tasks, config.workers, config.ray_address, episode_fn, on_record)
                elif tasks:
                    run_local(tasks, local_workers, episode_fn, on_record)
            run.interrupted = False
        finally:
            run.close()
    report = render_report(out) if render else None
    return SweepResult(out, planned, planned - len(tasks), run.finished, run.crashed, run.wall_s, report)


class _RunLog:
    """This run's entry in ``sweep.json`` and its progress bar, both updated after every episode.

    The entry is written at the start and after every episode, so a killed run's wall time and counts
    are still on record (with ``interrupted: true`` unless the run got to its end).
    """

    def __init__(
        self,
        out: Path,
        config: SweepConfig,
        planned: int,
        to_run: int,
        workers: int | None,
        progress: bool,
        skipped_reasons: dict[str, str] | None = None,
    ) -> None:
        from tqdm import tqdm

        self.out = out
        self.finished = self.crashed = self.performed = self.successes = 0
        self.interrupted = True
        self.wall_s = 0.0  # [s], as of the last save
        self._t0 = time.perf_counter()
        self._entry: dict[str, Any] = {
            "started_unix_s": round(time.time(), 1),
            "wall_s": 0.0,
            "workers": workers,
            "ray_address": config.ray_address,
            "planned": planned,
            "skipped": planned - to_run,
            "finished": 0,
            "crashed": 0,
            "interrupted": True,
            "prescreen": config.prescreen,
            "seed": config.seed,
            "database": config.database,
            "objects": list(config.objects),
            "databases": {f: config.database_of(f) for f in config.objects},
            "skipped_reasons": dict(skipped_reasons or {}),
            "speeds_cm_s": list(config.speeds_cm_s),
            "config_overrides": dict(config.config_overrides),
        }
        self._index = _write_run(out, self._entry, None)
        self._bar = tqdm(
            total=planned,
            initial=planned - to_run,
            desc="episodes",
            unit="ep",
            disable=not progress,
            smoothing=0.0,
        )

    def add(self, record: dict[str, Any]) -> None:
        """Count a finished episode's record (already in the journal)."""
        c = episode_counts(record)
        self.finished += 1
        self.crashed += c.crashed
        self.performed += c.performed
        self.successes += c.successes
        self._save()
        self._bar.set_postfix(
            ok=self.successes, performed=self.performed, crashed=self.crashed, refresh=False
        )
        self._bar.update(1)

    def close(self) -> None:
        """Write the entry a last time (with ``interrupted`` as it stands) and close the bar."""
        self._bar.close()
        self._save()

    def _save(self) -> None:
        self.wall_s = time.perf_counter() - self._t0
        self._entry.update(
            finished=self.finished,
            crashed=self.crashed,
            interrupted=self.interrupted,
            wall_s=round(self.wall_s, 2),
        )
        _write_run(self.out, self._entry, self._index)


@contextlib.contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """Turn SIGTERM into SystemExit while the sweep runs, so workers are stopped and the run logged."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _write_run(out: Path, run: dict[str, Any], index: int | None) -> int:
    """Append ``run`` to ``sweep.json``'s runs (index None) or replace run ``index``; returns its index."""
    path = out / SWEEP_FILE
    data: dict[str, Any] = {"runs": []}
    if path.is_file():
        try:
            loaded = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            log.warning("%s is not valid JSON (%s); starting its run list afresh", path, exc)
        else:
            if isinstance(loaded, dict) and isinstance(loaded.get("runs"), list):
                data = loaded
    if index is None or index >= len(data["runs"]):
        data["runs"].append(dict(run))
        index = len(data["runs"]) - 1
    else:
        data["runs"][index] = dict(run)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, default=json_default))
    os.replace(tmp, path)  # atomic: a kill leaves the old file or the new one, never half of one
    return index
