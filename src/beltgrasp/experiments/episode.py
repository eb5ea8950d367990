"""``beltgrasp run``: one episode of the paper's task cycle in the twin, judged from ground truth.

The clutter of a scenario is placed at the belt's start and the belt runs from t = 0. The pipeline
(:mod:`beltgrasp.pipeline`) does the rest as it would on the real cell; :mod:`beltgrasp.experiments.judge`
watches the physics and classifies each attempt by the paper's definitions.

:func:`episode_world` builds the world, its segmenter and the truth the judge needs; the ``plan``
and ``match`` commands use the same builder, so what they show is what an episode does. It prepares the
database (every model's mesh, grasps, features and pre-screen descriptors,
:func:`beltgrasp.pipeline.prepare.prepare_database`) before the world exists, so none of that offline
work is charged to the world clock: the first episode of a process matches as fast as the next.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import InputDataError
from beltgrasp.experiments.disturbances import Push, install
from beltgrasp.experiments.fault_injection import FaultLog, inject
from beltgrasp.experiments.images import write_video
from beltgrasp.experiments.judge import EpisodeJudge, classify
from beltgrasp.experiments.llm_standin import misbehaving_endpoint, pipeline_overrides
from beltgrasp.experiments.metrics import default_targets
from beltgrasp.experiments.records import (
    attempt_match_fields,
    match_record,
    plan_record,
    posed_centre,
    sequence_record,
    tcp_offset,
    timeline_record,
)
from beltgrasp.experiments.scenarios import load_scenario
from beltgrasp.experiments.settings import Settings
from beltgrasp.experiments.truth_labels import TruthLabelledSegmenter
from beltgrasp.matching.matcher import MatchResult
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.scenarios import Scenario
from beltgrasp.parallel import open3d_threads
from beltgrasp.perception.geometric_segmenter import GeometricSegmenter
from beltgrasp.perception.segmentation import ObjectTruth, Segmenter, SimSegmenter, SimSegmenterConfig
from beltgrasp.pipeline import CycleResult, run_task_cycle
from beltgrasp.pipeline.prepare import DatabasePreparation, prepare_database
from beltgrasp.robot.gripper import gripper_preset
from beltgrasp.world.builder import EPISODE_CAMERA
from beltgrasp.world.sim import SimWorld
from beltgrasp.world.sim_frame import instance_ids_of

log = logging.getLogger(__name__)


def check_speed_cm_s(speed_cm_s: float) -> float:
    """The belt speed, or a clear error when it is not a finite number above 0."""
    if not isinstance(speed_cm_s, (int, float)) or not math.isfinite(speed_cm_s) or speed_cm_s <= 0.0:
        raise InputDataError(f"belt speed must be a finite number above 0 cm/s, got {speed_cm_s!r}")
    return float(speed_cm_s)


def check_targets(targets: int | None) -> int | None:
    """The number of objects to grasp (None: the paper's default), or a clear error below 0."""
    if targets is not None and targets < 0:
        raise InputDataError(f"--targets must be 0 or more, got {targets}")
    return targets


@dataclass
class EpisodeScene:
    """An episode's world with what the judge needs to know about it.

    Attributes:
        scenario: the scenario placed in the world.
        world: the simulated cell, belt running.
        segmenter: the simulator's segmenter (masks from the true objects' poses).
        database: the database to match against, the scenario's excluded models left out.
        global_view_poses: the true object poses at the first segmentation (the global view).
        excluded_model_ids: the scenario's excluded ids that the database held and now leaves out.
        preparation: what preparing the database did before the world existed (None: not prepared,
            ``settings.episode.prepare_database`` off).
    """

    scenario: Scenario
    world: SimWorld
    segmenter: SimSegmenter
    database: ObjectDatabase
    global_view_poses: list[NDArray[np.float64]] = field(default_factory=list)
    excluded_model_ids: tuple[str, ...] = ()
    preparation: DatabasePreparation | None = None


@contextlib.contextmanager
def episode_world(
    scenario_id: str,
    speed_cm_s: float,
    database: ObjectDatabase,
    settings: Settings,
    seed: int = 0,
    record_video: bool = False,
) -> Iterator[EpisodeScene]:
    """The twin with the scenario at the belt's start and the belt running at ``speed_cm_s`` from t = 0.

    The database is prepared first (``settings.episode.prepare_database``), before the world and its
    clock exist: the paper pre-loads its models, and the belt must not wait for them. While the world
    exists, Open3D runs on one thread (:func:`~beltgrasp.parallel.open3d_threads`).

    Raises:
        InputDataError: an unknown scenario or a bad speed.
    """
    check_speed_cm_s(speed_cm_s)
    workcell = settings.workcell
    scenario = load_scenario(scenario_id, workcell, database=database)
    # Only ids the database holds are left out: a user's scan in the YCB layout runs against any
    # database, whether or not it holds the scan's name.
    excluded = [m for m in scenario.excluded_model_ids if m in database]
    if excluded:
        database = database.without(excluded)
    preparation = None
    if settings.episode.prepare_database:
        preparation = prepare_database(database, settings.pipeline, gripper_preset(settings.cell.gripper))
    workcell = settings.with_overrides({"camera": {"seed": seed}}).workcell
    # One Open3D thread while the belt runs: an episode then replays exactly (measured, P1-C5-A3: on
    # two threads the same frame registered the plum and the lemon differently in two runs), and the
    # process-time clock, which sums every thread's CPU, charges what one core takes.
    with open3d_threads(1), SimWorld(workcell, scenario.placed()) as world:
        scene = EpisodeScene(
            scenario,
            world,
            SimSegmenter(lambda: [], instance_ids_of),
            database,
            excluded_model_ids=tuple(excluded),
            preparation=preparation,
        )

        def current_truth() -> list[ObjectTruth]:
            truth = [
                ObjectTruth(p.model.category, p.model.mesh, world.object_pose(i))
                for i, p in enumerate(world.placed_objects)
            ]
            if not scene.global_view_poses:  # the first segmentation is the global view's
                scene.global_view_poses.extend(t.T_world_object for t in truth)
            return truth

        scene.segmenter = SimSegmenter(current_truth, instance_ids_of, SimSegmenterConfig(seed=seed))
        if record_video:
            world.start_video(camera=EPISODE_CAMERA)
        world.belt.set_speed(speed_cm_s / 100.0)
        yield scene


def target_instance(cycle: CycleResult, object_name: str | None) -> int | None:
    """The world's index of the object a plan entry stands for (simulator truth via the detection)."""
    if object_name is None or cycle.observation is None or object_name not in cycle.detection_of:
        return None
    return cycle.observation.detections[cycle.detection_of[object_name]].instance_index


def run_episode(
    scenario_id: str,
    speed_cm_s: float,
    database: ObjectDatabase,
    out_dir: Path | None = None,
    targets: int | None = None,
    seed: int = 0,
    settings: Settings | None = None,
    disturbances: Sequence[Push] = (),
) -> dict[str, Any]:
    """Run one episode; writes ``episode.json``, the video and ``timeline.png`` when ``out_dir`` is given.

    ``disturbances`` act on the clutter during the episode, and ``settings.faults`` on the camera, the
    segmenter, the belt, the objects and the LLM endpoint (:mod:`beltgrasp.experiments.faults`); the
    pipeline is told of neither. The record's ``faults`` lists what was injected.

    Raises:
        InputDataError: an unknown scenario, a speed that is not above 0, targets below 0.
    """
    settings = settings or Settings()
    check_speed_cm_s(speed_cm_s)
    targets = check_targets(targets)
    targets = targets if targets is not None else default_targets(speed_cm_s)
    rec = settings.episode
    with contextlib.ExitStack() as stack:
        if settings.faults.llm:  # the pre-screen talks to an endpoint that misbehaves
            url = stack.enter_context(misbehaving_endpoint(settings.faults.llm))
            settings = settings.with_overrides({"pipeline": pipeline_overrides(url)})
        scene = stack.enter_context(
            episode_world(scenario_id, speed_cm_s, database, settings, seed, rec.record_video)
        )
        return _run_in(scene, scenario_id, speed_cm_s, targets, seed, settings, disturbances, out_dir)


def _run_in(
    scene: EpisodeScene,
    scenario_id: str,
    speed_cm_s: float,
    targets: int,
    seed: int,
    settings: Settings,
    disturbances: Sequence[Push],
    out_dir: Path | None,
) -> dict[str, Any]:
    """The task cycle in ``scene``'s world, judged; the episode's record (see :func:`run_episode`)."""
    rec = settings.episode
    world = scene.world
    applied = install(world, disturbances)
    episode_name = f"{scenario_id}_{speed_cm_s:g}_s{seed}_{settings.pipeline.execution.mode}"
    segmenter: Segmenter = scene.segmenter
    if settings.segmenter == "geometric":
        segmenter = TruthLabelledSegmenter(GeometricSegmenter(world.cell.belt), scene.segmenter)
    pipeline_world, segmenter, faults = inject(world, segmenter, settings.faults, seed, episode_name)
    if settings.faults.llm:
        faults.add("llm", world.clock.now_s(), mode=settings.faults.llm)
    judge = EpisodeJudge(world)
    snapshots: dict[str, Any] = {}
    seen: list[tuple[str, Any, float, float, list[Any]]] = []

    def on_reregistered(name: str, T_world_model: Any, scale: float, stamp_s: float) -> None:
        # Nothing has stepped since the frame: the truth now is the truth the camera saw.
        poses = [world.object_pose(i) for i in range(len(world.placed_objects))]
        seen.append((name, np.array(T_world_model), scale, stamp_s, poses))

    def on_grasped(k: int, record: dict[str, Any], phase: str) -> None:
        if phase == "closed":
            judge.closed(record)
            record["tcp_offset_m"] = tcp_offset(world)
            if out_dir is not None and record.get("grasped"):
                tcp = world.tcp_pose()[:3, 3]
                snapshots[f"attempt{k}_closed.png"] = world.render_lookat(tcp, 0.45, 135.0, -30.0)
            if not record.get("grasped"):
                judge.next_attempt()
        elif phase == "retry":
            judge.next_attempt()  # the miss was judged; the same target is tried again
        elif phase == "lifted":
            judge.lifted(record)
            if out_dir is not None:
                tcp = world.tcp_pose()[:3, 3]
                snapshots[f"attempt{k}_lifted.png"] = world.render_lookat(tcp, 0.45, 135.0, -15.0)
        elif phase == "placed":
            world.clock.wait(rec.settle_after_release_s, "settle_after_release")
            judge.placed(record)
            judge.next_attempt()

    cycle = run_task_cycle(
        pipeline_world,  # the twin, or the twin with faults (the same protocol)
        segmenter,
        scene.database,
        targets,
        settings.pipeline,
        on_grasped,
        on_reregistered,
    )
    world.belt.set_speed(0.0)
    frames = world.stop_video() if rec.record_video else []
    attempts = [_classify_target(r, target_instance(cycle, r.get("object"))) for r in cycle.attempts]
    errors = _reregistration_errors(seen, cycle, scene)
    for a in attempts:
        a["reregistration_errors_m"] = [e for name, e in errors if name == a.get("object")]
        a.update(attempt_match_fields(_match_of(cycle, a.get("object"))))
    for _ in range(targets - len(attempts)):
        attempts.append(_unattempted(cycle))
    episode = _episode_json(scenario_id, speed_cm_s, seed, targets, attempts, cycle, scene)
    episode["execution"] = settings.pipeline.execution.mode
    if disturbances:
        episode["disturbances"] = [
            {"at_s": round(t, 4), "instance": d.instance, "delta_xyz_m": list(d.delta_xyz_m)}
            for t, d in applied
        ]
    if faults.events or settings.faults.active or settings.faults.llm:
        episode["faults"] = _faults_record(faults)
    if out_dir is not None:
        _write_outputs(Path(out_dir), episode, frames, snapshots, world, rec.video_name)
    return episode


def _faults_record(faults: FaultLog) -> dict[str, Any]:
    """What was injected: a count per fault and every injection in order."""
    return {"counts": faults.counts(), "injected": faults.events}


def _classify_target(record: dict[str, Any], target: int | None) -> dict[str, Any]:
    """A target's final try classified, its earlier tries (misses tried again) too; the target counts
    once for ER, performed when any of its tries was."""
    out = classify(record, target)
    earlier = [classify(e, target) for e in record.get("earlier_tries") or []]
    out["earlier_tries"] = earlier
    out["performed"] = bool(out["performed"] or any(e["performed"] for e in earlier))
    return out


def _reregistration_errors(
    seen: list[tuple[str, Any, float, float, list[Any]]], cycle: CycleResult, scene: EpisodeScene
) -> list[tuple[str, float]]:
    """(object, planar centre error in m) of every pregrasp re-registration against the truth at its frame."""
    out = []
    for name, T, scale, _stamp, poses in seen:
        i = target_instance(cycle, name)
        if i is None or name not in cycle.detection_of:
            continue
        match = cycle.matches[cycle.detection_of[name]]
        if match.reference is None or match.reference not in scene.database:
            continue
        err = posed_centre(scene.database.get(match.reference).mesh, T, scale) - posed_centre(
            scene.world.placed_objects[i].model.mesh, poses[i]
        )
        out.append((name, round(float(np.linalg.norm(err[:2])), 5)))
    return out


def _match_of(cycle: CycleResult, object_name: str | None) -> MatchResult | None:
    """The match of a planned object (by its name in the plan), if it had one."""
    i = cycle.detection_of.get(object_name) if object_name is not None else None
    return cycle.matches[i] if i is not None and 0 <= i < len(cycle.matches) else None


def _passed_over_reason(cycle: CycleResult) -> str | None:
    """Why the plan ran out of targets: the objects passed over, each with its reason."""
    if not cycle.passed_over:
        return None
    return "passed over: " + "; ".join(f"{p['object']}: {p['reason']}" for p in cycle.passed_over)


def _unattempted(cycle: CycleResult) -> dict[str, Any]:
    """The record of a target the cycle never reached (it stopped early, or the plan ran out)."""
    return {
        "object": None,
        "grasped": False,
        "performed": False,
        "closed_on_target": False,
        "outcome": "cycle_error" if cycle.error else "no_feasible_grasp_before_belt_end",
        "reason": cycle.error or _passed_over_reason(cycle),
        "t_p": None,
        "t_m": None,
        "wait": None,
    }


def _episode_json(
    scenario_id: str,
    speed_cm_s: float,
    seed: int,
    targets: int,
    attempts: list[dict[str, Any]],
    cycle: CycleResult,
    scene: EpisodeScene,
) -> dict[str, Any]:
    world = scene.world
    return {
        "scenario": scenario_id,
        "speed_cm_s": speed_cm_s,
        "seed": seed,
        "targets": targets,
        "performed": sum(1 for a in attempts if a["performed"]),
        "successes": sum(1 for a in attempts if a["outcome"] == "success"),
        "closed_on_target": sum(1 for a in attempts if a.get("closed_on_target")),
        "attempts": attempts,
        "error": cycle.error,
        "speed_estimate_cm_s": None if cycle.speed is None else round(cycle.speed.speed_cm_s, 4),
        "objects": [
            {"name": o.name, "model": o.model.model_id, "category": o.model.category}
            | ({"source_model": src} if src else {})
            for o, src in zip(
                scene.scenario.objects,
                scene.scenario.source_model_ids or [None] * len(scene.scenario.objects),
                strict=True,
            )
        ],
        "excluded_model_ids": list(scene.excluded_model_ids),
        "kept_model_ids": list(scene.scenario.kept_model_ids),
        "matches": [match_record(m, world, scene.database, scene.global_view_poses) for m in cycle.matches],
        "sequence": [] if cycle.plan is None else [sequence_record(e) for e in cycle.plan.sequence],
        "plan": None if cycle.plan is None else plan_record(cycle.plan, cycle.static_local),
        "passed_over": list(cycle.passed_over),
        "database_prep": None if scene.preparation is None else _preparation_record(scene.preparation),
        "timeline": timeline_record(world.clock.timeline),
        "stage_totals_s": {k: round(v, 4) for k, v in world.clock.totals_s().items()},
        "sim_seconds": round(world.clock.now_s(), 3),
    }


def _preparation_record(prep: DatabasePreparation) -> dict[str, Any]:
    """What preparing the database did before the world existed (off the clock): counts, not models."""
    rec = prep.to_json()
    rec.pop("models")
    return rec


def _write_outputs(
    out_dir: Path,
    episode: dict[str, Any],
    frames: list[Any],
    snapshots: dict[str, Any],
    world: SimWorld,
    video_name: str,
) -> None:
    import imageio.v3 as iio

    from beltgrasp.experiments.timeline_plot import plot_timeline

    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "episode.json").write_text(json.dumps(episode, indent=2))
    if frames:
        write_video(frames, out_dir / video_name, world.config.sim.video_fps)
    for name, image in snapshots.items():
        iio.imwrite(out_dir / name, image)
    title = f"{episode['scenario']} at {episode['speed_cm_s']} cm/s"
    plot_timeline(world.clock.timeline, out_dir / "timeline.png", title=title)
