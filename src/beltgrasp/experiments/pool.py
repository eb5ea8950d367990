"""The sweep's workers: episodes run in a local spawn process pool, or as Ray tasks on a cluster.

Timing matters here (DESIGN.md, "Time is part of the problem"): every compute stage's measured time
advances the simulated belt, so an episode's result depends on how fast its worker computes. Workers
therefore pin the numeric libraries to one thread each (two workers on two cores, not two workers each
spawning a BLAS/OpenMP pool of two threads that fight for the same cores and inflate every charge),
and select headless EGL rendering.

An episode that raises comes back as a ``crashed: true`` record with its traceback, and the pool goes
on; a worker process that dies outright (a segfault, the OOM killer) breaks the local pool, so its
episodes are retried once in a fresh pool, then recorded as crashed. Records are handed to the
caller's ``on_record`` in the parent process as they arrive; the workers write nothing shared.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from beltgrasp.errors import MissingDependencyError
from beltgrasp.experiments.journal import json_default
from beltgrasp.parallel import NUMERIC_THREAD_VARS, environment

if TYPE_CHECKING:
    from beltgrasp.experiments.settings import Settings
    from beltgrasp.objects.database import ObjectDatabase

log = logging.getLogger(__name__)

THREAD_ENV_VARS = NUMERIC_THREAD_VARS
"""Thread-pool sizes of OpenMP (Open3D), OpenBLAS and MKL (NumPy/SciPy); pinned to 1 in workers."""

WORKER_DEATHS_ALLOWED = 1
"""Fresh pools an episode gets after its worker died; one more death records it as crashed."""


@dataclass(frozen=True)
class EpisodeTask:
    """One episode for a worker (picklable; the worker builds its own config and database).

    Attributes:
        key: resume key (:func:`beltgrasp.experiments.metrics.episode_key`).
        scenario: scenario id.
        speed_cm_s: belt speed in [cm/s].
        targets: objects to grasp.
        seed: episode seed.
        prescreen: pre-screener kind.
        database: database spec ("builtin" or a folder).
        out_dir: the episode's output folder (absolute), or None for none.
        rel_dir: the same, relative to the sweep folder (stored in the record).
        record_video: record this episode's video.
        config_overrides: nested overrides of :class:`beltgrasp.experiments.settings.Settings`.
        execution: how grasps are executed ("closed" or "paper").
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
    execution: str = "paper"


EpisodeFn = Callable[[EpisodeTask], dict[str, Any]]
"""What a worker runs for one episode: a task in, the episode record out (a picklable top-level function)."""

OnRecord = Callable[[dict[str, Any]], None]
"""Called in the parent with each finished episode's record, in the order they finish."""


def episode_config(
    overrides: Mapping[str, Any], prescreen: str, record_video: bool = False, execution: str | None = None
) -> Settings:
    """The :class:`~beltgrasp.experiments.settings.Settings` a sweep's episodes run with.

    The one place it is built: the workers use it for their episodes, the parent to check the
    overrides and to pre-plan the grasps with the gripper and planner settings the episodes use.

    Raises:
        ConfigError: an unknown key or a bad value in ``overrides``.
    """
    from beltgrasp.experiments.settings import Settings

    pipeline: dict[str, Any] = {"prescreen": {"kind": prescreen}}
    if execution is not None:
        pipeline["execution"] = {"mode": execution}
    return (
        Settings()
        .with_overrides(dict(overrides))
        .with_overrides({"pipeline": pipeline, "episode": {"record_video": record_video}})
    )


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


_DATABASES: dict[str, ObjectDatabase] = {}
"""Databases opened in this worker, by spec (a worker runs many episodes on one database)."""


def run_real_episode(task: EpisodeTask) -> dict[str, Any]:
    """The default episode function: :func:`beltgrasp.experiments.episode.run_episode` on the task."""
    from beltgrasp.experiments.episode import run_episode
    from beltgrasp.objects import open_database

    if task.database not in _DATABASES:
        _DATABASES[task.database] = open_database(task.database)
    return run_episode(
        task.scenario,
        task.speed_cm_s,
        _DATABASES[task.database],
        Path(task.out_dir) if task.out_dir else None,
        task.targets,
        task.seed,
        episode_config(task.config_overrides, task.prescreen, task.record_video, task.execution),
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

    Exceptions from the episode, and a record the journal could not write as JSON, become a crashed
    record (the traceback in ``error``); only ``BaseException``s such as KeyboardInterrupt propagate.
    """
    fn = episode_fn or run_real_episode
    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        record = dict(fn(task))
        record.setdefault("crashed", False)
        json.dumps(record, default=json_default)  # fail here, as this episode's crash, not in the parent
    except Exception:
        record = crashed_record(task, traceback.format_exc())
    return with_sweep_fields(task, record, time.perf_counter() - wall0, time.process_time() - cpu0)


def with_sweep_fields(
    task: EpisodeTask, record: dict[str, Any], wall_s: float | None = None, cpu_s: float | None = None
) -> dict[str, Any]:
    """``record`` with the sweep's fields (key, prescreen, seed, output folder, timing) added.

    Args:
        task: the episode.
        record: its record (changed in place).
        wall_s: the worker's wall time for the episode in [s]; None when no worker returned it.
        cpu_s: the worker's CPU time in [s]; None likewise.
    """
    record.update(
        {
            "key": task.key,
            "prescreen": task.prescreen,
            "execution": task.execution,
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


def _crash_in_parent(task: EpisodeTask, error: str) -> dict[str, Any]:
    """A crashed record made in the parent, when no worker returned one."""
    return with_sweep_fields(task, crashed_record(task, error))


def _broke(fut: Future[dict[str, Any]]) -> bool:
    """Whether a finished future failed because its worker process died."""
    return isinstance(fut.exception(), BrokenProcessPool)


def run_local(
    tasks: Sequence[EpisodeTask], workers: int, episode_fn: EpisodeFn | None, on_record: OnRecord
) -> None:
    """Run tasks in a spawn process pool, at most ``workers`` in flight (so a dead worker's tasks are known).

    Args:
        tasks: the episodes.
        workers: worker processes (>= 1).
        episode_fn: run per task instead of the real episode (a picklable top-level function), or None.
        on_record: called in this process with each record; exactly once per task.
    """
    pending = deque(tasks)
    deaths: Counter[str] = Counter()
    # A dead worker breaks the whole pool, failing every episode in flight. Only an episode that was
    # alone in flight is surely to blame; the others are re-run alone (suspects) until they are.
    suspects: set[str] = set()
    ctx = multiprocessing.get_context("spawn")
    # Spawned workers import numpy before the initializer runs, so they must inherit the pinned env.
    with environment(worker_env()):
        while pending:
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=init_worker)
            inflight: dict[Future[dict[str, Any]], EpisodeTask] = {}
            broken = False
            at_break: int | None = None
            try:
                while (pending and not broken) or inflight:
                    while pending and not broken and len(inflight) < workers:
                        solo = pending[0].key in suspects
                        if inflight and (solo or any(t.key in suspects for t in inflight.values())):
                            break  # a suspect runs alone
                        t = pending.popleft()
                        try:
                            inflight[pool.submit(run_task, t, episode_fn)] = t
                        except BrokenProcessPool:  # broke while we were busy; t never started
                            pending.appendleft(t)
                            broken = True
                    if not inflight:
                        break
                    done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                    if at_break is None and any(_broke(f) for f in done):
                        at_break = len(inflight)  # every episode in flight now dies with the pool
                    alone = at_break == 1
                    for fut in done:
                        t = inflight.pop(fut)
                        try:
                            record = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            if alone or t.key in suspects:
                                deaths[t.key] += 1
                            else:
                                suspects.add(t.key)
                            if deaths[t.key] > WORKER_DEATHS_ALLOWED:
                                died = "the worker process died twice running this episode"
                                on_record(_crash_in_parent(t, died))
                            else:
                                log.warning(
                                    "a worker died while running %s; retrying it in a new pool", t.key
                                )
                                pending.appendleft(t)
                            continue
                        except Exception:
                            record = _crash_in_parent(t, traceback.format_exc())
                        suspects.discard(t.key)
                        on_record(record)
            except BaseException:
                # Ctrl-C or a kill: stop the workers now instead of waiting minutes for their episodes.
                # The executor has no public way to terminate its workers before Python 3.14.
                for p in list((pool._processes or {}).values()):
                    p.terminate()
                pool.shutdown(wait=False, cancel_futures=True)
                raise
            pool.shutdown(wait=True)


def run_ray(
    tasks: Sequence[EpisodeTask],
    workers: int | None,
    address: str,
    episode_fn: EpisodeFn | None,
    on_record: OnRecord,
) -> None:
    """Run tasks as Ray tasks (one CPU each) on the existing cluster at ``address``.

    Args:
        tasks: the episodes.
        workers: tasks in flight; None is the cluster's CPU count.
        address: the cluster's address ("auto" for the local one).
        episode_fn: as for :func:`run_local`.
        on_record: as for :func:`run_local`.

    Raises:
        MissingDependencyError: Ray is not installed.
    """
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
                    record = ray.get(ref)
                except Exception:
                    record = _crash_in_parent(t, traceback.format_exc())
                on_record(record)
    except BaseException:
        for ref in inflight:
            ray.cancel(ref, force=True)
        raise
