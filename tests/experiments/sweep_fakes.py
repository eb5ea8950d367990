"""Tiny episode functions for the sweep tests (top-level, so spawned workers can unpickle them)."""

from __future__ import annotations

import os
from typing import Any

from beltgrasp.experiments.pool import THREAD_ENV_VARS, EpisodeTask, episode_config

SMALL = {
    "speeds_cm_s": (5.5, 11.0),
    "patterns": ("P1", "P2"),
    "clutters": ("C1",),
    "arrangements": ("A1", "A2"),
    "executions": ("paper",),
}
"""8 episodes."""

QUIET: dict[str, Any] = {"render": False, "progress": False, "prepare": False}
"""run_sweep's knobs for fake episodes: no report, no progress bars, no grasp planning."""


def fake_episode(task: EpisodeTask) -> dict[str, Any]:
    """A record shaped like run_episode's, decided by the scenario id; reports the worker's env."""
    ok = task.scenario.endswith("A1")
    outcome = "success" if ok else "no_feasible_grasp_before_belt_end"
    attempts = [{"outcome": outcome, "performed": ok, "closed_on_target": ok} for _ in range(task.targets)]
    return {
        "scenario": task.scenario,
        "speed_cm_s": task.speed_cm_s,
        "seed": task.seed,
        "targets": task.targets,
        "performed": sum(a["performed"] for a in attempts),
        "successes": sum(a["outcome"] == "success" for a in attempts),
        "closed_on_target": sum(a["closed_on_target"] for a in attempts),
        "attempts": attempts,
        "error": None,
        "stage_totals_s": {"match": 1.5, "motion": 4.0},
        "env": {k: os.environ.get(k) for k in (*THREAD_ENV_VARS, "MUJOCO_GL")},
    }


def raising_episode(task: EpisodeTask) -> dict[str, Any]:
    """Raises on P2-C1-A2, else as fake_episode."""
    if task.scenario == "P2-C1-A2":
        raise RuntimeError(f"planner exploded on {task.scenario}")
    return fake_episode(task)


def dying_episode(task: EpisodeTask) -> dict[str, Any]:
    """Kills its worker process on P1-C1-A2 at 5.5 cm/s (as a segfault would)."""
    if task.scenario == "P1-C1-A2" and task.speed_cm_s == 5.5:
        os._exit(3)
    return fake_episode(task)


def unserialisable_episode(task: EpisodeTask) -> dict[str, Any]:
    """Returns a record holding a value JSON cannot hold on P1-C1-A1, else as fake_episode."""
    record = fake_episode(task)
    if task.scenario == "P1-C1-A1":
        record["oops"] = {1, 2}
    return record


def cache_probe_episode(task: EpisodeTask) -> dict[str, Any]:
    """As fake_episode, plus ``cached``: per model of the task's database, whether its grasps are cached.

    Looked up with the gripper and planner settings the real episode would use, in the worker, before
    it plans anything.
    """
    from beltgrasp.grasping.cache import load_cached
    from beltgrasp.objects import open_database
    from beltgrasp.robot.gripper import gripper_preset

    cfg = episode_config(task.config_overrides, task.prescreen)
    gripper = gripper_preset(cfg.cell.gripper)
    db = open_database(task.database)
    cached = {m.model_id: load_cached(m, gripper, cfg.pipeline.antipodal) is not None for m in db}
    return {**fake_episode(task), "cached": cached, "cache_dir": os.environ.get("BELTGRASP_CACHE_DIR")}
