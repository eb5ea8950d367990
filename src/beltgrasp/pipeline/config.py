"""The task cycle's settings: one frozen dataclass per stage, gathered in :class:`PipelineConfig`."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

from beltgrasp.grasping.antipodal_types import AntipodalConfig
from beltgrasp.grasping.dynamic_planner import (
    DynamicPlannerConfig,
)
from beltgrasp.grasping.hull_grasps import HullGraspConfig
from beltgrasp.grasping.motion_check_config import MotionCheckConfig
from beltgrasp.grasping.observation import ObservationConfig
from beltgrasp.grasping.static_types import StaticPlannerConfig
from beltgrasp.grasping.verification import VerificationConfig
from beltgrasp.matching.matcher import (
    MatchConfig,
)
from beltgrasp.matching.prescreen import PrescreenConfig
from beltgrasp.matching.reregistration import ReregistrationConfig
from beltgrasp.perception.clouds import CloudConfig
from beltgrasp.perception.clutter_shift import ClutterShiftConfig
from beltgrasp.perception.object_track_config import ObjectTrackerConfig
from beltgrasp.perception.pregrasp_view import PregraspViewConfig
from beltgrasp.perception.speed_types import SpeedConfig
from beltgrasp.pipeline.pregrasp_route import RouteConfig

log = logging.getLogger(__name__)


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
        mode: "closed" (ours: each object tracked, the target looked at again from the pregrasp,
            the grasp corrected and checked against what is seen, the move to the pregrasp checked
            against the clutter, a miss noticed and retried) or "paper" (the paper's execution: open
            loop after ``t_2``).
        track_belt_while_closing: move the hand with the estimated belt speed while the jaws close.
        lift_m: straight lift after closing (at least; higher when the held object must clear the
            box's rim on the way over).
        lift_s: duration of a lift of ``lift_m`` (longer lifts take proportionally longer).
        retreat_m: after a protective stop the hand backs straight up this far before going on.
        rim_clearance_m: the held object's bottom passes this far above the box's rim. It hangs
            as far below the TCP as the TCP was above the belt when the jaws closed (measured
            before this: cans held at mid-height were swept into the box's outer wall, 10 of the
            first 17 Table 1 episodes lost one so).
        carry_speed_fraction: share of the joint speed limit for the carry to the box (measured:
            at 0.8 a flat box held 1.3 cm above its centre, as the belt margin allows, swung out of
            the jaws on the demo's second grasp; at 0.5 it stays).
        drop_height_m: TCP height above the box floor when releasing (raised where a tall object
            held low would not clear the rim).
        load_clearance_m: the carry's move to the box keeps this much free space between the arm's
            links and the object it holds (:mod:`~beltgrasp.pipeline.carry`; measured: the nearest
            drop configuration of a grasp with the shoulder turned back folded the forearm onto a
            held box, lost in each of 10 runs of the README's demo at a0fc472).
        max_approach_turn_rad: a grasp is usable only if its pregrasp has an IK solution within
            this (max over joints) of the grasp's own: the straight approach stays on one IK branch.
            Near the edge of the reach the pregrasp's nearest solution can be on another branch, and
            moving there swings the whole arm (measured: 2.9 rad on the base joint, through a bottle).
    """

    mode: Literal["closed", "paper"] = "closed"
    track_belt_while_closing: bool = True
    lift_m: float = 0.15
    lift_s: float = 0.6
    carry_speed_fraction: float = 0.5
    max_approach_turn_rad: float = 1.0
    rim_clearance_m: float = 0.03
    drop_height_m: float = 0.30
    retreat_m: float = 0.10
    load_clearance_m: float = 0.02


@dataclass(frozen=True)
class ClosedLoopConfig:
    """The closed-loop execution's settings (``execution.mode = "closed"``).

    Attributes:
        observe_fps_hz: rate of the wrist camera's depth frames while the hand waits at a pregrasp.
        observe_window_s: the frames come from the last this-long of the wait (the object nearest
            the grasp; the earliest frames may not see it yet).
        max_frames: most frames cut and re-registered per wait (the newest's correction is used).
        max_yaw_step_rad: a re-registration that turns the target more than this is trusted for
            its position only (a partial view of a near-symmetric shape turns freely).
        reacquire_margin_m: when the target is not found where predicted, it is looked for in a gate
            grown by this, from its observed piece's centre.
        reacquire_max_m: ... and accepted at most this far (x-y) from the prediction.
        hover_clearance_m: a hand waiting above the clutter keeps its fingertips this far above
            the clutter's top (the objects pass under it).
        max_backoff_m: the longest back-off along the approach a waiting hand takes.
        side_clear_of_target: a side grasp's hand waits with its fingertips ``hover_clearance_m``
            out of the target's lane across the belt (backed off further than the planner's
            ``pregrasp_distance_m`` where that is needed, up to ``max_backoff_m``).
        backoff_fallback: where the full back-off's pregrasp is out of reach on the grasp's IK
            branch, shorter ones are tried, at most ``backoff_step_m`` shorter each, down to the
            planner's ``pregrasp_distance_m`` (off by default: ``ClosedLoopActions.pregrasp_candidates``
            gives the episode it lost).
        backoff_step_m: see ``backoff_fallback``.
        max_correction_m: a correction of the grasp's position beyond this (x-y) rejects it: the
            object is not where it was planned for and the grasp is planned again (within it, the
            corrected grasp is checked against what is seen, neighbours included).
        max_correction_rad: the same for the grasp's rotation.
        max_centring_m: the grasp is moved along its jaw axis onto the middle of the target as seen
            between the fingers, by at most this (0: never).
        miss_width_fraction: jaws closed below this share of the planned width closed on nothing
            (low: a reference of another size puts the planned width well off the object's, and a
            box held across its narrow side is no miss).
        miss_min_width_m: ... or below this opening, whatever the planned width.
        max_retries: tries of the same target after a miss (while the belt allows).
        belt_change_tolerance_m: the first frame of each wait at a pregrasp is fit to the clutter's
            predicted points shifted along the belt (``belt_check``); a clear shift beyond this means
            the belt ran at another speed than assumed: the speed is re-estimated from the shift and
            every track moves with it, so the target and later ones are planned on it (0: never).
        belt_check: that fit.
        belt_check_early_s: a wait at a pregrasp longer than the observation window by at least
            this has one more look, at its start, with a belt check (a belt that runs faster brings
            the clutter early, and past the view by the window).
        belt_change_min_fraction: ... and the speed it implies is at least this share off the old
            one: the neighbours' tracks carry their global-view registration error (a median 6 mm,
            p90 2 cm), so in the twin's undisturbed episodes the fit finds up to 2.3 cm at times, but
            never as a change of 10% (a belt change of concern, a drive's step, is 30%).
        belt_change_min_elapsed_s: ... and at least this long after the speed was last confirmed (a
            shift soon after is more likely an artefact, a clutter knocked by a miss, than a speed).
        belt_change_max_fraction: a new speed further than this share from the old is not believed
            (no drive steps that far; the fit found something else): the tracks are left as they are.
        tracker: the objects' Kalman tracks.
        view: cutting the target out of a pregrasp frame.
        reregistration: re-registering the reference to it.
        verification: checking a grasp against what is seen.
        motion: checking a move to a pregrasp against the clutter: the hand keeps 1 cm from the
            neighbours and 2 cm from the target (the predictions err by several millimetres, and a
            hand that touches an object on its way stops the arm).
        route: when the arm leaves for a pregrasp and which way it goes
            (:mod:`beltgrasp.pipeline.pregrasp_route`).
        skip_unexecutable: before an object is made a target, its grasps are checked at every
            future state Algorithm 1 would step through (no motion); an object with none feasible
            anywhere is passed over for the next in the sequence, and recorded as skipped in the
            next target's record (``skipped_before``). It is planning: the paper's Algorithm 1 on
            such an object ends without a grasp.
        keep_untouched_targets: a target that no grasp was executed on (none met the time
            condition) stays in the clutter its successors are checked against, where its track
            says; off, it is dropped from it as if it had been placed.
    """

    observe_fps_hz: float = 15.0
    observe_window_s: float = 0.3
    max_frames: int = 6
    max_yaw_step_rad: float = 0.2
    reacquire_margin_m: float = 0.06
    reacquire_max_m: float = 0.07
    hover_clearance_m: float = 0.03
    max_backoff_m: float = 0.2
    backoff_fallback: bool = False
    backoff_step_m: float = 0.05
    side_clear_of_target: bool = False
    max_correction_m: float = 0.05
    max_correction_rad: float = 0.35
    max_centring_m: float = 0.02
    miss_width_fraction: float = 0.15
    miss_min_width_m: float = 0.004
    max_retries: int = 1
    belt_change_tolerance_m: float = 0.03
    belt_check_early_s: float = 0.5
    belt_check: ClutterShiftConfig = field(default_factory=ClutterShiftConfig)
    belt_change_min_fraction: float = 0.1
    belt_change_min_elapsed_s: float = 1.0
    belt_change_max_fraction: float = 0.6
    tracker: ObjectTrackerConfig = field(default_factory=ObjectTrackerConfig)
    view: PregraspViewConfig = field(default_factory=PregraspViewConfig)
    reregistration: ReregistrationConfig = field(default_factory=ReregistrationConfig)
    verification: VerificationConfig = field(default_factory=VerificationConfig)
    motion: MotionCheckConfig = field(
        default_factory=lambda: MotionCheckConfig(hand_margin_m=0.01, target_margin_m=0.02)
    )
    route: RouteConfig = field(default_factory=RouteConfig)
    skip_unexecutable: bool = True
    keep_untouched_targets: bool = True

    def __post_init__(self) -> None:
        if self.observe_fps_hz <= 0.0 or self.max_frames < 1 or self.max_retries < 0:
            raise ValueError("observe_fps_hz must be > 0, max_frames >= 1 and max_retries >= 0")
        if self.backoff_step_m <= 0.0:
            raise ValueError(f"backoff_step_m must be > 0 (got {self.backoff_step_m})")
        if self.belt_change_tolerance_m < 0.0 or not 0.0 <= self.belt_change_min_fraction < (
            self.belt_change_max_fraction
        ):
            raise ValueError(
                "belt_change_tolerance_m must be >= 0 (0: off), 0 <= belt_change_min_fraction < "
                "belt_change_max_fraction"
            )
        if self.route.max_wait_s < self.observe_window_s:
            raise ValueError(
                f"route.max_wait_s ({self.route.max_wait_s} s) must be at least observe_window_s "
                f"({self.observe_window_s} s): the target is looked at in the last part of the wait"
            )


@dataclass(frozen=True)
class PipelineConfig:
    """Every stage's settings; a TOML file overrides any field (tables by stage).

    The cell's layout is not here: every stage reads it from ``world.cell`` (one source).

    Attributes:
        move_while_matching: the arm leaves for the local view as soon as the global view's clouds
            give the clutter's extent, and similarity matching and static planning run while it
            moves (the paper plans while the robot moves). False: the stages run one after the other,
            and the arm waits for them at the global view.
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
    move_while_matching: bool = True
    keep_frames_while_planning: bool = True
    dynamic: DynamicPlannerConfig = field(default_factory=DynamicPlannerConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    closed_loop: ClosedLoopConfig = field(default_factory=ClosedLoopConfig)
    model_surface_points: int = 500
    hull_grasps: HullGraspConfig = field(default_factory=HullGraspConfig)

    def __post_init__(self) -> None:
        if self.speed_estimator not in ("least_squares", "eq2"):
            raise ValueError("speed_estimator must be 'least_squares' or 'eq2'")
