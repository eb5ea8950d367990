"""One task cycle: the front (:func:`plan_cycle`) then Algorithm 1 with pick and place per target."""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ArmStoppedError, BeltgraspError, InputDataError
from beltgrasp.grasping.dynamic_planner import (
    ClutterMotion,
    DynamicAttempt,
    DynamicPlannerConfig,
    FeasibleGrasps,
    MotionModel,
    future_states,
    grasp_moving_object,
)
from beltgrasp.grasping.feasibility import check_grasps_at
from beltgrasp.grasping.observation import LocalObservation
from beltgrasp.grasping.static_planner import replan_object
from beltgrasp.grasping.static_types import PlannedObject, PlanningObject, StaticPlan
from beltgrasp.interfaces import Clock, World
from beltgrasp.matching.matcher import (
    MatchResult,
)
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.segmentation import Segmenter
from beltgrasp.perception.speed_types import SpeedEstimate
from beltgrasp.pipeline.actions import WorldGraspActions, lift_and_place, recover_from_stop
from beltgrasp.pipeline.carry import load_points_of
from beltgrasp.pipeline.closed_loop import ClosedLoopActions
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.reference_fallback import plan_with_fallback_references
from beltgrasp.pipeline.stages import (
    GlobalObservation,
    TaskCycleError,
    await_arrival,
    global_detection,
    keep_local_frames,
    kinematics_for,
    lead_point_x,
    local_detection,
    object_name,
    observation_pose,
    planning_objects,
    similarity_matching,
    start_to_local_view,
    static_planning,
)
from beltgrasp.pipeline.tracked_clutter import Reregistered, TrackedClutter
from beltgrasp.robot.cartesian import UnreachableError, linear_path

log = logging.getLogger(__name__)


GraspObserver = Callable[[int, dict[str, Any], str], None]
"""``(attempt index, attempt record, phase)``: called as each attempt closes, lifts and is placed."""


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
        passed_over: the objects Algorithm 1 did not make targets, in order: name and why.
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
    passed_over: list[dict[str, str]] = field(default_factory=list)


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
        "missed_states": attempt.missed_states,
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
                "rejected": s.rejected,
                "blocked": s.blocked,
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
    loop: TrackedClutter | None = None,
    passed_over: list[dict[str, str]] | None = None,
    records: list[dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Step 5: Algorithm 1 for the first ``targets`` objects of the sequence, with pick and place.

    The attempts' records are appended to ``records`` (if given) as each ends, so a caller keeps
    them when a later stage raises.

    Objects not made targets (no usable grasp, or none feasible at any future state) are appended to
    ``passed_over`` (if given) with the reason.

    With ``loop`` (the closed-loop execution) each target's motion is its track, its actions look
    again from the pregrasp and check before closing, and a miss is tried again while the belt allows
    (``config.closed_loop.max_retries``); without it, the paper's execution.

    ``on_grasped(index, record, phase)`` (optional) is called with phase "closed" when an attempt ends
    (the jaws closed, or no grasp was executed), "retry" when a miss is about to be tried again,
    "lifted" after the lift and "placed" after the release over the box, so an observer (the twin's
    episode judge) can judge it from ground truth.
    """
    kin = kinematics_for(world)
    paper_actions = WorldGraspActions(world, motion.speed_m_s, config)
    sequence = [e for e in plan.sequence if len(e.grasps) > 0]
    if loop is not None:
        sequence = [e for e in sequence if e.name in loop.objects]
    records = records if records is not None else []
    # Every object on the belt is a neighbour, those with no usable grasp too: the plan checked each
    # object's grasps against them.
    remaining: list[PlannedObject] = list(plan.sequence)
    retries = config.closed_loop.max_retries if loop is not None else 0
    skipped: list[str] = []
    passed = passed_over if passed_over is not None else []
    # Never targets: the plan found no usable grasp for them at p_0.
    passed += [
        {"object": e.name, "reason": f"no usable grasp ({e.reason})"}
        for e in plan.sequence
        if not len(e.grasps)
    ]
    for planned in sequence:
        if len(records) >= targets:
            break
        k = len(records)
        entry = planned_against_the_belt(world, plan, planned, remaining, config)
        remaining = [entry if e is planned else e for e in remaining]
        neighbours = [e.object for e in remaining if e is not entry]
        if not len(entry.grasps):
            log.info(
                "%s: no usable grasp among the objects left on the belt; the next is the target", entry.name
            )
            skipped.append(entry.name)
            passed.append({"object": entry.name, "reason": f"no usable grasp ({entry.reason})"})
            continue
        # Later objects: t_2 delayed by the time spent on the earlier ones; the first one starts from
        # the measured t_2. The paper propagates the clutter with the speed, the loop with the track.
        t_2 = motion.t_2_s if k == 0 else world.clock.now_s()
        m: MotionModel = (
            loop.motion_for(entry.name, t_2)
            if loop is not None
            else (motion if k == 0 else motion.delayed(t_2))
        )
        actions: WorldGraspActions = (
            ClosedLoopActions(loop, entry.name) if loop is not None else paper_actions
        )

        def check_at(
            offset: NDArray[np.float64],
            q_ref: NDArray[np.float64],
            e: PlannedObject = entry,
            nb: list[PlanningObject] = neighbours,
            a: WorldGraspActions = actions,
        ) -> FeasibleGrasps:
            chk = check_grasps_at(
                e, offset, kin, q_ref, nb, config.static, world.gripper.spec, belt=world.cell.belt
            )
            feasible = chk.feasible.copy()
            # The pregrasp must be reachable on the grasp's own IK branch (the planner checks the grasp).
            for i in np.flatnonzero(feasible):
                if a.pregrasp_ik(chk.grasps.T_frame_grasp[i], chk.q_rad[i]) is None:
                    feasible[i] = False
            return FeasibleGrasps(chk.grasps, feasible, chk.q_rad)

        if (
            loop is not None
            and config.closed_loop.skip_unexecutable
            and not feasible_somewhere(m, check_at, actions.joint_positions(), world.clock, config.dynamic)
        ):
            # Planning, before any motion towards it: the object is not made a target.
            log.info(
                "%s: no grasp is feasible at any future state; the next object is the target", entry.name
            )
            skipped.append(entry.name)
            passed.append({"object": entry.name, "reason": "no grasp feasible at any future state"})
            continue
        earlier: list[dict[str, Any]] = []
        excluded: set[int] = set()
        for try_no in range(retries + 1):
            try:
                attempt = grasp_moving_object(
                    entry.name, m, check_at, actions, world.clock, config.dynamic, excluded
                )
            except UnreachableError as exc:
                attempt = DynamicAttempt(object=entry.name, t_2_s=m.t_2_s, reason=f"unreachable: {exc}")
            # Where the arm cannot get clear, the cycle ends once the record is kept.
            stuck = _recovered(world, config) if attempt.protective_stop is not None else None
            record = attempt_record(attempt)
            record["sequence_rank"] = k
            record["skipped_before"] = list(skipped)
            record["try"] = try_no
            record["closed_width_m"] = round(world.gripper.width_m(), 5)
            if attempt.grasped:  # otherwise the gripper reports on its last opening
                record["gripper_detected_object"] = world.gripper.object_detected()
            if loop is not None:
                record["closed_loop"] = actions.log if isinstance(actions, ClosedLoopActions) else {}
                record["miss_detected"] = attempt.grasped and is_miss(world, attempt, config)
            if on_grasped is not None:
                on_grasped(k, record, "closed")
            if stuck is not None:
                break
            if loop is None or not record.get("miss_detected") or try_no == retries:
                break
            # Closed on nothing: back off to the pregrasp and try the target again from here.
            log.info(
                "%s: the jaws closed on nothing (%.1f mm); trying again",
                entry.name,
                1e3 * world.gripper.width_m(),
            )
            try:
                back_off(world, actions, config, attempt.width_m or world.gripper.spec.stroke_m)
            except ArmStoppedError as exc:
                log.warning("%s: %s while backing off; no second try", entry.name, exc)
                record["protective_stop_backing_off"] = dict(exc.details)
                stuck = _recovered(world, config)
                break
            if attempt.grasp_index is not None:
                excluded.add(attempt.grasp_index)
            earlier.append(record)
            if on_grasped is not None:
                on_grasped(k, record, "retry")
            m = loop.motion_for(entry.name, world.clock.now_s())
            actions = ClosedLoopActions(loop, entry.name)
        record["earlier_tries"] = earlier
        if attempt.grasped and stuck is None:
            lifted = None if on_grasped is None else functools.partial(on_grasped, k, record, "lifted")
            record["phase_times"] = {}
            record["carry"] = {}
            try:
                lift_and_place(
                    world,
                    config,
                    lifted,
                    record["phase_times"],
                    slot=len(records),
                    load_points_tcp=load_points_of(entry, attempt.grasp_index),
                    carry=record["carry"],
                )
            except ArmStoppedError as exc:
                # Something was hit on the way to the box: stop, back off, let go; the judge
                # classifies what became of the object.
                log.warning("%s: %s", entry.name, exc)
                record["protective_stop_in_transit"] = dict(exc.details)
                stuck = _recovered(world, config)
            except TaskCycleError as exc:
                # No way up or to the box from here: the grasp was performed, the object goes where
                # it falls, and the next target is still tried (measured, P2-C5-A1 and P2-C2-A4:
                # the cycle ended, the executed grasp and the next target lost).
                log.warning("%s: %s; letting go here", entry.name, exc)
                record["transit_error"] = str(exc)
                world.gripper.open()
                stuck = _recovered(world, config)
            if on_grasped is not None:
                on_grasped(k, record, "placed")
        records.append(record)
        if stuck is not None:
            raise stuck
        skipped = []
        touched = attempt.grasped or attempt.protective_stop is not None
        if touched or loop is None or not config.closed_loop.keep_untouched_targets:
            # Placed, or lost or knocked: no longer where its track says.
            if loop is not None:
                loop.placed.add(entry.name)
            remaining = [e for e in remaining if e is not entry]
        # Never touched (no grasp met the time condition): it rides on where its track says, and the
        # later targets' checks keep it as a neighbour (measured, P1-C3-A6: dropped from them, the
        # next target's grasp became "feasible" through it and ended in a collision).
    return records


def _recovered(world: World, config: PipelineConfig) -> TaskCycleError | None:
    """:func:`.recover_from_stop`; its error (the arm cannot get clear) returned, so the caller keeps
    the attempt's record before the cycle ends."""
    try:
        recover_from_stop(world, config)
    except TaskCycleError as exc:
        return exc
    return None


def planned_against_the_belt(
    world: World,
    plan: StaticPlan,
    entry: PlannedObject,
    remaining: list[PlannedObject],
    config: PipelineConfig,
) -> PlannedObject:
    """``entry``, or where an object ranked before it is still on the belt (never grasped), ``entry``
    planned again against the objects left (:func:`~beltgrasp.grasping.static_planner.replan_object`).
    """
    if not any(e.rank < entry.rank for e in remaining if e is not entry):
        return entry
    with world.clock.compute("static_planning:replan"):
        again = replan_object(
            entry,
            [e.object for e in remaining if e is not entry],
            kinematics_for(world),
            world.gripper.spec,
            config.static,
            plan.q_ref_rad,
            belt=world.cell.belt,
            timer=world.clock.measure,
        )
    log.info(
        "%s: planned again with %s still on the belt: %d usable grasps (were %d)",
        entry.name,
        ", ".join(e.name for e in remaining if e is not entry and e.rank < entry.rank),
        len(again.grasps),
        len(entry.grasps),
    )
    return again


def feasible_somewhere(
    motion: MotionModel,
    check_at: Callable[[NDArray[np.float64], NDArray[np.float64]], FeasibleGrasps],
    q_now_rad: NDArray[np.float64],
    clock: Clock,
    config: DynamicPlannerConfig,
) -> bool:
    """Whether any of the object's grasps is feasible (IK, collisions, its pregrasp) at any of
    Algorithm 1's future states: the states it would step through, without moving.

    An object whose static grasps are feasible at ``p_0`` may have none along the belt once the
    execution's pregrasp is asked for (measured: P1-C3-A6's first bottle, 2 usable grasps at
    ``p_0``, none at any state, at both speeds); Algorithm 1 on it ends without a grasp.
    """
    with clock.compute("dynamic_planning:scan"):
        for _, t_n in future_states(motion.t_2_s, config):
            if check_at(motion.offset_at(t_n), q_now_rad).feasible.any():
                return True
    return False


def is_miss(world: World, attempt: DynamicAttempt, config: PipelineConfig) -> bool:
    """The jaws closed on nothing: the gripper detected no object, or it closed well below the
    planned width (or fully; a stall on a sliver or on debris still reads as an object to it)."""
    cl = config.closed_loop
    if not world.gripper.object_detected():
        return True
    width = world.gripper.width_m()
    planned = attempt.width_m or 0.0
    return width < max(cl.miss_min_width_m, cl.miss_width_fraction * planned)


def back_off(world: World, actions: WorldGraspActions, config: PipelineConfig, width_m: float) -> None:
    """Back straight out along the approach to the pregrasp, then open for a grasp ``width_m`` wide.

    The jaws stay closed on the way out (narrower than they came in): opened down in the clutter,
    they would push into the neighbours.

    Raises:
        ArmStoppedError: something was hit on the way out.
    """
    kin = kinematics_for(world)
    q = world.arm.joint_positions()
    T = kin.tcp_pose(q)
    T_pre = actions.pregrasp_of(T)
    try:
        world.arm.move(linear_path(kin, q, T_pre, config.dynamic.approach_s), "motion:back_off")
    except UnreachableError:
        T_up = T.copy()
        T_up[2, 3] += config.execution.retreat_m
        world.arm.move(linear_path(kin, q, T_up, config.dynamic.approach_s), "motion:back_off")
    world.gripper.open(actions.pre_close_width(width_m), blocking=True)


def halt(world: World) -> None:
    """Stop the arm where it is: every way out of the cycle but its end leaves the arm still.

    A stop that fails itself (a controller that no longer answers) is logged, not raised: the cycle's
    own error is the one to report.
    """
    try:
        if world.arm.is_moving():
            log.warning("stopping the arm: the task cycle ended in mid-motion")
        world.arm.stop()
    except Exception as exc:  # the arm's own trouble must not hide the cycle's
        log.error("could not stop the arm: %s", exc)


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
        local = arrival = None
        if cfg.move_while_matching:
            # The local view needs only the clutter's extent: the arm is on its way while the
            # objects are matched and planned.
            local = observation_pose(world, result.observation.clouds, cfg)
            started_s = world.clock.now_s()
            arrival = (started_s, start_to_local_view(world, local))
            if cfg.keep_frames_while_planning:
                keep_local_frames(world, arrival[1], cfg)
        result.matches = similarity_matching(world, result.observation, database, cfg)
        objects = planning_objects(result.observation, result.matches, database, world, cfg)
        if not objects:
            raise TaskCycleError("no object was matched to a database model")
        index = {object_name(c, i): i for i, c in enumerate(result.observation.clouds)}
        result.detection_of = {o.name: index[o.name] for o in objects}
        result.plan, result.local = static_planning(world, objects, cfg, local)
        result.matches, result.plan = plan_with_fallback_references(
            world,
            result.observation,
            result.matches,
            database,
            result.plan,
            result.local,
            cfg,
            result.detection_of,
        )
        result.static_local = result.local
        if arrival is not None:
            await_arrival(world, *arrival, "motion:to_local_view")
    except (BeltgraspError, InputDataError) as exc:
        log.warning("task cycle stopped: %s", exc)
        result.error = f"{type(exc).__name__}: {exc}"
        halt(world)
    except BaseException:
        halt(world)  # a bug or an interrupt: the arm stops before the error goes on
        raise
    return result


def run_task_cycle(
    world: World,
    segmenter: Segmenter,
    database: ObjectDatabase,
    targets: int,
    config: PipelineConfig | None = None,
    on_grasped: GraspObserver | None = None,
    on_reregistered: Reregistered | None = None,
) -> CycleResult:
    """The paper's task cycle on ``world`` (its belt already running): global detection to placement.

    ``on_reregistered`` (closed-loop execution) is told of every accepted re-registration at the
    pregrasp, at the moment of its frame.

    Stages that fail end the cycle with ``error`` set and everything done so far kept; every way out
    but the end (an error, a bug, an interrupt) stops the arm first (:func:`halt`).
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
        loop = None
        if cfg.execution.mode == "closed":
            with world.clock.compute("closed_loop:tracks"):
                loop = TrackedClutter.start(
                    world,
                    cfg,
                    result.plan,
                    result.matches,
                    result.detection_of,
                    database,
                    result.observation.frame.stamp_s,
                    chosen,
                    lead_obs,
                    on_reregistered,
                )
        dynamic_grasping(
            world, result.plan, motion, targets, cfg, on_grasped, loop, result.passed_over, result.attempts
        )
    except (BeltgraspError, InputDataError) as exc:
        log.warning("task cycle stopped: %s", exc)
        result.error = f"{type(exc).__name__}: {exc}"
        halt(world)
    except BaseException:
        halt(world)
        raise
    return result
