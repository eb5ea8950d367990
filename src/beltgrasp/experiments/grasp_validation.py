"""Physical check of pre-planned grasps: execute them in the simulator on the object alone.

For each grasp, top-ranked first, a fresh :class:`~beltgrasp.world.sim.SimWorld` holds the model resting
on the stopped belt in front of the robot (its yaw chosen so the approach comes from the robot's side);
grasps that cannot be executed there are skipped with a reason: an approach from below or too
horizontal, gripper boxes that would reach into the belt, or no IK solution. The rest are executed:
open to the planned pre-grasp width, move to a pre-grasp 8 cm back along the approach, approach in a
straight line, close, lift 20 cm, hold 2 s. A grasp *held* when the object rose by at least 18 cm and
both pads still touch it.

The approach and the close are the pipeline's own (:class:`beltgrasp.pipeline.WorldGraspActions`, on
a stopped belt), so a grasp is validated the way an episode executes it; reaching the pre-grasp from
above is the rig's own (an episode comes from the local observation pose instead).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ArmStoppedError, InputDataError
from beltgrasp.geometry.se3 import make_transform, rot_z
from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.cache import load_or_plan
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.objects import open_database
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.pipeline import PipelineConfig, WorldGraspActions
from beltgrasp.robot.cartesian import UnreachableError, linear_path
from beltgrasp.robot.gripper import GripperSpec, gripper_preset
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.world.config import WorkcellConfig
from beltgrasp.world.sim import SimWorld

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ValidationConfig:
    """How grasps are executed and judged (lengths in metres, times in seconds).

    Attributes:
        object_xy_m: where the object's canonical origin is put on the belt (world x, y).
        drop_height_m: height above the belt the object is released at, then settles.
        settle_s: time the object settles before the grasp.
        pregrasp_distance_m: the pre-grasp is this far back along the approach.
        via_height_m: the arm first goes to the pre-grasp raised this much, then straight down to it.
        via_duration_s: duration of that descent.
        approach_duration_s: duration of the straight approach.
        lift_m: lift height.
        lift_duration_s: duration of the lift.
        hold_s: time held after the lift.
        min_rise_m: the object must have risen this much to count as held.
        min_down_component: skip grasps whose approach has a smaller downward component (cosine of
            the angle to straight down); 0 allows horizontal approaches.
        belt_clearance_m: the gripper boxes at the pre-grasp opening must stay this far above the belt.
        flange_clearance_m: the flange must stay this far above the belt (a proxy for the wrist).
        open_clearance_m: pre-grasp opening beyond the grasp width (the planner's value by default).
        yaw_candidates_deg: object yaws tried after the preferred one, until IK succeeds.
    """

    object_xy_m: tuple[float, float] = (0.0, 0.5)
    drop_height_m: float = 0.001
    settle_s: float = 0.3
    pregrasp_distance_m: float = 0.08
    via_height_m: float = 0.15
    via_duration_s: float = 0.6
    approach_duration_s: float = 0.6
    lift_m: float = 0.20
    lift_duration_s: float = 1.0
    hold_s: float = 2.0
    min_rise_m: float = 0.18
    min_down_component: float = 0.2
    belt_clearance_m: float = 0.003
    flange_clearance_m: float = 0.05
    open_clearance_m: float = AntipodalConfig().open_clearance_m
    yaw_candidates_deg: tuple[float, ...] = (0.0, 90.0, -90.0, 180.0)


@dataclass(frozen=True)
class GraspTrial:
    """One grasp's outcome.

    Attributes:
        index: index of the grasp in the set given (its rank when the set is sorted).
        quality: the planner's score.
        outcome: "held", "dropped" (rose less than required), "not_grasping" (pads lost contact),
            "missed" (nothing between the pads after closing), "collision" (a protective stop on
            the way in), or a skip reason: "from_below",
            "hits_belt", "unreachable".
        rise_m: how far the object rose (NaN when skipped).
        closed_width_m: opening after closing (NaN when skipped).
        yaw_deg: object yaw used.
        approach_down: downward component of the approach in the world.
    """

    index: int
    quality: float
    outcome: str
    rise_m: float = math.nan
    closed_width_m: float = math.nan
    yaw_deg: float = 0.0
    approach_down: float = math.nan

    @property
    def executed(self) -> bool:
        """Whether the grasp was run in the simulator (not skipped)."""
        return self.outcome in ("held", "dropped", "not_grasping", "missed", "collision")

    def to_dict(self) -> dict[str, object]:
        """JSON-able values (NaN as None)."""
        return {
            "index": self.index,
            "quality": self.quality,
            "outcome": self.outcome,
            "rise_m": None if math.isnan(self.rise_m) else self.rise_m,
            "closed_width_m": None if math.isnan(self.closed_width_m) else self.closed_width_m,
            "yaw_deg": self.yaw_deg,
            "approach_down": None if math.isnan(self.approach_down) else self.approach_down,
        }


@dataclass(frozen=True)
class ValidationResult:
    """Outcome of validating one model's grasps.

    Attributes:
        model_id: the model.
        n_requested: grasps asked to execute.
        trials: every grasp looked at, in rank order (executed and skipped).
        counts: number of trials per outcome.
    """

    model_id: str
    n_requested: int
    trials: tuple[GraspTrial, ...]
    counts: dict[str, int] = field(default_factory=dict)

    @property
    def n_executed(self) -> int:
        """Grasps run in the simulator."""
        return sum(t.executed for t in self.trials)

    @property
    def n_held(self) -> int:
        """Grasps that held."""
        return sum(t.outcome == "held" for t in self.trials)

    @property
    def fraction_held(self) -> float:
        """Held / executed (0 when nothing was executed)."""
        return self.n_held / self.n_executed if self.n_executed else 0.0

    def to_dict(self) -> dict[str, object]:
        """The summary the CLI prints (``model``, ``n``, ``held``, ``fraction_held``) plus details."""
        return {
            "model": self.model_id,
            "n": self.n_executed,
            "held": self.n_held,
            "fraction_held": self.fraction_held,
            "n_requested": self.n_requested,
            "counts": dict(self.counts),
            "trials": [t.to_dict() for t in self.trials],
        }


def _object_pose(cfg: ValidationConfig, yaw_rad: float) -> FloatArray:
    return make_transform(rot_z(yaw_rad), [cfg.object_xy_m[0], cfg.object_xy_m[1], cfg.drop_height_m])


def _preferred_yaw(approach_object: FloatArray, cfg: ValidationConfig) -> float:
    """Yaw that turns the approach's horizontal part away from the robot (world +y at the belt)."""
    h = approach_object[:2]
    if float(np.linalg.norm(h)) < 0.2:
        return 0.0
    to_object = np.asarray(cfg.object_xy_m, dtype=float)
    target = to_object / (np.linalg.norm(to_object) or 1.0)
    return math.atan2(target[1], target[0]) - math.atan2(h[1], h[0])


def _lowest_box_point_z(T_world_tcp: FloatArray, gripper: GripperSpec, open_width_m: float) -> float:
    """Lowest world z of the gripper's collision boxes at a pose (4, 4) and opening."""
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    low = math.inf
    for box in gripper.collision_boxes(open_width_m):
        corners = box.T_parent_box[:3, 3] + signs * box.half_extents_m
        z = (corners @ T_world_tcp[:3, :3].T + T_world_tcp[:3, 3])[:, 2]
        low = min(low, float(z.min()))
    return low


def _waypoints(
    kin: UR5eKinematics, q_start: FloatArray, T_world_grasp: FloatArray, cfg: ValidationConfig
) -> FloatArray:
    """Joint angles (6,) of the via pose above the pre-grasp, after checking every path is feasible.

    The arm reaches the via pose (the pre-grasp raised by ``via_height_m``) by a joint motion high
    above the object, then descends in a straight line to the pre-grasp, approaches and lifts.

    Raises:
        UnreachableError: some pose or straight path has no IK solution.
    """
    T_pre = T_world_grasp.copy()
    T_pre[:3, 3] -= cfg.pregrasp_distance_m * T_world_grasp[:3, 2]
    T_via = T_pre.copy()
    T_via[2, 3] += cfg.via_height_m
    q_via = kin.ik_nearest(T_via, q_start)
    if q_via is None:
        raise UnreachableError("via pose above the pre-grasp")
    q = linear_path(kin, q_via, T_pre, cfg.via_duration_s).end
    q = linear_path(kin, q, T_world_grasp, cfg.approach_duration_s).end
    lift = T_world_grasp.copy()
    lift[2, 3] += cfg.lift_m
    linear_path(kin, q, lift, cfg.lift_duration_s)
    return q_via


def _plan_trial(
    T_object_grasp: FloatArray,
    width_m: float,
    gripper: GripperSpec,
    kin: UR5eKinematics,
    q_home: FloatArray,
    cfg: ValidationConfig,
) -> tuple[str, float, float]:
    """Pre-screen one grasp: (outcome so far, yaw, approach_down); outcome "" means executable."""
    approach = T_object_grasp[:3, 2]
    down = float(-approach[2])  # yaw does not change the vertical component
    if down < cfg.min_down_component:
        return "from_below", 0.0, down
    open_w = min(width_m + cfg.open_clearance_m, gripper.stroke_m)
    preferred = _preferred_yaw(approach, cfg)
    reason = "hits_belt"
    for extra in cfg.yaw_candidates_deg:
        yaw = preferred + math.radians(extra)
        T_world_grasp = _object_pose(cfg, yaw) @ T_object_grasp
        if _lowest_box_point_z(T_world_grasp, gripper, open_w) < cfg.belt_clearance_m:
            return "hits_belt", yaw, down
        flange_z = (T_world_grasp[:3, 3] - gripper.flange_to_tcp_m * T_world_grasp[:3, 2])[2]
        if flange_z < cfg.flange_clearance_m:
            return "hits_belt", yaw, down
        try:
            _waypoints(kin, q_home, T_world_grasp, cfg)
        except UnreachableError:
            reason = "unreachable"
            continue
        return "", yaw, down
    return reason, 0.0, down


def _pipeline_config(cfg: ValidationConfig, base: PipelineConfig | None = None) -> PipelineConfig:
    """The pipeline's settings with the rig's pre-close clearance (half the extra opening each side)."""
    base = base or PipelineConfig()
    static = dataclasses.replace(base.static, pre_close_clearance_m=cfg.open_clearance_m / 2.0)
    return dataclasses.replace(base, static=static)


def execute_grasp(
    model: ObjectModel,
    T_object_grasp: FloatArray,
    width_m: float,
    yaw_rad: float,
    cell: WorkcellConfig | None = None,
    config: ValidationConfig | None = None,
    pipeline: PipelineConfig | None = None,
) -> tuple[str, float, float]:
    """Run one grasp in a fresh simulated cell (the approach and close by ``pipeline``'s actions).

    Args:
        model: the object, placed alone on the belt.
        T_object_grasp: the grasp's TCP pose (4, 4) in the object frame.
        width_m: the grasp's width at contact.
        yaw_rad: the object's yaw on the belt.
        cell: the workcell configuration.
        config: execution settings.

    Returns:
        (outcome, rise_m, closed_width_m) with outcome "held", "dropped", "not_grasping", "missed" or
        "unreachable".
    """
    cfg = config or ValidationConfig()
    placed = PlacedObject(model, _object_pose(cfg, yaw_rad))
    with SimWorld(cell or WorkcellConfig(), [placed]) as w:
        spec = w.gripper.spec
        w.gripper.set_width(min(width_m + cfg.open_clearance_m, spec.stroke_m))
        w.settle(cfg.settle_s)
        T_world_object = w.object_pose(0)
        T_grasp = T_world_object @ T_object_grasp
        T_pre = T_grasp.copy()
        T_pre[:3, 3] -= cfg.pregrasp_distance_m * T_grasp[:3, 2]
        try:
            q_via = _waypoints(w.kinematics, w.arm.joint_positions(), T_grasp, cfg)
            w.arm.move_to(q_via)
            w.arm.move(linear_path(w.kinematics, w.arm.joint_positions(), T_pre, cfg.via_duration_s))
            actions = WorldGraspActions(w, 0.0, _pipeline_config(cfg, pipeline))
            actions.approach_and_grasp(T_grasp, width_m, cfg.approach_duration_s)
            closed = w.gripper.width_m()
            pushed = float(np.linalg.norm(w.object_pose(0)[:3, 3] - T_world_object[:3, 3]))
            if pushed > 0.01:
                log.info("the approach pushed '%s' by %.3f m before closing", model.model_id, pushed)
            if not w.gripper.is_grasping():
                return "missed", 0.0, closed
            z0 = float(w.object_pose(0)[2, 3])
            lift = w.tcp_pose()
            lift[2, 3] += cfg.lift_m
            w.arm.move(linear_path(w.kinematics, w.arm.joint_positions(), lift, cfg.lift_duration_s))
        except UnreachableError:
            return "unreachable", math.nan, math.nan
        except ArmStoppedError:
            return "collision", math.nan, math.nan
        w.clock.wait(cfg.hold_s)
        rise = float(w.object_pose(0)[2, 3]) - z0
        if rise < cfg.min_rise_m:
            return "dropped", rise, closed
        if not w.gripper.is_grasping():
            return "not_grasping", rise, closed
        return "held", rise, closed


def validate_grasps(
    model: ObjectModel,
    grasps: GraspSet,
    n: int,
    gripper: GripperSpec | None = None,
    cell: WorkcellConfig | None = None,
    config: ValidationConfig | None = None,
    pipeline: PipelineConfig | None = None,
) -> ValidationResult:
    """Execute up to ``n`` of the grasps, in the order given (best first), skipping unexecutable ones.

    Args:
        model: the object.
        grasps: its grasps in the object frame (normally sorted best first).
        n: how many grasps to execute.
        gripper: the hand; must match the cell's (default: the cell's gripper).
        cell: the workcell configuration.
        config: execution settings.
    """
    cfg = config or ValidationConfig()
    cell = cell or WorkcellConfig()
    if grasps.frame != "object":
        raise ValueError(f"grasps must be in the object frame, got '{grasps.frame}'")
    if gripper is None:
        gripper = gripper_preset(cell.cell.gripper)
    kin = UR5eKinematics(T_flange_tcp=gripper.T_flange_tcp)
    q_home = np.asarray(cell.arm.home_q_rad, dtype=float)
    trials: list[GraspTrial] = []
    executed = 0
    for i in range(len(grasps)):
        if executed >= n:
            break
        T = grasps.T_frame_grasp[i]
        width = float(grasps.width_m[i])
        quality = float(grasps.quality[i])
        reason, yaw, down = _plan_trial(T, width, gripper, kin, q_home, cfg)
        if reason:
            trials.append(GraspTrial(i, quality, reason, yaw_deg=math.degrees(yaw), approach_down=down))
            continue
        outcome, rise, closed = execute_grasp(model, T, width, yaw, cell, cfg, pipeline)
        if outcome != "unreachable":
            executed += 1
        trials.append(GraspTrial(i, quality, outcome, rise, closed, math.degrees(yaw), down))
        log.info("grasp %d of '%s': %s (rise %.3f m)", i, model.model_id, outcome, rise)
    counts: dict[str, int] = {}
    for t in trials:
        counts[t.outcome] = counts.get(t.outcome, 0) + 1
    return ValidationResult(model.model_id, n, tuple(trials), counts)


def validate_model(
    model_id: str,
    n: int = 30,
    database: str = "builtin",
    cache_root: str | Path | None = None,
    details: bool = False,
    cell: WorkcellConfig | None = None,
    pipeline: PipelineConfig | None = None,
) -> dict[str, object]:
    """Execute the model's top-ranked executable grasps in the twin (object alone on the belt).

    Returns:
        ``{"model", "n", "held", "fraction_held"}`` (n = grasps executed), plus ``counts`` per outcome
        and the per-grasp ``trials`` when ``details``.
    """
    if n <= 0:
        raise InputDataError(f"--n must be positive, got {n}")
    model = open_database(database).get(model_id)
    cell = cell or WorkcellConfig()
    hand = gripper_preset(cell.cell.gripper)
    grasps = load_or_plan(
        model, hand, (pipeline or PipelineConfig()).antipodal, Path(cache_root) if cache_root else None
    ).grasps
    result = validate_grasps(model, grasps, n, hand, cell, pipeline=pipeline)
    full = result.to_dict()
    summary: dict[str, object] = {k: full[k] for k in ("model", "n", "held", "fraction_held")}
    if details:
        summary["counts"] = full["counts"]
        summary["trials"] = full["trials"]
    return summary
