"""One task cycle of the paper over any World: from a diagonal RGBD frame to objects in the box.

    global detection → similarity matching → static planning → local detection → dynamic grasping

Each stage is one function below, timed on the world clock (``clock.compute``), so the clutter keeps
moving while the program thinks. The pipeline talks only to the ``beltgrasp.interfaces.World``
protocols (camera, arm, gripper, belt, clock): the simulator and a real cell both serve it. Ground
truth (which object the gripper really holds, whether it landed in the box) is not the pipeline's to
know; the episode runner (``experiments/episode.py``) judges outcomes from the simulator's state.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ArmStoppedError, BeltgraspError, InputDataError
from beltgrasp.geometry.se3 import make_transform
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.cache import load_or_plan
from beltgrasp.grasping.dynamic_planner import (
    ClutterMotion,
    DynamicAttempt,
    DynamicPlannerConfig,
    FeasibleGrasps,
    grasp_moving_object,
)
from beltgrasp.grasping.feasibility import check_grasps_at
from beltgrasp.grasping.observation import LocalObservation, ObservationConfig, local_observation_pose
from beltgrasp.grasping.static_planner import plan_static
from beltgrasp.grasping.static_types import PlannedObject, PlanningObject, StaticPlan, StaticPlannerConfig
from beltgrasp.grasping.transfer import transfer_match_grasps
from beltgrasp.interfaces import RGBDFrame, World
from beltgrasp.matching.matcher import (
    MatchConfig,
    MatchResult,
    match_objects,
    posed_reference_points,
)
from beltgrasp.matching.prescreen import PrescreenConfig, make_prescreener
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.clouds import CloudConfig, ObjectCloud, object_clouds
from beltgrasp.perception.segmentation import Detection, Segmenter, filter_belt_roi, filter_contained
from beltgrasp.perception.speed import estimate_speed
from beltgrasp.perception.speed_types import ClutterNotObservedError, SpeedConfig, SpeedEstimate
from beltgrasp.perception.tracking import ClutterTracker
from beltgrasp.robot.camera_poses import diagonal_view, tcp_for_camera
from beltgrasp.robot.cartesian import UnreachableError, linear_path
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import plan_point_to_point

log = logging.getLogger(__name__)


GraspObserver = Callable[[int, dict[str, Any], str], None]
"""``(attempt index, attempt record, phase)``: called as each attempt closes, lifts and is placed."""


class TaskCycleError(BeltgraspError):
    """A stage of the task cycle could not go on (no detections, no reachable pose...)."""


@dataclass(frozen=True)
class LatencyConfig:
    """Configured stand-ins for models this machine does not run (charged on the clock; 0 = none).

    Attributes:
        segmentation_s: per frame, for Detic on the paper's RTX 3060.
        prescreen_s: per object, for a GPT-4o call.
    """

    segmentation_s: float = 0.0
    prescreen_s: float = 0.0


@dataclass(frozen=True)
class ExecutionConfig:
    """How a grasp is executed once Algorithm 1 commits to it.

    Attributes:
        track_belt_while_closing: move the hand with the estimated belt speed while the jaws close.
        lift_m: straight lift after closing (at least; higher when the held object must clear the
            box's rim on the way over).
        lift_s: duration of a lift of ``lift_m`` (longer lifts take proportionally longer).
        retreat_m: after a protective stop the hand backs straight up this far before going on.
        rim_clearance_m: the held object's bottom passes this far above the box's rim. It hangs
            as far below the TCP as the TCP was above the belt when the jaws closed (measured
            before this: cans held at mid-height were swept into the box's outer wall, 10 of the
            first 17 Table 1 episodes lost one so).
        carry_speed_fraction: share of the joint speed limit for the carry to the box.
        drop_height_m: TCP height above the box floor when releasing (raised where a tall object
            held low would not clear the rim).
        max_approach_turn_rad: a grasp is usable only if its pregrasp has an IK solution within
            this (max over joints) of the grasp's own: the straight approach stays on one IK branch.
            Near the edge of the reach the pregrasp's nearest solution can be on another branch, and
            moving there swings the whole arm (measured: 2.9 rad on the base joint, through a bottle).
    """

    track_belt_while_closing: bool = True
    lift_m: float = 0.15
    lift_s: float = 0.6
    carry_speed_fraction: float = 0.8
    max_approach_turn_rad: float = 1.0
    rim_clearance_m: float = 0.03
    drop_height_m: float = 0.30
    retreat_m: float = 0.10


@dataclass(frozen=True)
class PipelineConfig:
    """Every stage's settings; a TOML file overrides any field (tables by stage).

    The cell's layout is not here: every stage reads it from ``world.cell`` (one source).
    """

    global_eye_m: tuple[float, float, float] = (-0.55, 0.22, 0.62)
    global_target_m: tuple[float, float, float] = (-1.22, 0.50, 0.04)
    latency: LatencyConfig = field(default_factory=LatencyConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    prescreen: PrescreenConfig = field(default_factory=PrescreenConfig)
    match: MatchConfig = field(default_factory=MatchConfig)
    antipodal: AntipodalConfig = field(default_factory=AntipodalConfig)
    static: StaticPlannerConfig = field(default_factory=StaticPlannerConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    speed_estimator: str = "least_squares"
    max_stream_s: float = 40.0
    local_retries: int = 2
    dynamic: DynamicPlannerConfig = field(default_factory=DynamicPlannerConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    model_surface_points: int = 500

    def __post_init__(self) -> None:
        if self.speed_estimator not in ("least_squares", "eq2"):
            raise ValueError("speed_estimator must be 'least_squares' or 'eq2'")


# -- results -------------------------------------------------------------------------------------------


@dataclass
class GlobalObservation:
    """Step 1's output: the frame, detections and per-object clouds (failed clouds dropped)."""

    frame: RGBDFrame
    detections: list[Detection]
    clouds: list[ObjectCloud]


@dataclass
class CycleResult:
    """What the task cycle did (the episode runner adds ground truth).

    Attributes:
        observation: the global observation.
        matches: one match per cloud.
        plan: the static plan (None if planning was impossible).
        local: the local observation pose used (moved downstream if the clutter was already in view).
        speed: the speed estimate used (and the other one).
        attempts: Algorithm 1's record per targeted object, with the execution phases.
        error: why the cycle stopped early, if it did.
        static_local: the local observation pose static planning chose.
        detection_of: each planned object's index into ``observation.detections``.
    """

    observation: GlobalObservation | None = None
    matches: list[MatchResult] = field(default_factory=list)
    plan: StaticPlan | None = None
    local: LocalObservation | None = None
    speed: SpeedEstimate | None = None
    speed_other: SpeedEstimate | None = None
    attempts: list[dict[str, Any]] = field(default_factory=list)
    error: str | None = None
    static_local: LocalObservation | None = None
    detection_of: dict[str, int] = field(default_factory=dict)


# -- the stages ---------------------------------------------------------------------------------------


def kinematics_for(world: World) -> UR5eKinematics:
    """The arm's kinematics with the gripper's tool offset."""
    return UR5eKinematics(T_flange_tcp=world.gripper.spec.T_flange_tcp, T_world_base=world.arm.T_world_base)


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
        prescreener = make_prescreener(config.prescreen.kind, database, config.prescreen)
        results = match_objects(observation.frame, observation.clouds, database, prescreener, config.match)
    if config.latency.prescreen_s > 0.0 and config.prescreen.kind == "llm":
        world.clock.charge_latency("matching:llm_latency", config.latency.prescreen_s * len(results))
    for r in results:
        if not r.ok:
            log.warning("matching failed for a %s: %s", r.category, r.error)
    return results


def object_name(cloud: ObjectCloud, index: int) -> str:
    """The name an observed object goes by in the plan and the records: its category and index."""
    return f"{cloud.detection.category}{index}"


def planning_objects(
    observation: GlobalObservation,
    matches: list[MatchResult],
    database: ObjectDatabase,
    world: World,
    config: PipelineConfig,
) -> list[PlanningObject]:
    """The matched objects with their transferred grasps (the planner's input)."""
    out = []
    for i, (cloud, match) in enumerate(zip(observation.clouds, matches, strict=True)):
        if not match.ok or match.T_world_model is None or match.reference is None:
            continue
        model = database.get(match.reference)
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


def static_planning(
    world: World, objects: list[PlanningObject], config: PipelineConfig
) -> tuple[StaticPlan, LocalObservation]:
    """Step 3: grasps and sequence at ``p_0``, and the adaptive local observation pose."""
    kin = kinematics_for(world)
    with world.clock.compute("static_planning"):
        local = local_observation_pose(
            [o.points_world for o in objects],
            kin,
            world.camera.T_flange_camera,
            world.arm.joint_positions(),
            config.observation,
            config.static,
        )
        plan = plan_static(objects, kin, world.gripper.spec, config.static, local_observation=local)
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
    the clutter needed to reach the view), the observation pose moves downstream by one view length
    and local detection starts again, up to ``config.local_retries`` times.
    """
    belt_z = world.cell.belt.top_z_m
    for retry in range(config.local_retries + 1):
        traj = plan_point_to_point(world.arm.joint_positions(), local.q_rad, world.arm.limits)
        world.arm.move(traj, "motion:to_local_view")
        stream = _depth_stream(world, config.max_stream_s, config.speed.fps_hz)
        tracker = ClutterTracker(config.speed.tracker, belt_z_world_m=belt_z)
        try:
            eq2, ours = estimate_speed(stream, config.speed, tracker)
            return eq2, ours, local
        except ClutterNotObservedError as exc:
            if exc.reason != "already_in_view" or clouds is None or retry == config.local_retries:
                raise
            height = float(local.T_world_camera[2, 3] - belt_z)
            shift = 2.0 * height * math.tan(world.camera.intrinsics.fov_y_rad / 2.0)
            x_new = float(local.T_world_camera[0, 3]) + shift
            log.warning("the clutter was already in the local view; moving the view %.2f m downstream", shift)
            obs_cfg = dataclasses.replace(config.observation, preferred_x_m=x_new, p0_x_m=x_new + 0.3)
            with world.clock.compute("static_planning:observation_pose"):
                local = local_observation_pose(
                    [c.points_world for c in clouds],
                    kinematics_for(world),
                    world.camera.T_flange_camera,
                    world.arm.joint_positions(),
                    obs_cfg,
                    config.static,
                )
    raise AssertionError("unreachable")


# -- execution ------------------------------------------------------------------------------------------


class WorldGraspActions:
    """Algorithm 1's robot actions on a World: pregrasp motions, approach, close (tracking the belt)."""

    def __init__(self, world: World, speed_m_s: float, config: PipelineConfig) -> None:
        self.world = world
        self.kin = kinematics_for(world)
        self.speed_m_s = speed_m_s
        self.cfg = config
        self.last_phase: dict[str, float] = {}

    def joint_positions(self) -> NDArray[np.float64]:
        return self.world.arm.joint_positions()

    def pregrasp_of(self, T_world_grasp: NDArray[np.float64]) -> NDArray[np.float64]:
        back = self.cfg.static.pregrasp_distance_m
        T = np.array(T_world_grasp, dtype=float)
        T[:3, 3] -= back * T[:3, 2]
        return T

    def pre_close_width(self, width_m: float) -> float:
        """The opening before closing: the grasp width plus the planner's clearance on each side."""
        return self.world.gripper.spec.clamp_width(width_m + 2.0 * self.cfg.static.pre_close_clearance_m)

    def move_to_pregrasp(
        self, T_world_grasp: NDArray[np.float64], q_grasp_rad: NDArray[np.float64], width_m: float
    ) -> float:
        T_pre = self.pregrasp_of(T_world_grasp)
        q_pre = self.kin.ik_nearest(T_pre, q_grasp_rad)
        if q_pre is None:
            raise UnreachableError("pregrasp out of reach")
        traj = plan_point_to_point(self.world.arm.joint_positions(), q_pre, self.world.arm.limits)
        # The hand pre-shapes to the grasp's opening while the arm moves.
        self.world.gripper.open(self.pre_close_width(width_m), blocking=False)
        self.world.arm.move(traj, "motion:to_pregrasp")
        return traj.duration_s

    def approach_and_grasp(
        self, T_world_grasp: NDArray[np.float64], width_m: float, approach_s: float
    ) -> None:
        w = self.world
        spec = w.gripper.spec
        open_w = self.pre_close_width(width_m)
        if abs(w.gripper.width_m() - open_w) > 0.003:
            w.gripper.open(open_w)
        path = linear_path(self.kin, w.arm.joint_positions(), T_world_grasp, approach_s)
        w.arm.move(path, "motion:approach")
        follow_end_s = None
        if self.cfg.execution.track_belt_while_closing and self.speed_m_s > 0.0:
            close_s = (open_w - max(width_m - 0.01, 0.0)) / spec.closing_speed_m_s + 0.2
            T_follow = np.array(T_world_grasp, dtype=float)
            T_follow[0, 3] += self.speed_m_s * close_s
            try:
                follow_end_s = w.arm.start(linear_path(self.kin, w.arm.joint_positions(), T_follow, close_s))
            except UnreachableError:
                log.debug("cannot follow the belt while closing; closing in place")
        w.gripper.close()
        if follow_end_s is not None:
            w.clock.wait_until(follow_end_s, "motion:follow_belt")


def lift_and_place(
    world: World, config: PipelineConfig, on_lifted: Callable[[], None] | None = None
) -> dict[str, float]:
    """Lift straight up, carry to the box, open; returns the phase end times (world clock)."""
    kin = kinematics_for(world)
    ex = config.execution
    times: dict[str, float] = {}
    belt, box = world.cell.belt, world.cell.box
    T = kin.tcp_pose(world.arm.joint_positions())
    # The object hangs below the TCP by the TCP's height above the belt at closing.
    clear_z = box.rim_z_m + (T[2, 3] - belt.top_z_m) + ex.rim_clearance_m
    T_up = T.copy()
    T_up[2, 3] = max(T[2, 3] + ex.lift_m, clear_z)
    lift_s = ex.lift_s * max(1.0, (T_up[2, 3] - T[2, 3]) / ex.lift_m)
    try:
        world.arm.move(linear_path(kin, world.arm.joint_positions(), T_up, lift_s), "motion:lift")
    except UnreachableError:
        q = world.arm.joint_positions().copy()
        q[1] -= 0.25  # shoulder up: a lift without a straight line
        world.arm.move(plan_point_to_point(world.arm.joint_positions(), q, world.arm.limits), "motion:lift")
    times["lifted_s"] = world.clock.now_s()
    if on_lifted is not None:
        on_lifted()
    T_drop = make_transform(
        np.diag([1.0, -1.0, -1.0]),
        [box.center_x_m, box.center_y_m, max(box.floor_z_m + ex.drop_height_m, clear_z)],
    )
    limits = world.arm.limits.scaled(ex.carry_speed_fraction)
    # Swing over on the base joint alone, so the arm keeps the lifted pose's shape: a straight
    # joint-space move to the drop pose folds the elbow and the forearm can hit the held object
    # (measured: a 9 cm can knocked out of the grip at the end of the carry).
    q = world.arm.joint_positions()
    tcp = kin.tcp_pose(q)[:3, 3] - world.arm.T_world_base[:3, 3]
    target = np.asarray(T_drop[:3, 3]) - world.arm.T_world_base[:3, 3]
    swing = math.atan2(target[1], target[0]) - math.atan2(tcp[1], tcp[0])
    swing = (swing + math.pi) % (2.0 * math.pi) - math.pi
    q_swung = q.copy()
    q_swung[0] += swing
    world.arm.move(plan_point_to_point(q, q_swung, limits), "motion:carry")
    # Then straight to the point above the box with the hand's orientation kept: a fixed drop
    # orientation made the nearest IK solution a looping move whose wrist turn flung the object
    # out of the jaws (measured: a 9 cm can, the jaws forced open to 0.17 m).
    T_keep = kin.tcp_pose(world.arm.joint_positions())
    T_keep[:3, 3] = T_drop[:3, 3]
    q_drop = kin.ik_nearest(T_keep, world.arm.joint_positions())
    if q_drop is None:
        q_drop = kin.ik_nearest(T_drop, world.arm.joint_positions())
    if q_drop is None:
        raise TaskCycleError("the drop pose above the box is out of reach")
    world.arm.move(plan_point_to_point(world.arm.joint_positions(), q_drop, limits), "motion:carry")
    times["carried_s"] = world.clock.now_s()
    world.gripper.open()
    times["released_s"] = world.clock.now_s()
    return times


def recover_from_stop(world: World, config: PipelineConfig) -> None:
    """After a protective stop: unlock the arm, back straight up out of the clutter, open the hand.

    Backing away comes first: the hand rests on what it hit, and opening the jaws there would push
    into it again.

    Raises:
        TaskCycleError: the arm cannot be moved clear (the cycle cannot go on safely).
    """
    world.arm.clear_fault()
    kin = kinematics_for(world)
    q = world.arm.joint_positions()
    T_up = kin.tcp_pose(q)
    T_up[2, 3] += config.execution.retreat_m
    try:
        world.arm.move(linear_path(kin, q, T_up, config.execution.lift_s), "motion:retreat")
    except UnreachableError:
        q_up = q.copy()
        q_up[1] -= 0.25  # shoulder up: clear of the belt without a straight line
        world.arm.move(plan_point_to_point(q, q_up, world.arm.limits), "motion:retreat")
    except ArmStoppedError as exc:
        raise TaskCycleError(f"the arm stopped again while backing away from a collision: {exc}") from exc
    world.gripper.open()


def attempt_record(attempt: DynamicAttempt) -> dict[str, Any]:
    """The JSON record of one Algorithm 1 run."""
    return {
        "object": attempt.object,
        "t_2_s": round(attempt.t_2_s, 4),
        "grasped": attempt.grasped,
        "n": attempt.n,
        "t_n_s": None if attempt.t_n_s is None else round(attempt.t_n_s, 4),
        "t_p": round(attempt.t_p_s, 4),
        "t_m": round(attempt.t_m_s, 4),
        "wait": round(attempt.wait_s, 4),
        "width_m": attempt.width_m,
        "tries": [
            {
                "n": s.n,
                "t_n_s": round(s.t_n_s, 4),
                "feasible": s.feasible,
                "t_p_s": round(s.t_p_s, 5),
                "t_m_s": round(s.t_m_s, 4),
                "t_c_s": round(s.t_c_s, 4),
                "accepted": s.accepted,
            }
            for s in attempt.tries
        ],
        "reason": attempt.reason,
        "protective_stop": attempt.protective_stop,
    }


def dynamic_grasping(
    world: World,
    plan: StaticPlan,
    motion: ClutterMotion,
    targets: int,
    config: PipelineConfig,
    on_grasped: GraspObserver | None = None,
) -> list[dict[str, Any]]:
    """Step 5: Algorithm 1 for the first ``targets`` objects of the sequence, with pick and place.

    ``on_grasped(index, record, phase)`` (optional) is called with phase "closed" when an attempt ends
    (the jaws closed, or no grasp was executed), "lifted" after the lift and "placed" after the
    release over the box, so an observer (the twin's episode judge) can judge it from ground truth.
    """
    kin = kinematics_for(world)
    actions = WorldGraspActions(world, motion.speed_m_s, config)
    sequence = [e for e in plan.sequence if len(e.grasps) > 0]
    records: list[dict[str, Any]] = []
    remaining: list[PlannedObject] = list(sequence)
    for k, entry in enumerate(sequence[:targets]):
        neighbours = [e.object for e in remaining if e is not entry]
        # Later objects: t_2 delayed by the time spent on the earlier ones (the clutter's position
        # propagated with the speed); the first one starts from the measured t_2.
        m = motion if k == 0 else motion.delayed(world.clock.now_s())

        def check_at(
            offset: NDArray[np.float64],
            q_ref: NDArray[np.float64],
            e: PlannedObject = entry,
            nb: list[PlanningObject] = neighbours,
        ) -> FeasibleGrasps:
            chk = check_grasps_at(e, offset, kin, q_ref, nb, config.static, world.gripper.spec)
            feasible = chk.feasible.copy()
            # The pregrasp must be reachable on the grasp's own IK branch (the planner checks the grasp).
            for i in np.flatnonzero(feasible):
                q_pre = kin.ik_nearest(actions.pregrasp_of(chk.grasps.T_frame_grasp[i]), chk.q_rad[i])
                if (
                    q_pre is None
                    or np.max(np.abs(q_pre - chk.q_rad[i])) > config.execution.max_approach_turn_rad
                ):
                    feasible[i] = False
            return FeasibleGrasps(chk.grasps, feasible, chk.q_rad)

        try:
            attempt = grasp_moving_object(entry.name, m, check_at, actions, world.clock, config.dynamic)
        except UnreachableError as exc:
            attempt = DynamicAttempt(object=entry.name, t_2_s=m.t_2_s, reason=f"unreachable: {exc}")
        if attempt.protective_stop is not None:
            recover_from_stop(world, config)
        record = attempt_record(attempt)
        record["sequence_rank"] = k
        record["closed_width_m"] = round(world.gripper.width_m(), 5)
        if on_grasped is not None:
            on_grasped(k, record, "closed")
        if attempt.grasped:
            lifted = None if on_grasped is None else functools.partial(on_grasped, k, record, "lifted")
            record["phase_times"] = lift_and_place(world, config, lifted)
            if on_grasped is not None:
                on_grasped(k, record, "placed")
        records.append(record)
        remaining = [e for e in remaining if e is not entry]
    return records


def lead_point_x(clouds: list[ObjectCloud]) -> float:
    """The clutter's frontmost (max x) observed point."""
    return float(max(float(c.points_world[:, 0].max()) for c in clouds))


def plan_cycle(
    world: World,
    segmenter: Segmenter,
    database: ObjectDatabase,
    config: PipelineConfig | None = None,
    result: CycleResult | None = None,
) -> CycleResult:
    """The task cycle's front on ``world``: global detection, similarity matching, static planning.

    What ``beltgrasp plan`` shows and what an episode then executes are this one function's output.
    A stage that fails ends it with ``error`` set and everything done so far kept.
    """
    cfg = config or PipelineConfig()
    result = result if result is not None else CycleResult()
    try:
        result.observation = global_detection(world, segmenter, cfg)
        result.matches = similarity_matching(world, result.observation, database, cfg)
        objects = planning_objects(result.observation, result.matches, database, world, cfg)
        if not objects:
            raise TaskCycleError("no object was matched to a database model")
        index = {object_name(c, i): i for i, c in enumerate(result.observation.clouds)}
        result.detection_of = {o.name: index[o.name] for o in objects}
        result.plan, result.local = static_planning(world, objects, cfg)
        result.static_local = result.local
    except (BeltgraspError, InputDataError) as exc:
        log.warning("task cycle stopped: %s", exc)
        result.error = f"{type(exc).__name__}: {exc}"
    return result


def run_task_cycle(
    world: World,
    segmenter: Segmenter,
    database: ObjectDatabase,
    targets: int,
    config: PipelineConfig | None = None,
    on_grasped: GraspObserver | None = None,
) -> CycleResult:
    """The paper's task cycle on ``world`` (its belt already running): global detection to placement.

    Stages that fail end the cycle with ``error`` set and everything done so far kept.
    """
    cfg = config or PipelineConfig()
    result = plan_cycle(world, segmenter, database, cfg)
    if result.error is not None or result.plan is None or result.local is None:
        return result
    assert result.observation is not None
    try:
        eq2, ours, local = local_detection(world, result.local, cfg, result.observation.clouds)
        result.local = local
        chosen, other = (ours, eq2) if cfg.speed_estimator == "least_squares" else (eq2, ours)
        result.speed, result.speed_other = chosen, other
        lead_obs = lead_point_x(result.observation.clouds)
        motion = ClutterMotion(
            t_2_s=chosen.t_2_s,
            p_2_x_m=float(chosen.p_2_world[0]),
            speed_m_s=chosen.speed_m_s,
            lead_p0_x_m=lead_obs + float(result.plan.offset_m[0]),
        )
        result.attempts = dynamic_grasping(world, result.plan, motion, targets, cfg, on_grasped)
    except (BeltgraspError, InputDataError) as exc:
        log.warning("task cycle stopped: %s", exc)
        result.error = f"{type(exc).__name__}: {exc}"
    return result
