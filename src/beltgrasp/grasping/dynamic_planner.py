"""Dynamic grasp planning: the paper's Algorithm 1, timing each grasp to the moving clutter.

From ``t_2`` (the clutter's leading point reached the local view's centreline at ``p_2``), future
states ``t_n = t_2 + (n − 2)·Δt`` are stepped with ``p_n = p_2 + v·(n − 2)·Δt``. At each, the static
grasps (planned at ``p_0``) are translated to ``p_n`` and re-checked (IK and collision); the feasible
grasp nearest the current configuration (the local observation pose for the first object) is chosen
and the robot moves to its pregrasp. The cumulative time ``t_c`` since ``t_2`` (planning ``t_p`` plus
motion ``t_m``, measured on the world clock) decides: if ``t_c + t_a < (n − 2)·Δt`` the robot waits the
difference, approaches in ``t_a`` and grasps as the object arrives; otherwise the next ``n`` is tried.

Later objects repeat this with ``t_2`` delayed by the time spent on the earlier ones; the clutter's
position is propagated to the delayed ``t_2`` with the estimated speed (``p_2' = p_2 + v·t_d``).

The algorithm talks to the robot through :class:`GraspActions` and to time through the world
:class:`~beltgrasp.interfaces.Clock`, so it runs the same on the simulator, the real cell, or a scripted
clock in tests.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ArmStoppedError
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.interfaces import Clock

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DynamicPlannerConfig:
    """Algorithm 1's settings (paper values as defaults).

    Attributes:
        dt_s: Δt between future states.
        approach_s: t_a, time of the straight approach from pregrasp to grasp.
        first_n: the first future state (the paper starts at n = 3, one Δt after t_2).
        max_lookahead_s: give up when ``t_n − t_2`` exceeds this (the clutter has left the reach).
        max_switch_rad: once the hand waits at a pregrasp beside the clutter, a later state's grasp
            whose joint solution is further than this (max over joints) from the current one is not
            taken; the robot stays and the next state is tried. The move to it is a joint-space
            swing (often to another IK branch) that no collision check covers; measured: a 2.9 rad
            base-and-shoulder swing from one side pregrasp to the next knocked a 21 cm bottle over.
            Following the same grasp along the belt turns joints by about 0.1 rad per Δt.
        max_blocked_per_state: grasps whose move to the pregrasp would hit the clutter are skipped
            for the next nearest, at most this many per state.
        requeue_blocked: grasps whose move was blocked at an earlier state are tried after the
            fresh ones (each state checks only ``max_blocked_per_state``, mostly the same nearest
            ones). Off by default, with the routes of ``pipeline.closed_loop.route`` (their
            docstring gives the A/B).
        skip_missed_states: a state whose time condition cannot hold any more, however fast the
            planning and the move (``t_c + t_a >= (n − 2)·Δt`` before planning), is passed over
            without planning or moving for it. It happens when ``t_2`` came while the program still
            matched and planned (the local view's frames kept meanwhile, a fast belt): at 33 cm/s
            the first state was 0.4 s in the past when Algorithm 1 began, and its try cost a
            planning and a move to a pregrasp for nothing. False tries every state, as the paper's
            loop reads.
        time_before_moving: where the robot knows before it moves when it would arrive at the
            pregrasp (:meth:`GraspActions.arrival_s`, the closed loop's checked route), a state whose
            time condition that arrival would miss is passed over without moving; the paper's loop
            moves, then tests the condition with the measured ``t_m``. Measured: of the 43 targets
            of the full sweep at e59b25f that ended with every route to a pregrasp blocked, 20 had
            first moved to a pregrasp too late for its state, and stood beside the clutter there
            while it came on. Off by default: the move that came too late also brings the hand
            near the next state's pregrasp, which it then reaches in time (P3-C3-A2 at 5.5 cm/s:
            moved for n = 3, taken at n = 4 with a 0.47 s move; with the setting it stayed, needed
            0.77 s for n = 4 and took n = 5), and on 60 episodes (P1-P3 x C1-C5 x A1-A4 at
            5.5 cm/s) the change set with it on performed 87 of 120 targets with 75 successes,
            where the base in the same run performed 92 with 84.
        same_jaw_axis_deg: a grasp rejected because the object is wider along its jaw than the
            stroke (``GraspDecision.along_jaw``) takes out every grasp of the object whose jaw lies
            within this angle of its own: they close across the same extent (measured: 10 attempts
            of the full sweep at e59b25f rejected 1-14 grasps each this way, one state per grasp,
            and none of them was executed).
    """

    dt_s: float = 1.0
    approach_s: float = 0.5
    first_n: int = 3
    max_lookahead_s: float = 40.0
    max_switch_rad: float = 0.5
    max_blocked_per_state: int = 5
    requeue_blocked: bool = False
    skip_missed_states: bool = True
    time_before_moving: bool = False
    same_jaw_axis_deg: float = 20.0

    def __post_init__(self) -> None:
        if self.dt_s <= 0.0 or self.approach_s < 0.0 or self.first_n < 3:
            raise ValueError("dt_s must be > 0, approach_s >= 0 and first_n >= 3")
        if not 0.0 <= self.same_jaw_axis_deg <= 90.0:
            raise ValueError(f"same_jaw_axis_deg must be within [0, 90] (got {self.same_jaw_axis_deg})")
        if self.max_switch_rad <= 0.0:
            raise ValueError("max_switch_rad must be positive")


@dataclass(frozen=True)
class ClutterMotion:
    """What local detection tells about the clutter.

    Attributes:
        t_2_s: world time at which the leading point was at ``p_2_x_m``.
        p_2_x_m: leading point's position along the motion (x) at ``t_2_s``.
        speed_m_s: estimated belt speed along +x.
        lead_p0_x_m: the same leading point's x in the static plan's ``p_0`` frame.
    """

    t_2_s: float
    p_2_x_m: float
    speed_m_s: float
    lead_p0_x_m: float

    def offset_at(self, t_s: float) -> NDArray[np.float64]:
        """Translation (3,) from the ``p_0`` frame to the clutter's predicted pose at ``t_s``."""
        return np.array([self.p_2_x_m + self.speed_m_s * (t_s - self.t_2_s) - self.lead_p0_x_m, 0.0, 0.0])

    def delayed(self, t_2_new_s: float) -> ClutterMotion:
        """The same motion with ``t_2`` delayed, the position propagated with the speed."""
        return ClutterMotion(
            t_2_new_s,
            self.p_2_x_m + self.speed_m_s * (t_2_new_s - self.t_2_s),
            self.speed_m_s,
            self.lead_p0_x_m,
        )


@dataclass(frozen=True, eq=False)
class FeasibleGrasps:
    """Result of re-checking an object's static grasps at one future position.

    Attributes:
        grasps: the grasps at that position (world frame).
        feasible: mask (n,) of the IK-solvable, collision-free ones.
        q_rad: IK solution (n, 6) per grasp (NaN where infeasible).
    """

    grasps: GraspSet
    feasible: NDArray[np.bool_]
    q_rad: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class GraspDecision:
    """What the robot decided at the pregrasp, just before the approach.

    Attributes:
        T_world_grasp: the grasp to execute (4, 4): the planned one, or corrected by what the wrist
            camera saw; None when the grasp was rejected.
        width_m: its width.
        rejected: why the grasp is not executed (a check against the fresh observation failed), or None.
        along_jaw: the rejection holds for the object's extent along the jaw (wider than the stroke),
            so for every grasp closing along the same axis.
    """

    T_world_grasp: NDArray[np.float64] | None
    width_m: float
    rejected: str | None = None
    along_jaw: bool = False


class MotionModel(Protocol):
    """Where the target will be: the translation from its static plan at ``p_0`` at a future time."""

    @property
    def t_2_s(self) -> float:
        """The time future states are counted from."""
        ...

    def offset_at(self, t_s: float) -> NDArray[np.float64]:
        """Translation (3,) from the ``p_0`` frame to the target's predicted place at ``t_s``."""
        ...


class GraspActions(Protocol):
    """The robot's part of Algorithm 1.

    The paper's execution moves, waits and grasps (:meth:`path_is_clear` always true,
    :meth:`wait_for_object` only waits); the closed loop checks the joint move against the
    clutter's predicted places, looks at the target while waiting, corrects the grasp and checks it
    against what it sees (see ``beltgrasp.pipeline.closed_loop``).
    """

    def joint_positions(self) -> NDArray[np.float64]:
        """Current joint angles (6,)."""
        ...

    @property
    def checks_motions(self) -> bool:
        """Whether :meth:`path_is_clear` really checks the move against the clutter."""
        ...

    def path_is_clear(
        self,
        T_world_grasp: NDArray[np.float64],
        q_grasp_rad: NDArray[np.float64],
        width_m: float,
        t_close_s: float,
    ) -> bool:
        """Whether the move from here to this grasp's pregrasp (the hand opening for ``width_m``),
        and the wait there until the approach that closes at ``t_close_s``, keep clear of the clutter."""
        ...

    def arrival_s(self, T_world_grasp: NDArray[np.float64]) -> float | None:
        """When (world time) the move to this grasp's pregrasp that :meth:`path_is_clear` just found
        would arrive there, or None where that is not known before moving (the paper's execution)."""
        ...

    def wait_for_object(
        self, wait_s: float, T_world_grasp: NDArray[np.float64], width_m: float, t_close_s: float
    ) -> GraspDecision:
        """Wait ``wait_s`` at the pregrasp for the object; the grasp to execute (closing at ``t_close_s``)."""
        ...

    def move_to_pregrasp(
        self, T_world_grasp: NDArray[np.float64], q_grasp_rad: NDArray[np.float64], width_m: float
    ) -> float:
        """Move to the grasp's pregrasp pose (blocking), pre-shaping the hand for ``width_m``.

        Returns the motion time ``t_m``, seconds.
        """
        ...

    def approach_and_grasp(
        self, T_world_grasp: NDArray[np.float64], width_m: float, approach_s: float
    ) -> None:
        """Approach the grasp pose in ``approach_s`` and close the gripper (blocking)."""
        ...

    def give_way(self) -> None:
        """A state ended without a grasp: move out of the clutter's way if the arm stands in it
        (the paper's execution stays where it is)."""
        ...


TOO_LATE = "too_late_to_move"
"""``StateTry.rejected`` of a state passed over before moving (``time_before_moving``)."""


@dataclass
class StateTry:
    """One future state Algorithm 1 looked at.

    ``rejected`` says why a grasp that met the time condition was not executed (the check against
    the fresh observation failed); ``blocked`` counts grasps skipped because the move to their
    pregrasp would hit the clutter.
    """

    n: int
    t_n_s: float
    feasible: int
    t_p_s: float
    t_m_s: float
    t_c_s: float
    accepted: bool
    rejected: str | None = None
    blocked: int = 0


@dataclass
class DynamicAttempt:
    """What Algorithm 1 did for one object.

    Attributes:
        object: the target's name.
        t_2_s: the (possibly delayed) t_2 it started from.
        tries: every future state looked at.
        grasped: whether it approached and closed (the time condition was met).
        n: the future state of the grasp (when grasped).
        t_n_s: its time.
        wait_s: time waited at the pregrasp before the approach.
        t_p_s: total planning time.
        t_m_s: total motion time to pregrasps.
        missed_states: future states passed over because their time had already gone
            (``DynamicPlannerConfig.skip_missed_states``).
        grasp_index: index of the chosen grasp in the object's static grasps.
        T_world_grasp: the executed grasp pose (4, 4).
        reason: why it did not grasp, when it did not.
        protective_stop: what stopped the arm ("time_s", "force_n", "part"), when a protective
            stop ended the attempt on the way to or into the grasp.
    """

    object: str
    t_2_s: float
    tries: list[StateTry] = field(default_factory=list)
    grasped: bool = False
    n: int | None = None
    t_n_s: float | None = None
    wait_s: float = 0.0
    t_p_s: float = 0.0
    t_m_s: float = 0.0
    missed_states: int = 0
    grasp_index: int | None = None
    T_world_grasp: NDArray[np.float64] | None = None
    width_m: float | None = None
    reason: str | None = None
    protective_stop: dict[str, Any] | None = None


def choose_grasp(
    check: FeasibleGrasps, q_current_rad: NDArray[np.float64], max_distance_rad: float = np.inf
) -> int | None:
    """Index of the feasible grasp whose IK solution is nearest ``q_current_rad`` (max-norm), or None.

    None too when even the nearest is further than ``max_distance_rad``.
    """
    idx = np.flatnonzero(check.feasible)
    if idx.size == 0:
        return None
    dist = np.max(np.abs(check.q_rad[idx] - np.asarray(q_current_rad, dtype=float)), axis=1)
    best = int(np.argmin(dist))
    if dist[best] > max_distance_rad:
        return None
    return int(idx[best])


def future_states(t_2_s: float, config: DynamicPlannerConfig) -> Iterator[tuple[int, float]]:
    """Algorithm 1's future states in order: ``(n, t_n)`` with ``t_n = t_2 + (n − 2)·Δt``, from
    ``first_n`` while ``t_n − t_2`` stays within ``max_lookahead_s``."""
    n = config.first_n
    while (n - 2) * config.dt_s <= config.max_lookahead_s:
        yield n, t_2_s + (n - 2) * config.dt_s
        n += 1


def same_jaw_axis(grasps: GraspSet, index: int, max_angle_deg: float) -> set[int]:
    """The grasps whose jaw (the TCP's y axis) lies within ``max_angle_deg`` of grasp ``index``'s,
    either way round (a jaw's two directions close across the same extent)."""
    jaws = grasps.jaw_axes
    cos = np.abs(jaws @ jaws[index])
    return {int(i) for i in np.flatnonzero(cos >= np.cos(np.radians(max_angle_deg)) - 1e-12)}


def _nearest_untried(
    check: FeasibleGrasps,
    feasible: NDArray[np.bool_],
    blocked_before: set[int],
    q_current_rad: NDArray[np.float64],
    max_distance_rad: float,
) -> int | None:
    """The nearest feasible grasp not blocked at an earlier state; else the nearest feasible one."""
    fresh = feasible.copy()
    fresh[[i for i in blocked_before if i < len(fresh)]] = False
    for mask in (fresh, feasible):
        best = choose_grasp(FeasibleGrasps(check.grasps, mask, check.q_rad), q_current_rad, max_distance_rad)
        if best is not None:
            return best
    return None


def grasp_moving_object(
    name: str,
    motion: MotionModel,
    check_at: Callable[[NDArray[np.float64], NDArray[np.float64]], FeasibleGrasps],
    robot: GraspActions,
    clock: Clock,
    config: DynamicPlannerConfig | None = None,
    excluded: set[int] | None = None,
) -> DynamicAttempt:
    """Run Algorithm 1 for one object.

    Args:
        name: the object's name (for the record).
        motion: the target's motion: the clutter's from local detection (``t_2`` delayed for later
            objects), or the target's own track.
        check_at: ``check_at(offset_m, q_ref_rad)`` re-checks the object's static grasps with the
            clutter translated by ``offset_m`` (3,) from ``p_0``.
        robot: moves and grasps.
        clock: the world clock (planning is charged under ``clock.compute``).
        config: Algorithm 1's settings.
        excluded: indices of grasps not to take (e.g. one that just missed).

    Returns:
        The attempt; ``grasped`` is False with a ``reason`` when no future state met the time condition
        within ``max_lookahead_s``.
    """
    cfg = config or DynamicPlannerConfig()
    attempt = DynamicAttempt(object=name, t_2_s=motion.t_2_s)
    try:
        return _algorithm_1(attempt, motion, check_at, robot, clock, cfg, set(excluded or ()))
    except ArmStoppedError as exc:
        # The arm hit something hard enough to stop (on the way to a pregrasp or into the grasp):
        # the attempt ends here, the caller recovers the arm.
        log.warning("%s: %s", name, exc)
        attempt.reason = f"protective_stop: {exc}"
        attempt.protective_stop = dict(exc.details)
        return attempt


def _algorithm_1(
    attempt: DynamicAttempt,
    motion: MotionModel,
    check_at: Callable[[NDArray[np.float64], NDArray[np.float64]], FeasibleGrasps],
    robot: GraspActions,
    clock: Clock,
    cfg: DynamicPlannerConfig,
    excluded: set[int],
) -> DynamicAttempt:
    # Grasps whose move was blocked at an earlier state go to the back of the queue: the next
    # state's nearest grasps are mostly the same ones, and each state checks only a few.
    blocked_before: set[int] = set()
    for n, t_n in future_states(motion.t_2_s, cfg):
        if cfg.skip_missed_states and clock.now_s() - motion.t_2_s + cfg.approach_s >= (n - 2) * cfg.dt_s:
            attempt.missed_states += 1
            continue
        offset = motion.offset_at(t_n)
        start = clock.now_s()
        blocked = 0
        with clock.compute("dynamic_planning"):
            check = check_at(offset, robot.joint_positions())
            feasible = check.feasible.copy()
            feasible[[i for i in excluded if i < len(feasible)]] = False
            # Beside the clutter (after a first pregrasp move) only small moves are safe, unless the
            # robot checks each move against the clutter itself.
            limit = cfg.max_switch_rad if attempt.t_m_s > 0.0 and not robot.checks_motions else np.inf
            queue = blocked_before if cfg.requeue_blocked else set()
            best = _nearest_untried(check, feasible, queue, robot.joint_positions(), limit)
            while best is not None and not robot.path_is_clear(
                check.grasps.T_frame_grasp[best], check.q_rad[best], float(check.grasps.width_m[best]), t_n
            ):
                feasible[best] = False
                blocked_before.add(best)
                blocked += 1
                if blocked >= cfg.max_blocked_per_state:
                    best = None
                    break
                best = _nearest_untried(check, feasible, queue, robot.joint_positions(), limit)
        t_p = clock.now_s() - start
        attempt.t_p_s += t_p
        t_m = 0.0
        accepted = False
        rejected: str | None = None
        arrival = robot.arrival_s(check.grasps.T_frame_grasp[best]) if best is not None else None
        if (
            cfg.time_before_moving
            and arrival is not None
            and arrival - motion.t_2_s + cfg.approach_s >= (n - 2) * cfg.dt_s
        ):
            # It would arrive too late for this state: stay, and plan the next one from here.
            attempt.tries.append(
                StateTry(
                    n, t_n, int(feasible.sum()), t_p, 0.0, arrival - motion.t_2_s, False, TOO_LATE, blocked
                )
            )
            continue
        if best is not None:
            t_m = robot.move_to_pregrasp(
                check.grasps.T_frame_grasp[best], check.q_rad[best], float(check.grasps.width_m[best])
            )
            attempt.t_m_s += t_m
        t_c = clock.now_s() - motion.t_2_s
        if best is not None and t_c + cfg.approach_s < (n - 2) * cfg.dt_s:
            wait = (n - 2) * cfg.dt_s - (t_c + cfg.approach_s)
            decision = robot.wait_for_object(
                wait, check.grasps.T_frame_grasp[best], float(check.grasps.width_m[best]), t_n
            )
            attempt.wait_s += wait
            if decision.T_world_grasp is None:
                rejected = decision.rejected or "rejected"
                excluded.add(best)
                if decision.along_jaw:
                    excluded.update(same_jaw_axis(check.grasps, best, cfg.same_jaw_axis_deg))
            else:
                accepted = True
                robot.approach_and_grasp(decision.T_world_grasp, decision.width_m, cfg.approach_s)
                attempt.grasped = True
                attempt.n = n
                attempt.t_n_s = t_n
                attempt.grasp_index = best
                attempt.T_world_grasp = decision.T_world_grasp
                attempt.width_m = decision.width_m
        attempt.tries.append(
            StateTry(n, t_n, int(feasible.sum()), t_p, t_m, t_c, accepted, rejected, blocked)
        )
        if accepted:
            return attempt
        if best is not None or blocked:
            # Left beside the clutter (the time condition failed, the grasp was rejected, or every
            # move was blocked from where it stands): the belt brings the objects on towards it.
            robot.give_way()
    attempt.reason = "no_feasible_grasp_before_belt_end"
    log.info("%s: no future state within %.0f s met the time condition", attempt.object, cfg.max_lookahead_s)
    return attempt
