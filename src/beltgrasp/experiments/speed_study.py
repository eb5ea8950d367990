"""``beltgrasp speed``: the paper's speed-estimation trials (Fig. 5 right), on the pipeline's own path.

Each trial is the front of an episode: a different clutter (arrangement and object types vary) starts
at the belt's upstream end with the belt running, and the pipeline's own stages run on it: global
detection, matching and static planning (which chooses the adaptive top-down local observation pose,
30 cm above the clutter's highest point, its frontmost point on the image's vertical centreline), then
local detection (:func:`beltgrasp.pipeline.local_detection`), which streams depth frames at 30 fps
until the clutter's leading edge reaches the horizontal centreline. Both estimators run on that
stream: the paper's eq. 2 and our least-squares fit. The truth is the clutter's own speed, measured
from the simulator state at every frame the pipeline saw (the belt's commanded speed is reported
beside it; objects creep about 0.4 % behind a friction belt).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from beltgrasp.cell import Cell
from beltgrasp.errors import BeltgraspError, InputDataError
from beltgrasp.experiments.episode import episode_world
from beltgrasp.experiments.metrics import speed_label
from beltgrasp.experiments.settings import Settings
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.interfaces import RGBDFrame
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.speed_plot import plot_speed_trials
from beltgrasp.pipeline import local_detection, plan_cycle
from beltgrasp.world.sim import SimWorld

log = logging.getLogger(__name__)

PAPER_CM_S = {5.5: (5.45, 0.10), 11.0: (11.05, 0.23)}
"""The paper's results (mean, std over 10 trials) for its two belt speeds."""


def trial_scenarios(trials: int) -> list[str]:
    """Scenario ids cycling through patterns, clutter sets and arrangements (types and layouts vary)."""
    return [f"P{1 + i % 3}-C{1 + (i // 3) % 5}-A{1 + (7 * i) % 10}" for i in range(trials)]


def _clutter_front_x(world: SimWorld) -> float:
    pts = [
        transform_points(world.object_pose(i), p.model.mesh.vertices)
        for i, p in enumerate(world.placed_objects)
    ]
    return float(np.vstack(pts)[:, 0].max())


class _TruthRecordingCamera:
    """The twin's wrist camera, recording the clutter's true front at every streamed frame."""

    def __init__(self, world: SimWorld) -> None:
        self._world = world
        self.truth: list[tuple[float, float]] = []

    @property
    def intrinsics(self) -> PinholeIntrinsics:
        return self._world.camera.intrinsics

    @property
    def T_flange_camera(self) -> NDArray[np.float64]:
        return self._world.camera.T_flange_camera

    def capture(self) -> RGBDFrame:
        return self._world.camera.capture()

    def stream(self, duration_s: float, fps: float, **kwargs: Any) -> Iterator[RGBDFrame]:
        for frame in self._world.camera.stream(duration_s, fps, **kwargs):
            self.truth.append((frame.stamp_s, _clutter_front_x(self._world)))
            yield frame


class _StudyWorld:
    """The twin seen through the recording camera (a World: the pipeline cannot tell the difference)."""

    def __init__(self, world: SimWorld) -> None:
        self.sim = world
        self.camera = _TruthRecordingCamera(world)
        self.arm = world.arm
        self.gripper = world.gripper
        self.belt = world.belt
        self.clock = world.clock

    @property
    def cell(self) -> Cell:
        return self.sim.cell

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> _StudyWorld:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def run_trial(
    scenario_id: str, speed_m_s: float, database: ObjectDatabase, settings: Settings, seed: int
) -> dict[str, Any]:
    """One trial: returns both estimates, the key times and the errors against the truth.

    Raises:
        InputDataError: the front of the cycle failed (nothing detected, nothing matched...).
    """
    speed_cm_s = 100.0 * speed_m_s
    # Both estimators on the same frames: each trial sees the clutter enter (eq. 2 needs t_1).
    settings = settings.with_overrides({"pipeline": {"speed": {"fit_without_entry": False}}})
    with episode_world(scenario_id, speed_cm_s, database, settings, seed) as scene:
        world = _StudyWorld(scene.world)
        cycle = plan_cycle(world, scene.segmenter, scene.database, settings.pipeline)
        if cycle.error is not None or cycle.local is None or cycle.observation is None:
            raise InputDataError(f"speed trial on {scenario_id}: {cycle.error}")
        try:
            eq2, ours, _ = local_detection(world, cycle.local, settings.pipeline, cycle.observation.clouds)
        except BeltgraspError as exc:
            raise InputDataError(f"speed trial on {scenario_id}: {exc}") from exc
        truth = world.camera.truth
    stamps = np.array([t for t, _ in truth])
    xs = np.array([x for _, x in truth])
    window = (stamps >= eq2.t_1_s - 1e-9) & (stamps <= eq2.t_2_s + 1e-9)
    clutter_speed = float(np.polyfit(stamps[window], xs[window], 1)[0]) if window.sum() >= 2 else speed_m_s
    x_at_t2 = float(np.interp(ours.t_2_s, stamps, xs))
    return {
        "scenario": scenario_id,
        "truth_cm_s": round(speed_cm_s, 6),
        "clutter_truth_cm_s": round(100.0 * clutter_speed, 6),
        "eq2_cm_s": round(eq2.speed_cm_s, 6),
        "ours_cm_s": round(ours.speed_cm_s, 6),
        "ours_std_cm_s": round(100.0 * ours.std_m_s, 6),
        "t_1_s": round(eq2.t_1_s, 6),
        "t_2_s": round(eq2.t_2_s, 6),
        "p_2_error_m": round(abs(float(ours.p_2_world[0]) - x_at_t2), 6),
        "p_2_error_eq2_m": round(abs(float(eq2.p_2_world[0]) - x_at_t2), 6),
        "d_1_m": round(eq2.d_1_m, 5),
        "d_2_m": round(eq2.d_2_m, 5),
        "dh_1_px": eq2.dh_1_px,
        "dh_2_px": eq2.dh_2_px,
        "frames_used": ours.frames_used,
        "dropped_frames": ours.dropped_frames,
        "zero_depth_frames": ours.zero_depth_frames,
    }


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {
        "mean_cm_s": round(float(a.mean()), 5),
        "std_cm_s": round(float(a.std(ddof=1)) if a.size > 1 else 0.0, 5),
    }


def run_speed_study(
    out_dir: Path,
    speed_cm_s: float,
    trials: int = 10,
    scenarios: list[str] | None = None,
    settings: Settings | None = None,
    database: str = "builtin",
) -> dict[str, Any]:
    """Run the trials at one speed and write ``speed.json`` and ``speed.png`` to ``out_dir``.

    Args:
        out_dir: output folder.
        speed_cm_s: belt speed.
        trials: number of trials.
        scenarios: scenario ids or files to cycle through (default :func:`trial_scenarios`).
        settings: the cell and pipeline (videos are never recorded here).
        database: the database matched against ("builtin" or a YCB folder).
    """
    if trials < 1:
        raise InputDataError(f"--trials must be at least 1, got {trials}")
    settings = (settings or Settings()).with_overrides({"episode": {"record_video": False}})
    db = open_database(database)
    specs = (
        trial_scenarios(trials) if not scenarios else [scenarios[i % len(scenarios)] for i in range(trials)]
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    records = []
    for i, sid in enumerate(tqdm(specs, desc=f"speed trials at {speed_cm_s} cm/s", unit="trial")):
        records.append(run_trial(sid, speed_cm_s / 100.0, db, settings, seed=i))
    result: dict[str, Any] = {
        "truth_cm_s": speed_cm_s,
        "clutter_truth_cm_s": _stats([r["clutter_truth_cm_s"] for r in records])["mean_cm_s"],
        "eq2": _stats([r["eq2_cm_s"] for r in records]),
        "ours": _stats([r["ours_cm_s"] for r in records]),
        "p2_error_m_max": max(r["p_2_error_m"] for r in records),
        "p2_error_eq2_m_max": max(r["p_2_error_eq2_m"] for r in records),
        "trials": records,
    }
    if speed_cm_s in PAPER_CM_S:
        mean, std = PAPER_CM_S[speed_cm_s]
        result["paper"] = {"mean_cm_s": mean, "std_cm_s": std}
    for key in ("eq2", "ours"):
        truth = result["clutter_truth_cm_s"]
        result[key]["relative_error_vs_clutter"] = round(result[key]["mean_cm_s"] / truth - 1.0, 6)
        result[key]["relative_error_vs_belt"] = round(result[key]["mean_cm_s"] / speed_cm_s - 1.0, 6)
    (out_dir / "speed.json").write_text(json.dumps(result, indent=2))
    plot_speed_trials(
        [(r["eq2_cm_s"], r["ours_cm_s"]) for r in records],
        speed_cm_s,
        out_dir / "speed.png",
        title=f"Belt speed estimates at {speed_cm_s} cm/s ({trials} trials)",
    )
    return result


def run_speed_trials(
    out_dir: Path, speeds_cm_s: list[float], trials: int, settings: Settings | None = None
) -> dict[str, Any]:
    """``run_speed_study`` per speed into ``out_dir/<speed>/``, plus ``speed_summary.json`` and ``.png``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"trials": trials, "speeds": []}
    for s in speeds_cm_s:
        r = run_speed_study(out_dir / speed_label(s), s, trials, settings=settings)
        summary["speeds"].append(
            {
                "speed_cm_s": s,
                "clutter_truth_cm_s": r["clutter_truth_cm_s"],
                "eq2": {k: v for k, v in r["eq2"].items()},
                "ours": {k: v for k, v in r["ours"].items()},
                "p2_error_m_max": r["p2_error_m_max"],
                "paper": r.get("paper"),
            }
        )
    (out_dir / "speed_summary.json").write_text(json.dumps(summary, indent=2))
    _plot_speed_summary(summary, out_dir / "speed_summary.png")
    return summary


def _plot_speed_summary(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = summary["speeds"]
    truth = [r["speed_cm_s"] for r in rows]
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for key, label, dx in (("eq2", "eq. 2", -0.15), ("ours", "least squares", 0.15)):
        err = [r[key]["mean_cm_s"] - r["speed_cm_s"] for r in rows]
        std = [r[key]["std_cm_s"] for r in rows]
        ax.errorbar([t + dx for t in truth], err, yerr=std, fmt="o", capsize=3, label=label)
    paper = [(r["speed_cm_s"], r["paper"]) for r in rows if r.get("paper")]
    if paper:
        ax.errorbar(
            [t for t, _ in paper],
            [p["mean_cm_s"] - t for t, p in paper],
            yerr=[p["std_cm_s"] for _, p in paper],
            fmt="s",
            color="grey",
            capsize=3,
            label="paper (real)",
        )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("belt speed (cm/s)")
    ax.set_ylabel("estimate − belt speed (cm/s), mean ± std")
    ax.set_title(f"Speed estimation ({summary['trials']} trials per speed)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
