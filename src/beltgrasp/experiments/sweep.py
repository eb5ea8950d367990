"""Sweeps of episodes (Table 1, the pre-screen ablation, a speed study): parallel, resumable, reported.

A sweep is the list scenario x speed. Episodes already in ``DIR/episodes.jsonl`` (same scenario, speed,
pre-screen and seed) are skipped, so an interrupted sweep resumes where it stopped. The rest run in
worker processes (``spawn``; one per core by default) or, with ``ray_address``, as Ray tasks on an
existing cluster. The parent process appends each finished episode's record to ``episodes.jsonl`` as
one line as soon as it arrives (flushed and fsync'ed; only the parent writes, so lines never
interleave). An episode that raises is recorded as ``crashed: true`` with its traceback and the sweep
goes on; a worker process that dies outright has its episodes retried once in a fresh pool, then
recorded as crashed. At the end :func:`beltgrasp.experiments.report.render_report` writes Table 1,
the plots and ``report.html``.

Timing matters here (DESIGN.md, "Time is part of the problem"): every compute stage's measured time
advances the simulated belt, so an episode's result depends on how fast its worker computes. Workers
therefore pin the numeric libraries to one thread each (two workers on two cores, not two workers each
spawning a BLAS/OpenMP pool of two threads that fight for the same cores and inflate every charge),
and the clock's ``time_measure`` ("wall" or "process") can be chosen through ``config_overrides``
(``{"workcell": {"clock": {"time_measure": "process"}}}``) for results comparable across machines.
Each record keeps the clock's charges per stage (``stage_totals_s``) plus the episode's own wall and
CPU seconds (``wall_s``, ``cpu_s``).

Per-episode outputs go to ``DIR/episodes/<scenario>_<speed>/`` (``_s<seed>`` appended for seeds other
than 0); videos are recorded only for the first ``videos`` episodes of the list (rendering a video
costs as much as the physics).
"""

from __future__ import annotations

import contextlib
import json
import logging
import multiprocessing
import os
import re
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from beltgrasp.errors import ConfigError, MissingDependencyError
from beltgrasp.experiments.metrics import (
    episode_counts,
    episode_key,
    latest_records,
    load_records,
    record_key,
    speed_key,
    speed_label,
)
from beltgrasp.experiments.report import EPISODES_FILE, SWEEP_FILE, ReportFiles, render_report
from beltgrasp.parallel import NUMERIC_THREAD_VARS, environment

log = logging.getLogger(__name__)

PATTERNS = ("P1", "P2", "P3")
CLUTTERS = ("C1", "C2", "C3", "C4", "C5")
ARRANGEMENTS = tuple(f"A{i}" for i in range(1, 11))
PRESCREENS = ("offline", "llm", "none")

THREAD_ENV_VARS = NUMERIC_THREAD_VARS
"""Thread-pool sizes of OpenMP (Open3D), OpenBLAS and MKL (NumPy/SciPy); pinned to 1 in workers."""

EpisodeFn = Callable[["EpisodeTask"], dict[str, Any]]
"""What a worker runs for one episode: a task in, the episode record out (a picklable top-level function)."""


@dataclass(frozen=True)
class Preset:
    """A named sweep.

    Attributes:
        name: the preset's name (the CLI sub-command).
        speeds_cm_s: belt speeds.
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


def default_targets(speed_cm_s: float) -> int:
    """Objects targeted per episode: the paper's two at 5.5 cm/s (or slower), one at faster speeds."""
    return 2 if speed_key(speed_cm_s) <= 5.5 else 1


@dataclass(frozen=True)
class EpisodeTask:
    """One episode for a worker (picklable; the worker builds its own config and database).

    Attributes:
        key: resume key (:func:`beltgrasp.experiments.metrics.episode_key`).
        scenario: scenario id.
        speed_cm_s: belt speed.
        targets: objects to grasp.
        seed: episode seed.
        prescreen: pre-screener kind.
        database: database spec ("builtin" or a folder).
        out_dir: the episode's output folder (absolute), or None for none.
        rel_dir: the same, relative to the sweep folder (stored in the record).
        record_video: record this episode's video.
        config_overrides: nested overrides of :class:`beltgrasp.experiments.episode.EpisodeConfig`.
    """

    key: str
    scenario: str
    speed_cm_s: float
    targets: int
    seed: int
    prescreen: str
    database: str
    out_dir: str | None
    rel_dir: str | None
    record_video: bool
    config_overrides: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out_dir: the sweep folder.
        planned: episodes in the sweep.
        skipped: episodes found finished in ``episodes.jsonl``.
        finished: episodes run now (crashed ones included).
        crashed: episodes run now that crashed.
        wall_s: wall time of this run.
        report: the rendered report's files (None if not rendered).
    """

    out_dir: Path
    planned: int
    skipped: int
    finished: int
    crashed: int
    wall_s: float
    report: ReportFiles | None


# ---------------------------------------------------------------------------------------------- workers


def worker_env() -> dict[str, str]:
    """Environment for workers: one thread per numeric library, headless EGL rendering."""
    env = dict.fromkeys(THREAD_ENV_VARS, "1")
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL", "egl")
    env["PYOPENGL_PLATFORM"] = os.environ.get("PYOPENGL_PLATFORM", "egl")
    return env


def init_worker() -> None:
    """Worker initializer: pin thread pools to one thread and select EGL before numpy/mujoco load.

    OpenBLAS, MKL and OpenMP size their pools from these variables once, when the library loads, and
    MuJoCo picks its GL backend at import. The initializer runs before the first task imports the
    episode code, so the variables are in place for everything the task loads. (The parent also puts
    them in the environment the workers are spawned with, because a spawned worker first re-imports
    the parent's main module, which for the ``beltgrasp`` script already imports numpy.)
    """
    os.environ.update(worker_env())


_DATABASES: dict[str, Any] = {}


def run_real_episode(task: EpisodeTask) -> dict[str, Any]:
    """The default episode function: :func:`beltgrasp.experiments.episode.run_episode` on the task."""
    from beltgrasp.experiments.episode import run_episode
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects.database import open_database

    if task.database not in _DATABASES:
        _DATABASES[task.database] = open_database(task.database)
    cfg = (
        Settings()
        .with_overrides(task.config_overrides)
        .with_overrides(
            {
                "pipeline": {"prescreen": {"kind": task.prescreen}},
                "episode": {"record_video": task.record_video},
            }
        )
    )
    return run_episode(
        task.scenario,
        task.speed_cm_s,
        _DATABASES[task.database],
        Path(task.out_dir) if task.out_dir else None,
        task.targets,
        task.seed,
        cfg,
    )


def crashed_record(task: EpisodeTask, error: str) -> dict[str, Any]:
    """The record of an episode that raised: targeted, nothing performed, the traceback kept."""
    return {
        "scenario": task.scenario,
        "speed_cm_s": task.speed_cm_s,
        "seed": task.seed,
        "targets": task.targets,
        "performed": 0,
        "successes": 0,
        "attempts": [],
        "error": error,
        "crashed": True,
    }


def run_task(task: EpisodeTask, episode_fn: EpisodeFn | None = None) -> dict[str, Any]:
    """Run one task in a worker and return its record, with the sweep's fields added.

    Exceptions from the episode become a crashed record (the traceback in ``error``); only
    ``BaseException``s such as KeyboardInterrupt propagate.
    """
    fn = episode_fn or run_real_episode
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        record = dict(fn(task))
        record.setdefault("crashed", False)
    except Exception:
        record = crashed_record(task, traceback.format_exc())
    return with_sweep_fields(task, record, time.perf_counter() - wall0, time.process_time() - cpu0)


def with_sweep_fields(
    task: EpisodeTask, record: dict[str, Any], wall_s: float | None = None, cpu_s: float | None = None
) -> dict[str, Any]:
    """``record`` with the sweep's fields (key, prescreen, seed, output folder, timing) added."""
    record.update(
        {
            "key": task.key,
            "prescreen": task.prescreen,
            "seed": task.seed,
            "targets": record.get("targets", task.targets),
            "database": task.database,
            "out_dir": task.rel_dir,
            "video": bool(task.record_video),
            "wall_s": None if wall_s is None else round(wall_s, 3),
            "cpu_s": None if cpu_s is None else round(cpu_s, 3),
            "worker_pid": os.getpid() if wall_s is not None else None,
        }
    )
    return record


# ---------------------------------------------------------------------------------------------- journal


class Journal:
    """``episodes.jsonl``, appended one record per line by the parent only.

    On opening, a last line cut mid-write by a killed run is truncated away (that episode then counts as
    not run and is scheduled again).
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        _truncate_partial_tail(path)
        self._f: TextIO = path.open("a", encoding="utf-8")

    def append(self, record: dict[str, Any]) -> None:
        """Write one record as a line, flushed and fsync'ed."""
        self._f.write(json.dumps(record, default=_json_default) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        """Close the file."""
        self._f.close()


def _json_default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "item"):
        return o.item()
    return str(o)


def _truncate_partial_tail(path: Path) -> None:
    if not path.is_file() or path.stat().st_size == 0:
        return
    data = path.read_bytes()
    if data.endswith(b"\n"):
        return
    cut = data.rfind(b"\n") + 1
    log.warning("%s: dropping a partial last line (%d bytes) left by a killed run", path, len(data) - cut)
    with path.open("r+b") as f:
        f.truncate(cut)


# ---------------------------------------------------------------------------------------------- planning


_ID_RE = {
    "pattern": re.compile(r"^P\d+$"),
    "clutter": re.compile(r"^C\d+$"),
    "arrangement": re.compile(r"^A\d+$"),
}


def plan_episodes(
    speeds: Sequence[float], patterns: Sequence[str], clutters: Sequence[str], arrangements: Sequence[str]
) -> list[tuple[str, float]]:
    """(scenario id, speed) pairs, speed-major (a scenario's two speeds are far apart in the list)."""
    for kind, values in (("pattern", patterns), ("clutter", clutters), ("arrangement", arrangements)):
        bad = [v for v in values if not _ID_RE[kind].match(v)]
        if bad or not values:
            raise ConfigError(f"bad {kind} list {list(values)!r}: expected ids like {_example(kind)}")
    if not speeds or any(s <= 0 for s in speeds):
        raise ConfigError(f"speeds must be positive cm/s values, got {list(speeds)!r}")
    return [
        (f"{p}-{c}-{a}", float(s)) for s in speeds for p in patterns for c in clutters for a in arrangements
    ]


def _example(kind: str) -> str:
    return {"pattern": "P1,P3 or P1-P3", "clutter": "C1,C3 or C1-C5", "arrangement": "A1-A10"}[kind]


def _episode_dir_name(scenario: str, speed_cm_s: float, seed: int) -> str:
    name = f"{scenario}_{speed_label(speed_cm_s)}"
    return name if seed == 0 else f"{name}_s{seed}"


def _prepare_database(database: str, config_overrides: dict[str, Any]) -> None:
    """Plan the database's grasps once in the parent, so workers do not race to fill the cache."""
    try:
        from beltgrasp.grasping import commands as grasp_commands
    except ImportError:  # pragma: no cover - the package always has it
        return
    ensure = getattr(grasp_commands, "ensure_database_grasps", None)
    if ensure is None:
        log.debug("grasping.commands has no ensure_database_grasps; workers plan grasps on demand")
        return
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects.database import open_database

    cfg = Settings().with_overrides(config_overrides)
    ensure(open_database(database), cfg.pipeline.antipodal)


# ---------------------------------------------------------------------------------------------- running


def _pinned_environment() -> contextlib.AbstractContextManager[None]:
    """Put :func:`worker_env` into os.environ while workers are spawned (they inherit it); restore after."""
    return environment(worker_env())


def _run_local(
    tasks: Sequence[EpisodeTask],
    workers: int,
    episode_fn: EpisodeFn | None,
    on_record: Callable[[dict[str, Any]], None],
) -> None:
    """Run tasks in a spawn process pool, at most ``workers`` in flight (a dead worker's tasks are known)."""
    pending = deque(tasks)
    deaths: Counter[str] = Counter()
    ctx = multiprocessing.get_context("spawn")
    with _pinned_environment():
        while pending:
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker)
            inflight: dict[Future[dict[str, Any]], EpisodeTask] = {}
            broken = False
            try:
                while (pending and not broken) or inflight:
                    while pending and not broken and len(inflight) < workers:
                        t = pending.popleft()
                        try:
                            inflight[pool.submit(run_task, t, episode_fn)] = t
                        except BrokenProcessPool:  # broke while we were busy; t never started
                            pending.appendleft(t)
                            broken = True
                    if not inflight:
                        break
                    done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                    for fut in done:
                        t = inflight.pop(fut)
                        try:
                            on_record(fut.result())
                        except BrokenProcessPool:
                            broken = True
                            deaths[t.key] += 1
                            if deaths[t.key] >= 2:
                                died = "the worker process died twice running this episode"
                                on_record(with_sweep_fields(t, crashed_record(t, died)))
                            else:
                                log.warning(
                                    "a worker died while running %s; retrying it in a new pool", t.key
                                )
                                pending.appendleft(t)
                        except Exception:
                            on_record(with_sweep_fields(t, crashed_record(t, traceback.format_exc())))
            except BaseException:
                # Ctrl-C or a kill: stop the workers now instead of waiting minutes for their episodes.
                for p in list(getattr(pool, "_processes", {}).values()):
                    p.terminate()
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown(wait=True)


def _run_ray(
    tasks: Sequence[EpisodeTask],
    workers: int | None,
    address: str,
    episode_fn: EpisodeFn | None,
    on_record: Callable[[dict[str, Any]], None],
) -> None:
    """Run tasks as Ray tasks (one CPU each) on the cluster at ``address``."""
    try:
        import ray
    except ImportError as exc:
        raise MissingDependencyError(
            "ray", "ray", "Running a sweep on a Ray cluster (--ray-address)"
        ) from exc
    ray.init(address=address, runtime_env={"env_vars": worker_env()}, ignore_reinit_error=True)
    remote = ray.remote(num_cpus=1, max_retries=1)(run_task)
    limit = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    pending = deque(tasks)
    inflight: dict[Any, EpisodeTask] = {}
    try:
        while pending or inflight:
            while pending and len(inflight) < limit:
                t = pending.popleft()
                inflight[remote.remote(t, episode_fn)] = t
            done, _ = ray.wait(list(inflight), num_returns=1)
            for ref in done:
                t = inflight.pop(ref)
                try:
                    on_record(ray.get(ref))
                except Exception:
                    on_record(with_sweep_fields(t, crashed_record(t, traceback.format_exc())))
    except BaseException:
        for ref in inflight:
            ray.cancel(ref, force=True)
        raise


def run_sweep(
    out_dir: Path | str,
    speeds: Sequence[float] = (5.5, 11.0),
    patterns: Sequence[str] = PATTERNS,
    clutters: Sequence[str] = CLUTTERS,
    arrangements: Sequence[str] = ARRANGEMENTS,
    prescreen: str = "offline",
    workers: int | None = None,
    ray_address: str | None = None,
    database: str = "builtin",
    seed: int = 0,
    videos: int = 3,
    targets: int | None = None,
    config_overrides: dict[str, Any] | None = None,
    episode_fn: EpisodeFn | None = None,
    retry_crashed: bool = False,
    render: bool = True,
    progress: bool = True,
) -> SweepResult:
    """Run (or resume) a sweep into ``out_dir`` and render its report.

    Args:
        out_dir: the sweep folder (``episodes.jsonl``, ``episodes/``, tables, plots, ``report.html``).
        speeds: belt speeds, cm/s.
        patterns: e.g. ("P1", "P2", "P3").
        clutters: e.g. ("C1", ..., "C5").
        arrangements: e.g. ("A1", ..., "A10").
        prescreen: "offline", "llm" or "none" (one kind per folder).
        workers: worker processes; default ``os.cpu_count()`` (with Ray: tasks in flight, default
            the cluster's CPUs).
        ray_address: run on this existing Ray cluster instead (needs ``pip install 'beltgrasp[ray]'``,
            beltgrasp installed on every node, and ``out_dir`` on a filesystem the nodes share for the
            per-episode files; records come back to this process either way).
        database: "builtin" or a YCB folder.
        seed: episode seed.
        videos: record videos for the first this many episodes of the list (0: none).
        targets: objects per episode; default 2 at 5.5 cm/s and slower, 1 above.
        config_overrides: nested overrides of ``EpisodeConfig`` (e.g. the clock's ``time_measure``).
        episode_fn: a picklable top-level function run per task instead of the real episode (tests).
        retry_crashed: run episodes again whose last record is a crash.
        render: write the report at the end.
        progress: show a progress bar.

    Raises:
        ConfigError: bad selections, an unknown pre-screener, or a folder holding another pre-screener's
            episodes.
        MissingDependencyError: ``ray_address`` given but Ray not installed.
    """
    if prescreen not in PRESCREENS:
        raise ConfigError(f"unknown pre-screener '{prescreen}': choose one of {', '.join(PRESCREENS)}")
    if workers is not None and workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    out = Path(out_dir)
    overrides = dict(config_overrides or {})
    plan = plan_episodes(speeds, patterns, clutters, arrangements)
    existing = latest_records(load_records(out / EPISODES_FILE))
    other = sorted({str(r.get("prescreen") or "offline") for r in existing} - {prescreen})
    if other:
        raise ConfigError(
            f"{out} already holds episodes with pre-screen {', '.join(other)}; use another --out for "
            f"pre-screen '{prescreen}' so the tables do not mix them"
        )
    done = {record_key(r) for r in existing if not (retry_crashed and r.get("crashed"))}
    tasks: list[EpisodeTask] = []
    for index, (scenario, speed) in enumerate(plan):
        key = episode_key(scenario, speed, prescreen, seed)
        if key in done:
            continue
        rel = f"episodes/{_episode_dir_name(scenario, speed, seed)}"
        tasks.append(
            EpisodeTask(
                key=key,
                scenario=scenario,
                speed_cm_s=speed,
                targets=targets if targets is not None else default_targets(speed),
                seed=seed,
                prescreen=prescreen,
                database=database,
                out_dir=str((out / rel).resolve()),
                rel_dir=rel,
                record_video=index < videos,
                config_overrides=overrides,
            )
        )
    skipped = len(plan) - len(tasks)
    n_workers = workers or (None if ray_address else (os.cpu_count() or 1))
    log.info(
        "sweep %s: %d episodes, %d already done, %d to run on %s",
        out,
        len(plan),
        skipped,
        len(tasks),
        f"Ray at {ray_address}" if ray_address else f"{n_workers} worker processes",
    )
    t0 = time.perf_counter()
    finished = crashed = 0
    run = {
        "started_unix_s": round(time.time(), 1),
        "wall_s": 0.0,
        "workers": n_workers,
        "ray_address": ray_address,
        "planned": len(plan),
        "skipped": skipped,
        "finished": 0,
        "crashed": 0,
        "interrupted": True,
        "prescreen": prescreen,
        "seed": seed,
        "database": database,
        "speeds_cm_s": list(speeds),
        "config_overrides": overrides,
    }
    # Written at the start and after every episode, so a killed run's wall time is still on record.
    run_index = _write_run(out, run, None)
    journal = Journal(out / EPISODES_FILE)
    from tqdm import tqdm

    bar = tqdm(
        total=len(plan), initial=skipped, desc="episodes", unit="ep", disable=not progress, smoothing=0.0
    )
    counts = {"performed": 0, "successes": 0}

    def on_record(record: dict[str, Any]) -> None:
        nonlocal finished, crashed
        journal.append(record)
        finished += 1
        crashed += bool(record.get("crashed"))
        c = episode_counts(record)
        counts["performed"] += c.performed
        counts["successes"] += c.successes
        run.update(finished=finished, crashed=crashed, wall_s=round(time.perf_counter() - t0, 2))
        _write_run(out, run, run_index)
        bar.set_postfix(ok=counts["successes"], performed=counts["performed"], crashed=crashed, refresh=False)
        bar.update(1)

    try:
        with _sigterm_as_exit():
            if tasks:
                if episode_fn is None:
                    _prepare_database(database, overrides)
                if ray_address:
                    _run_ray(tasks, workers, ray_address, episode_fn, on_record)
                else:
                    _run_local(tasks, n_workers or 1, episode_fn, on_record)
        run["interrupted"] = False
    finally:
        bar.close()
        journal.close()
        wall_s = time.perf_counter() - t0
        run["wall_s"] = round(wall_s, 2)
        _write_run(out, run, run_index)
    report = render_report(out) if render else None
    return SweepResult(out, len(plan), skipped, finished, crashed, wall_s, report)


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
    out.mkdir(parents=True, exist_ok=True)
    path = out / SWEEP_FILE
    data: dict[str, Any] = {"runs": []}
    if path.is_file():
        with contextlib.suppress(json.JSONDecodeError):
            loaded = json.loads(path.read_text())
            if isinstance(loaded, dict) and isinstance(loaded.get("runs"), list):
                data = loaded
    if index is None or index >= len(data["runs"]):
        data["runs"].append(dict(run))
        index = len(data["runs"]) - 1
    else:
        data["runs"][index] = dict(run)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)
    return index
