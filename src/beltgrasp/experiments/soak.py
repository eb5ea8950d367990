"""``beltgrasp experiment soak``: many episodes with injected faults; nothing may crash or be lost.

Each soak episode draws a scenario from the paper's 150 and a speed from ``speeds_cm_s``, and gets one
fault from the list (dealt in turn from a seeded shuffle, so every fault gets its share), with the
settings of :func:`fault_overrides`. The fault is the episode's ``fault`` label; what was injected is
its record's ``faults``. Episodes run in the sweep's workers (:mod:`beltgrasp.experiments.pool`) and
land in the sweep's journal (:mod:`beltgrasp.experiments.journal`), so a soak resumes like a sweep.

``journal_cut`` is the soak's own fault: the episodes run in segments, and after each the journal's
last line is cut short, as by a power cut; the next segment resumes from the journal, which must
drop that line with a warning and run its episode again. At the end the journal is checked: one
record per planned episode, none missing, none twice. ``soak.json`` holds the per-fault summary
(:mod:`beltgrasp.experiments.soak_summary`) and the report gains a "Faults" section.
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from beltgrasp.errors import ConfigError
from beltgrasp.experiments.faults import FAULTS, LLM_MODES
from beltgrasp.experiments.journal import Journal, json_default
from beltgrasp.experiments.metrics import default_targets, episode_key, record_key, speed_label
from beltgrasp.experiments.pool import EpisodeFn, EpisodeTask, episode_config, run_local
from beltgrasp.experiments.report import EPISODES_FILE, render_report
from beltgrasp.experiments.soak_summary import NO_FAULT, SOAK_FILE, summarize
from beltgrasp.objects.scenarios import scenario_ids

log = logging.getLogger(__name__)

EPISODE_FAULTS = tuple(f for f in FAULTS if f != "journal_cut")
"""Faults dealt to episodes (``journal_cut`` acts on the journal between segments)."""


@dataclass(frozen=True)
class SoakConfig:
    """What a soak runs.

    Attributes:
        episodes: episodes to run.
        faults: fault names (:data:`~beltgrasp.experiments.faults.FAULTS`, and ``"none"`` for
            episodes with none).
        workers: worker processes (None: one per core).
        seed: seeds the draws of scenarios, speeds and faults, and the faults themselves.
        speeds_cm_s: speeds drawn from.
        execution: how grasps are executed.
        segment: episodes per segment when ``journal_cut`` is among the faults.
        config_overrides: settings every episode runs with (``--config``, the clock flags).
        retry_crashed: run the episodes whose record is a crash again (once), as a sweep does.
    """

    episodes: int
    faults: tuple[str, ...] = FAULTS
    workers: int | None = None
    seed: int = 0
    speeds_cm_s: tuple[float, ...] = (5.5, 11.0)
    execution: str = "closed"
    segment: int = 25
    config_overrides: dict[str, Any] = field(default_factory=dict)
    retry_crashed: bool = False

    def __post_init__(self) -> None:
        if self.episodes < 1:
            raise ConfigError(f"a soak needs --episodes >= 1, got {self.episodes}")
        known = (*FAULTS, NO_FAULT)
        bad = [f for f in self.faults if f not in known]
        if bad or not self.faults:
            raise ConfigError(
                f"unknown fault(s) {', '.join(bad) or '(none given)'}: use 'all' or a comma-separated list "
                f"of {', '.join(known)}"
            )
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"a soak needs --workers >= 1, got {self.workers}")
        if not self.speeds_cm_s or any(v <= 0.0 for v in self.speeds_cm_s):
            raise ConfigError(f"soak speeds must be positive cm/s values, got {self.speeds_cm_s}")
        if self.execution not in ("closed", "paper"):
            raise ConfigError(f"a soak runs one execution, closed or paper; got {self.execution!r}")
        if self.segment < 2:
            raise ConfigError(f"soak segments need at least 2 episodes, got {self.segment}")
        episode_config(self.config_overrides, "offline")  # a bad --config fails now, not in a worker

    @property
    def episode_faults(self) -> tuple[str, ...]:
        """The faults dealt to episodes (``none`` included when asked for)."""
        dealt = tuple(f for f in self.faults if f != "journal_cut")
        return dealt or (NO_FAULT,)


def parse_faults(text: str) -> tuple[str, ...]:
    """``all`` or a comma-separated list of fault names (order kept, no repeats)."""
    if text.strip() == "all":
        return FAULTS
    return tuple(dict.fromkeys(t.strip() for t in text.split(",") if t.strip()))


def fault_overrides(fault: str, index: int, rng: np.random.Generator, out: Path, seed: int) -> dict[str, Any]:
    """The ``[faults]`` table of soak episode ``index`` given ``fault``: strong enough to matter in
    every episode (a camera fault hits a fifth to a half of the frames, a segmentation fault a quarter
    of the objects)."""
    table: dict[str, Any] = {"seed": seed}
    if fault == "frame_drop":
        table["frame_drop_p"] = 0.2
    elif fault == "frame_late":
        table.update(frame_late_p=0.3, frame_late_max_s=0.1)
    elif fault == "depth_patches":
        table["depth_patch_p"] = 0.5
    elif fault == "segment_miss":
        table["segment_miss_p"] = 0.25
    elif fault == "segment_split":
        table["segment_split_p"] = 0.25
    elif fault == "registration":
        table["registration_fail_p"] = 0.25
    elif fault == "llm":
        table["llm"] = LLM_MODES[index % len(LLM_MODES)]
    elif fault == "speed_step":
        table["speed_step_p"] = 1.0
    elif fault == "slide":
        table["slide_p"] = 1.0
    elif fault == "worker_kill":
        table["worker_kill_at_s"] = round(float(rng.uniform(1.0, 12.0)), 3)
        table["worker_kill_marker"] = str((out / "kills" / f"episode{index}").resolve())
    elif fault != NO_FAULT:
        raise ConfigError(f"fault '{fault}' is not dealt to episodes")
    return table


def plan_soak(config: SoakConfig, out: Path) -> list[tuple[EpisodeTask, str]]:
    """The soak's episodes and the fault of each, drawn from ``config.seed`` (the same on every resume)."""
    rng = np.random.default_rng([config.seed, 5041])
    ids = scenario_ids()
    dealt = config.episode_faults
    order: list[str] = []
    tasks = []
    for i in range(config.episodes):
        if not order:
            order = list(rng.permutation(dealt))
        fault = str(order.pop())
        scenario = ids[int(rng.integers(len(ids)))]
        speed = float(config.speeds_cm_s[int(rng.integers(len(config.speeds_cm_s)))])
        overrides = dict(config.config_overrides)
        overrides["faults"] = {
            **dict(overrides.get("faults") or {}),
            **fault_overrides(fault, i, rng, out, config.seed),
        }
        key = episode_key(scenario, speed, "offline", i, config.execution)
        tasks.append(
            (
                EpisodeTask(
                    key=key,
                    scenario=scenario,
                    speed_cm_s=speed,
                    targets=default_targets(speed),
                    seed=i,
                    prescreen="offline",
                    database="builtin",
                    out_dir=None,
                    rel_dir=None,
                    record_video=False,
                    config_overrides=overrides,
                    execution=config.execution,
                ),
                fault,
            )
        )
    return tasks


def cut_last_line(path: Path, rng: np.random.Generator) -> str | None:
    """Cut the journal's last record short, as a power cut mid-write would; returns its key."""
    data = path.read_bytes()
    if not data.endswith(b"\n") or data.count(b"\n") < 1:
        return None
    start = data.rstrip(b"\n").rfind(b"\n") + 1
    line = data[start:]
    keep = int(rng.integers(1, max(2, len(line) - 2)))
    with path.open("r+b") as f:
        f.truncate(start + keep)
        f.flush()
        os.fsync(f.fileno())
    key = record_key(json.loads(line))
    log.warning(
        "journal_cut fault: cut the last record of %s (%s) to %d of %d bytes", path, key, keep, len(line)
    )
    return key


@dataclass(frozen=True)
class SoakResult:
    """What :func:`run_soak` did.

    Attributes:
        out_dir: the soak folder.
        summary: ``soak.json``'s content.
    """

    out_dir: Path
    summary: dict[str, Any]


def run_soak(
    out_dir: Path | str,
    config: SoakConfig,
    *,
    episode_fn: EpisodeFn | None = None,
    prepare: bool = True,
    render: bool = True,
    progress: bool = True,
) -> SoakResult:
    """Run (or resume) a soak into ``out_dir``: episodes, journal check, ``soak.json`` and the report.

    Args:
        out_dir: the soak folder.
        config: what to run.
        episode_fn: run per task instead of the real episode (a picklable top-level function; tests).
        prepare: prepare the database before the workers start (off only for episode functions
            that need none).
        render: write the report at the end.
        progress: show a progress bar.

    Raises:
        ConfigError: another process holds the folder's journal.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    plan = plan_soak(config, out)
    tasks = [t for t, _ in plan]
    planned = {t.key: t for t in tasks}
    fault_of = {t.key: fault for t, fault in plan}
    workers = config.workers or os.cpu_count() or 1
    cut = "journal_cut" in config.faults
    rng = np.random.default_rng([config.seed, 4242])
    runs = _Runs(out)
    bar = tqdm(total=len(tasks), desc="soak", unit="ep", disable=not progress, smoothing=0.0)
    try:
        while True:
            with Journal(out / EPISODES_FILE, retry_crashed=config.retry_crashed) as journal:
                done = journal.finished_keys()
                bar.n = len(done & planned.keys())
                bar.refresh()
                todo = [t for t in tasks if t.key not in done]
                if not todo:
                    break
                chunk = todo[: config.segment] if cut else todo

                def on_record(record: dict[str, Any]) -> None:
                    record["fault"] = fault_of.get(str(record.get("key")), NO_FAULT)
                    journal.append(record)
                    runs.add_episode()
                    bar.update(1)

                if prepare:
                    _prepare_database(config, workers, progress)
                run_local(chunk, workers, episode_fn, on_record)
                if cut and len(chunk) >= 2:  # cut while the journal's lock is still held
                    key = cut_last_line(out / EPISODES_FILE, rng)
                    if key is not None:
                        runs.add_cut(key)
    finally:
        bar.close()
        runs.save()
    summary = _summary(out, planned, runs, config)
    (out / SOAK_FILE).write_text(json.dumps(summary, indent=2, default=json_default))
    if render:
        render_report(out, videos=0)
    return SoakResult(out, summary)


_DATABASE_READY: set[str] = set()


def _prepare_database(config: SoakConfig, workers: int, progress: bool) -> None:
    """Prepare the database once per process, before the workers start (as a sweep does)."""
    from beltgrasp.experiments.sweep import prepare_sweep_database
    from beltgrasp.experiments.sweep_config import SweepConfig

    key = json.dumps(config.config_overrides, sort_keys=True, default=str)
    if key in _DATABASE_READY:
        return
    prepare_sweep_database(SweepConfig(config_overrides=dict(config.config_overrides)), workers, progress)
    _DATABASE_READY.add(key)


RUNS_FILE = "soak_runs.json"
"""Every run of a soak folder (its wall time, episodes and journal cuts), saved after each episode,
so a soak stopped and resumed still sums its cuts and its episodes per hour."""


class _Runs:
    """The soak's runs on disk (``soak_runs.json``), this run's entry last."""

    def __init__(self, out: Path) -> None:
        self.path = out / RUNS_FILE
        self.previous: list[dict[str, Any]] = []
        if self.path.is_file():
            try:
                loaded = json.loads(self.path.read_text())
                self.previous = [r for r in loaded.get("runs", []) if isinstance(r, dict)]
            except (OSError, ValueError, AttributeError) as exc:
                log.warning("%s is unreadable (%s); earlier runs are not summed", self.path, exc)
        self._t0 = time.perf_counter()
        self.entry: dict[str, Any] = {"started_unix_s": round(time.time(), 1), "wall_s": 0.0, "episodes": 0}
        self.entry["cut_keys"] = []

    def add_episode(self) -> None:
        self.entry["episodes"] += 1
        self.save()

    def add_cut(self, key: str) -> None:
        self.entry["cut_keys"].append(key)
        self.save()

    def save(self) -> None:
        self.entry["wall_s"] = round(time.perf_counter() - self._t0, 1)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"runs": [*self.previous, self.entry]}, indent=1))
        os.replace(tmp, self.path)

    @property
    def all(self) -> list[dict[str, Any]]:
        return [*self.previous, self.entry]


def _summary(out: Path, planned: dict[str, EpisodeTask], runs: _Runs, config: SoakConfig) -> dict[str, Any]:
    """The per-fault summary and the journal's integrity: every planned episode once, none lost."""
    raw = [json.loads(line) for line in (out / EPISODES_FILE).read_bytes().splitlines() if line.strip()]
    # Summed over every run of the folder (a soak stopped and resumed).
    cuts = [k for r in runs.all for k in r.get("cut_keys", [])]
    wall_s = float(sum(float(r.get("wall_s") or 0.0) for r in runs.all))
    ran = int(sum(int(r.get("episodes") or 0) for r in runs.all))
    by_key: dict[str, list[dict[str, Any]]] = {}
    for r in raw:
        by_key.setdefault(record_key(r), []).append(r)
    # One record per episode, or crashes followed by the one retry that replaced them.
    twice = [k for k in planned if any(not r.get("crashed") for r in by_key.get(k, [])[:-1])]
    mine = [by_key[k][-1] for k in planned if k in by_key]
    return {
        "config": {
            "episodes": config.episodes,
            "faults": list(config.faults),
            "seed": config.seed,
            "speeds_cm_s": [speed_label(s) for s in config.speeds_cm_s],
            "execution": config.execution,
            "workers": config.workers,
        },
        "faults": summarize(mine),
        "journal": {
            "planned": len(planned),
            "records": len(mine),
            "missing": sum(1 for k in planned if k not in by_key),
            "duplicated": len(twice),
            "retried_crashes": sum(1 for k in planned if len(by_key.get(k, [])) > 1),
            "cuts": len(cuts),
            "cut_keys": cuts,
        },
        "crashed": sum(1 for r in mine if r.get("crashed")),
        "runs": len(runs.all),
        "wall_s": round(wall_s, 1),
        "episodes_run": ran,
        "episodes_per_hour": round(3600.0 * ran / wall_s, 1) if wall_s > 0 else None,
        "this_run": {"wall_s": runs.entry["wall_s"], "episodes": runs.entry["episodes"]},
    }
