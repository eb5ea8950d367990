"""``beltgrasp speed``: the paper's speed-estimation trials (Fig. 5 right) in the simulator.

Each trial puts a different clutter (arrangement and object types vary) at the belt's start, moves the
wrist camera to the top-down local observation pose (30 cm above the clutter's highest point, its
frontmost point on the image's vertical centreline), runs the belt and streams frames at 30 fps until
the clutter's leading edge reaches the horizontal centreline. Both estimators run on the stream: the
paper's eq. 2 and our least-squares fit. The truth is the clutter's own speed measured from the
simulator state over the same frames (the belt's commanded speed is reported beside it; objects creep
about 0.4 % behind a friction belt).
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from beltgrasp.config import from_dict
from beltgrasp.errors import InputDataError
from beltgrasp.geometry.se3 import transform_points
from beltgrasp.grasping.observation import ObservationConfig, local_observation_pose
from beltgrasp.objects.scenarios import Scenario, load_scenario
from beltgrasp.perception.speed import SpeedConfig, estimate_speed
from beltgrasp.perception.speed_plot import plot_speed_trials
from beltgrasp.perception.tracking import TrackerConfig
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld

log = logging.getLogger(__name__)

PAPER_CM_S = {5.5: (5.45, 0.10), 11.0: (11.05, 0.23)}
"""The paper's results (mean, std over 10 trials) for its two belt speeds."""


@dataclass(frozen=True)
class SpeedStudyConfig:
    """Settings of the speed trials.

    Attributes:
        fps_hz: camera stream rate.
        camera_height_above_clutter_m: the paper's 30 cm above the clutter's highest point.
        camera_x_m: x of the top-down camera (upstream of p_0, within reach).
        lead_in_m: the stream starts when the clutter's front is this far before the view's edge
            (earlier frames would show an empty belt; skipping them only saves rendering).
        max_stream_s: give up a trial after this much streamed time.
    """

    fps_hz: float = 30.0
    camera_height_above_clutter_m: float = 0.30
    camera_x_m: float = -0.45
    lead_in_m: float = 0.04
    max_stream_s: float = 20.0


def trial_scenarios(trials: int) -> list[str]:
    """Scenario ids cycling through patterns, clutter sets and arrangements (types and layouts vary)."""
    return [f"P{1 + i % 3}-C{1 + (i // 3) % 5}-A{1 + (7 * i) % 10}" for i in range(trials)]


def _clutter_points(world: SimWorld) -> NDArray[np.float64]:
    pts = [
        transform_points(world.object_pose(i), p.model.mesh.vertices)
        for i, p in enumerate(world.placed_objects)
    ]
    return np.vstack(pts)


def run_trial(scenario: Scenario, speed_m_s: float, study: SpeedStudyConfig, seed: int) -> dict[str, Any]:
    """One trial: returns both estimates, the key times and the errors against the truth."""
    cfg = from_dict(WorkcellConfig, {"camera": {"seed": seed}, "sim": {"textures": False}})
    with SimWorld(cfg, scenario.placed()) as world:
        world.settle(0.2)
        # The local observation pose, as the static planner computes it (here from the true shapes).
        obs_cfg = ObservationConfig(
            height_above_top_m=study.camera_height_above_clutter_m, preferred_x_m=study.camera_x_m
        )
        try:
            local = local_observation_pose(
                _clutter_points(world),
                world.kinematics,
                world.camera.T_flange_camera,
                world.arm.joint_positions(),
                obs_cfg,
            )
        except InputDataError as exc:
            raise InputDataError(f"{scenario.scenario_id}: {exc}") from exc
        eye = local.T_world_camera[:3, 3]
        q = local.q_rad
        world.arm.move_to(q, "motion:to_local_view")
        world.belt.set_speed(speed_m_s)
        # Half the field of view along the motion, at the belt: where the clutter's front enters.
        fov_y = math.radians(cfg.camera.fov_y_deg)
        edge_x = eye[0] - (eye[2] - cfg.belt.top_z_m) * math.tan(fov_y / 2.0)
        front_x = float(_clutter_points(world)[:, 0].max())
        world.clock.wait(max(0.0, (edge_x - study.lead_in_m - front_x) / speed_m_s), "belt_to_view")
        truth: list[tuple[float, float]] = []

        def recorded() -> Any:
            for frame in world.camera.stream(study.max_stream_s, study.fps_hz, with_ids=False):
                truth.append((frame.stamp_s, float(_clutter_points(world)[:, 0].max())))
                yield frame

        speed_cfg = SpeedConfig(fps_hz=study.fps_hz, tracker=TrackerConfig(belt_z_world_m=cfg.belt.top_z_m))
        eq2, ours = estimate_speed(recorded(), speed_cfg)
    stamps = np.array([t for t, _ in truth])
    xs = np.array([x for _, x in truth])
    window = (stamps >= eq2.t_1_s - 1e-9) & (stamps <= eq2.t_2_s + 1e-9)
    clutter_speed = float(np.polyfit(stamps[window], xs[window], 1)[0]) if window.sum() >= 2 else speed_m_s
    x_at_t2 = float(np.interp(ours.t_2_s, stamps, xs))
    return {
        "scenario": scenario.scenario_id,
        "truth_cm_s": round(100.0 * speed_m_s, 6),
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
    study: SpeedStudyConfig | None = None,
    scenarios: list[str] | None = None,
) -> dict[str, Any]:
    """Run the trials at one speed and write ``speed.json`` and ``speed.png`` to ``out_dir``.

    Args:
        out_dir: output folder.
        speed_cm_s: belt speed.
        trials: number of trials.
        study: settings.
        scenarios: scenario ids or files to cycle through (default :func:`trial_scenarios`).
    """
    study = study or SpeedStudyConfig()
    if trials < 1:
        raise InputDataError(f"--trials must be at least 1, got {trials}")
    specs = (
        trial_scenarios(trials) if not scenarios else [scenarios[i % len(scenarios)] for i in range(trials)]
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    records = []
    for i, sid in enumerate(tqdm(specs, desc=f"speed trials at {speed_cm_s} cm/s", unit="trial")):
        records.append(run_trial(load_scenario(sid), speed_cm_s / 100.0, study, seed=i))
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
