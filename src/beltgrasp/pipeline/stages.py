"""The front of the task cycle, one function per stage of the paper, each timed on the world clock.

    global detection → similarity matching → static planning → local detection

The cell's layout comes from ``world.cell``, the arm's limits from ``world.arm.limits``."""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import trimesh
from numpy.typing import NDArray

from beltgrasp.errors import BeltgraspError
from beltgrasp.grasping.cache import load_or_plan
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.hull_grasps import plan_hull_grasps
from beltgrasp.grasping.observation import LocalObservation, ObservationConfig, local_observation_pose
from beltgrasp.grasping.static_planner import plan_static
from beltgrasp.grasping.static_types import PlanningObject, StaticPlan
from beltgrasp.grasping.transfer import transfer_match_grasps
from beltgrasp.interfaces import FrameKeepingCamera, RGBDFrame, World
from beltgrasp.matching.matcher import (
    MatchResult,
    match_objects,
    posed_reference_points,
)
from beltgrasp.matching.prescreen import make_prescreener
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.clouds import ObjectCloud, object_clouds
from beltgrasp.perception.segmentation import Detection, Segmenter, filter_belt_roi, filter_contained
from beltgrasp.perception.speed import estimate_speed
from beltgrasp.perception.speed_types import ClutterNotObservedError, SpeedEstimate
from beltgrasp.perception.tracking import ClutterTracker
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.robot.camera_poses import diagonal_view, tcp_for_camera
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import plan_point_to_point

log = logging.getLogger(__name__)


class TaskCycleError(BeltgraspError):
    """A stage of the task cycle could not go on (no detections, no reachable pose...)."""


@dataclass
class GlobalObservation:
    """Step 1's output: the frame, detections and per-object clouds (failed clouds dropped)."""

    frame: RGBDFrame
    detections: list[Detection]
    clouds: list[ObjectCloud]


def kinematics_for(world: World) -> UR5eKinematics:
    """The arm's own kinematics (its base pose and calibration) with the gripper's tool offset."""
    return replace(world.arm.kinematics, T_flange_tcp=world.gripper.spec.T_flange_tcp)


def move_camera_to(world: World, T_world_camera: NDArray[np.float64], stage: str) -> NDArray[np.float64]:
    """Move the arm so the wrist camera is at ``T_world_camera``; returns the configuration."""
    kin = kinematics_for(world)
    T_tcp = tcp_for_camera(T_world_camera, world.camera.T_flange_camera, world.gripper.spec.T_flange_tcp)
    q = kin.ik_nearest(T_tcp, world.arm.joint_positions())
    if q is None:
        raise TaskCycleError(f"{stage}: the camera pose is out of the arm's reach")
    world.arm.move(plan_point_to_point(world.arm.joint_positions(), q, world.arm.limits), stage)
    return q


def global_detection(world: World, segmenter: Segmenter, config: PipelineConfig) -> GlobalObservation:
    """Step 1: diagonal view, one frame, instance segmentation, belt ROI and containment, clouds."""
    move_camera_to(world, diagonal_view(config.global_eye_m, config.global_target_m), "motion:to_global_view")
    frame = world.camera.capture()
    clock = world.clock
    with clock.compute("segmentation"):
        detections = segmenter.segment(frame)
        lo, hi = world.cell.belt_roi()
        detections = filter_contained(filter_belt_roi(frame, detections, lo, hi))
    if config.latency.segmentation_s > 0.0:
        clock.charge_latency("segmentation:model_latency", config.latency.segmentation_s)
    if not detections:
        raise TaskCycleError("global detection found no object on the belt")
    with clock.compute("clouds"):
        made = object_clouds(frame, detections, config.cloud)
    clouds = [c for c in made if isinstance(c, ObjectCloud)]
    kept = [d for d, c in zip(detections, made, strict=True) if isinstance(c, ObjectCloud)]
    if not clouds:
        raise TaskCycleError("no detected object gave a usable point cloud")
    return GlobalObservation(frame, kept, clouds)


def similarity_matching(
    world: World, observation: GlobalObservation, database: ObjectDatabase, config: PipelineConfig
) -> list[MatchResult]:
    """Step 2: pre-screen candidates and register them to each object's cloud."""
    with world.clock.compute("matching"):
        prescreener = make_prescreener(
            config.prescreen.kind, database, config.prescreen, belt_z_m=world.cell.belt.top_z_m
        )
        results = match_objects(
            observation.frame,
            observation.clouds,
            database,
            prescreener,
            config.match,
            belt_z_m=world.cell.belt.top_z_m,
        )
    if config.latency.prescreen_s > 0.0 and config.prescreen.kind == "llm":
        world.clock.charge_latency("matching:llm_latency", config.latency.prescreen_s * len(results))
    for r in results:
        if not r.ok:
            log.warning("matching failed for a %s: %s", r.category, r.error)
    return results


def object_name(cloud: ObjectCloud, index: int) -> str:
    """The name an observed object goes by in the plan and the records: its category and index."""
    return f"{cloud.detection.category}{index}"


HullCache = dict[int, tuple[GraspSet, NDArray[np.float64]] | None]
"""Each cloud's observed-hull grasps and hull points (or None: it has none), by cloud index."""


def planning_objects(
    observation: GlobalObservation,
    matches: list[MatchResult],
    database: ObjectDatabase,
    world: World,
    config: PipelineConfig,
    hulls: HullCache | None = None,
) -> list[PlanningObject]:
    """The matched objects with their transferred grasps (the planner's input).

    ``hulls`` keeps each cloud's observed-hull grasps (:func:`hull_grasps_of`, by cloud index) across
    calls on one observation, so planning the clutter again does not plan them again."""
    out = []
    for i, (cloud, match) in enumerate(zip(observation.clouds, matches, strict=True)):
        if not match.ok or match.T_world_model is None or match.reference is None:
            continue
        model = database.get(match.reference)
        hull = None
        if match.grasps_from_hull:
            cache = hulls if hulls is not None else {}
            if i not in cache:
                cache[i] = hull_grasps_of(cloud, match, world, config)
            hull = cache[i]
        if hull is not None:
            # The hull's unseen sides join the cloud in the collision checks, not the reference's:
            # it fitted too loosely to leave a grasp.
            grasps, model_pts = hull
        else:
            cached = load_or_plan(model, world.gripper.spec, config.antipodal)
            grasps = transfer_match_grasps(
                cached.grasps, match, world.gripper.spec.stroke_m, config.antipodal.min_open_clearance_m
            )
            # The model's unseen sides join the cloud in the collision checks (its registered surface).
            model_pts = posed_reference_points(model, match, config.model_surface_points, seed=i)
        out.append(
            PlanningObject(
                name=object_name(cloud, i),
                points_world=cloud.points_world,
                grasps_world=grasps,
                S_c=float(match.confidence),
                S_f=float(match.fitness),
                normals_world=cloud.normals_world,
                model_points_world=model_pts,
                camera_position_world=cloud.camera_position_world,
            )
        )
    return out


def hull_grasps_of(
    cloud: ObjectCloud, match: MatchResult, world: World, config: PipelineConfig
) -> tuple[GraspSet, NDArray[np.float64]] | None:
    """The object's grasps planned on its observed hull (world frame), with points sampled on the hull
    for the collision checks; None when it has none
    (:func:`~beltgrasp.grasping.hull_grasps.plan_hull_grasps`). Charged to the clock: unlike a
    reference's, these grasps are planned while the belt runs."""
    with world.clock.compute("static_planning:hull_grasps"):
        belt_z = world.cell.belt.top_z_m
        spec = world.gripper.spec
        planned = plan_hull_grasps(cloud.points_world, belt_z, spec, config.antipodal, config.hull_grasps)
        if planned is None:
            log.info("%s: no grasp on its observed hull either", match.category)
            return None
        grasps, hull = planned
        pts, _ = trimesh.sample.sample_surface(hull, config.hull_grasps.surface_points, seed=0)
    return grasps, np.asarray(pts, dtype=float)


def observation_pose(world: World, clouds: list[ObjectCloud], config: PipelineConfig) -> LocalObservation:
    """Step 3's first half: the adaptive local observation pose, from the clutter's observed points
    (all it needs; the matches are not)."""
    with world.clock.compute("static_planning:observation_pose"):
        return _local_pose(world, [c.points_world for c in clouds], config)


def _local_pose(
    world: World,
    points_world: list[NDArray[np.float64]],
    config: PipelineConfig,
    observation: ObservationConfig | None = None,
    search_to_x_m: float | None = None,
) -> LocalObservation:
    """The local observation pose over ``points_world`` for this arm and camera (IK near its joints)."""
    return local_observation_pose(
        points_world,
        kinematics_for(world),
        world.camera.T_flange_camera,
        world.arm.joint_positions(),
        observation or config.observation,
        config.static,
        cell=world.cell,
        search_to_x_m=search_to_x_m,
    )


def start_to_local_view(world: World, local: LocalObservation) -> float:
    """Start the arm towards the local observation pose (not waiting); returns its arrival time."""
    traj = plan_point_to_point(world.arm.joint_positions(), local.q_rad, world.arm.limits)
    return world.arm.start(traj, "motion:to_local_view")


def keep_local_frames(world: World, from_s: float, config: PipelineConfig) -> bool:
    """Have the camera buffer the local view's frames from ``from_s`` (the arm's arrival), while the
    program still matches and plans; False if this camera cannot (its stream then starts when read)."""
    camera = world.camera
    if not isinstance(camera, FrameKeepingCamera):
        return False
    camera.keep_frames(config.speed.fps_hz, from_s, config.max_stream_s)
    return True


def await_arrival(world: World, started_s: float, arrival_s: float, stage: str) -> None:
    """Idle until a motion started at ``started_s`` has arrived, and record it as a motion.

    The motion ran while the program computed: the timeline holds both, overlapping."""
    world.clock.wait_until(arrival_s, f"wait:{stage}")
    deadline_s = arrival_s + 2.0
    while world.arm.is_moving() and world.clock.now_s() < deadline_s:  # the real arm settles
        world.clock.wait(0.01, f"wait:{stage}")
    if world.arm.is_moving():
        log.warning("%s: the arm still moves 2 s after it should have arrived", stage)
    world.clock.record(stage, started_s, arrival_s - started_s, "motion")


def static_planning(
    world: World,
    objects: list[PlanningObject],
    config: PipelineConfig,
    local: LocalObservation | None = None,
) -> tuple[StaticPlan, LocalObservation]:
    """Step 3: grasps and sequence at ``p_0``, and the adaptive local observation pose (computed
    here from the matched objects' points unless given)."""
    kin = kinematics_for(world)
    with world.clock.compute("static_planning"):
        if local is None:
            local = _local_pose(world, [o.points_world for o in objects], config)
        plan = plan_static(
            objects,
            kin,
            world.gripper.spec,
            config.static,
            local_observation=local,
            cell=world.cell,
            timer=world.clock.measure,
        )
    return plan, local


def _depth_stream(world: World, duration_s: float, fps: float) -> Any:
    """The camera stream; depth only where the camera offers it (the tracker uses depth alone)."""
    try:
        return world.camera.stream(duration_s, fps, with_ids=False, with_rgb=False)  # type: ignore[call-arg]
    except TypeError:
        return world.camera.stream(duration_s, fps)


def local_detection(
    world: World, local: LocalObservation, config: PipelineConfig, clouds: list[ObjectCloud] | None = None
) -> tuple[SpeedEstimate, SpeedEstimate, LocalObservation]:
    """Step 4: top-down view, frame differencing until the clutter reaches the centreline.

    If the clutter is already in view when the stream starts (the upstream stages took longer than
    the clutter needed to reach the view), our estimator fits from the first frame
    (``SpeedConfig.fit_without_entry``). Where it cannot (eq. 2 chosen, the setting off, or too few
    frames before the centreline), the observation pose moves downstream by one view length and
    local detection starts again, up to ``config.local_retries`` times.
    """
    belt_z = world.cell.belt.top_z_m
    speed_cfg = config.speed
    if config.speed_estimator == "eq2":  # eq. 2 needs the entry; only our fit can start without it
        speed_cfg = dataclasses.replace(speed_cfg, fit_without_entry=False)
    for retry in range(config.local_retries + 1):
        if np.max(np.abs(world.arm.joint_positions() - local.q_rad)) > 1e-3:  # not there already
            traj = plan_point_to_point(world.arm.joint_positions(), local.q_rad, world.arm.limits)
            world.arm.move(traj, "motion:to_local_view")
        stream = _depth_stream(world, config.max_stream_s, config.speed.fps_hz)
        tracker = ClutterTracker(config.speed.tracker, belt_z_world_m=belt_z)
        try:
            eq2, ours = estimate_speed(stream, speed_cfg, tracker)
            return eq2, ours, local
        except ClutterNotObservedError as exc:
            if exc.reason != "already_in_view" or clouds is None or retry == config.local_retries:
                raise
            height = float(local.T_world_camera[2, 3] - belt_z)
            shift = 2.0 * height * math.tan(world.camera.intrinsics.fov_y_rad / 2.0)
            x_new = float(local.T_world_camera[0, 3]) + shift
            log.warning("the clutter was already in the local view; moving the view %.2f m downstream", shift)
            obs_cfg = dataclasses.replace(config.observation, preferred_x_m=x_new)
            with world.clock.compute("static_planning:observation_pose"):
                local = _local_pose(world, [c.points_world for c in clouds], config, obs_cfg, x_new + 0.3)
    raise AssertionError("unreachable")


def lead_point_x(clouds: list[ObjectCloud]) -> float:
    """The clutter's frontmost (max x) observed point."""
    return float(max(float(c.points_world[:, 0].max()) for c in clouds))
