"""Algorithm 1 on a scripted clock: the time condition, the wait, later objects, no feasible grasp."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import pytest

from beltgrasp.grasping.dynamic_planner import (
    ClutterMotion,
    DynamicPlannerConfig,
    FeasibleGrasps,
    GraspDecision,
    choose_grasp,
    grasp_moving_object,
)
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.interfaces import Clock, TimelineEntry


class ScriptedClock:
    """World time that advances only by scripted planning charges, waits and motions."""

    def __init__(self, t0_s: float, planning_s: float) -> None:
        self.t = t0_s
        self.planning_s = planning_s
        self.entries: list[TimelineEntry] = []

    def now_s(self) -> float:
        return self.t

    @contextmanager
    def compute(self, stage: str) -> Iterator[None]:
        yield
        self.entries.append(TimelineEntry(stage, self.t, self.planning_s, "compute"))
        self.t += self.planning_s

    def charge_latency(self, stage: str, seconds: float) -> None:
        self.t += seconds

    def measure(self) -> float:
        return self.t

    def wait(self, seconds: float, stage: str = "wait") -> None:
        if seconds > 0:
            self.entries.append(TimelineEntry(stage, self.t, seconds, "wait"))
            self.t += seconds

    def wait_until(self, time_s: float, stage: str = "wait") -> None:
        self.wait(time_s - self.t, stage)

    def record(self, stage: str, start_s: float, duration_s: float, kind: str) -> None:
        self.entries.append(TimelineEntry(stage, start_s, duration_s, kind))

    @property
    def timeline(self) -> list[TimelineEntry]:
        return list(self.entries)


class ScriptedRobot:
    """Motions that take scripted times on the scripted clock."""

    def __init__(
        self,
        clock: ScriptedClock,
        motion_times_s: list[float],
        reject: int = 0,
        blocked_x_m: tuple[float, ...] = (),
        reject_as: str = "jaw_off_target",
        along_jaw: bool = False,
    ) -> None:
        self.clock = clock
        self.motion_times_s = list(motion_times_s)
        self.q = np.zeros(6)
        self.grasped_at_s: float | None = None
        self.approach_started_s: float | None = None
        self.reject = reject  # the first ``reject`` grasps seen at the pregrasp are rejected
        self.reject_as, self.along_jaw = reject_as, along_jaw  # ... for this reason
        self.blocked_x_m = blocked_x_m  # grasps (by x) whose pregrasp move would hit the clutter
        self.waited: list[float] = []
        self.knows_arrival = False
        self.gave_way = 0

    def joint_positions(self) -> np.ndarray:
        return self.q

    checks_motions = False

    def path_is_clear(
        self, T_world_grasp: np.ndarray, q_grasp_rad: np.ndarray, width_m: float, t_close_s: float
    ) -> bool:
        return not any(abs(T_world_grasp[0, 3] - x) < 1e-9 for x in self.blocked_x_m)

    def arrival_s(self, T_world_grasp: np.ndarray) -> float | None:
        if self.knows_arrival:  # the next scripted motion, from now
            return self.clock.t + self.motion_times_s[0]
        return None

    def wait_for_object(
        self, wait_s: float, T_world_grasp: np.ndarray, width_m: float, t_close_s: float
    ) -> GraspDecision:
        self.clock.wait(wait_s, "wait_for_object")
        self.waited.append(wait_s)
        if self.reject > 0:
            self.reject -= 1
            return GraspDecision(None, width_m, self.reject_as, along_jaw=self.along_jaw)
        return GraspDecision(T_world_grasp, width_m)

    def move_to_pregrasp(self, T_world_grasp: np.ndarray, q_grasp_rad: np.ndarray, width_m: float) -> float:
        t = self.motion_times_s.pop(0) if len(self.motion_times_s) > 1 else self.motion_times_s[0]
        self.clock.t += t
        self.q = q_grasp_rad.copy()
        return t

    def give_way(self) -> None:
        self.gave_way += 1

    def approach_and_grasp(self, T_world_grasp: np.ndarray, width_m: float, approach_s: float) -> None:
        self.approach_started_s = self.clock.t
        self.clock.t += approach_s
        self.grasped_at_s = self.clock.t


def _grasps(n: int, feasible: bool = True) -> FeasibleGrasps:
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 3] = np.arange(n) * 0.01
    g = GraspSet(T, np.full(n, 0.06), np.zeros((n, 2, 3)), np.zeros((n, 2, 3)), np.ones(n), "world")
    q = np.tile(np.linspace(0.0, 1.0, n)[:, None], (1, 6))
    return FeasibleGrasps(g, np.full(n, feasible), q)


def test_clock_protocol_is_satisfied() -> None:
    assert isinstance(ScriptedClock(0.0, 0.0), Clock)


def test_time_condition_met_at_first_state_waits_the_difference() -> None:
    clock = ScriptedClock(t0_s=10.0, planning_s=0.1)
    robot = ScriptedRobot(clock, [0.3])
    motion = ClutterMotion(t_2_s=10.0, p_2_x_m=-0.4, speed_m_s=0.055, lead_p0_x_m=0.05)
    offsets = []

    def check_at(offset: np.ndarray, q_ref: np.ndarray) -> FeasibleGrasps:
        offsets.append(offset.copy())
        return _grasps(3)

    a = grasp_moving_object("o1", motion, check_at, robot, clock, DynamicPlannerConfig())
    # t_c = t_p + t_m = 0.4; t_c + t_a = 0.9 < (3 - 2)·1 s: wait 0.1 s, approach, grasp at t_3 = t_2 + 1.
    assert a.grasped and a.n == 3
    assert a.wait_s == pytest.approx(0.1)
    assert robot.grasped_at_s == pytest.approx(11.0)
    assert a.t_p_s == pytest.approx(0.1) and a.t_m_s == pytest.approx(0.3)
    # p_3 = p_2 + v·Δt, translated from p_0 (where the leading point is at 0.05).
    np.testing.assert_allclose(offsets[0], [-0.4 + 0.055 - 0.05, 0.0, 0.0])


def test_time_condition_missed_goes_on_to_later_states() -> None:
    clock = ScriptedClock(t0_s=0.0, planning_s=0.1)
    robot = ScriptedRobot(clock, [1.2, 0.2, 0.2])
    motion = ClutterMotion(0.0, 0.0, 0.1, 0.0)
    a = grasp_moving_object("o1", motion, lambda o, q: _grasps(2), robot, clock)
    # n=3: t_c = 1.3, 1.8 ≥ 1. n=4: t_c = 1.6, 2.1 ≥ 2. n=5: t_c = 1.9, 2.4 < 3: wait 0.6.
    assert [s.accepted for s in a.tries] == [False, False, True]
    assert [s.t_c_s for s in a.tries] == pytest.approx([1.3, 1.6, 1.9])
    assert a.n == 5 and a.wait_s == pytest.approx(0.6)
    assert robot.grasped_at_s == pytest.approx(3.0)


@pytest.mark.parametrize("before_moving", [True, False])
def test_a_state_the_move_would_arrive_too_late_for_is_passed_over_without_moving(
    before_moving: bool,
) -> None:
    clock = ScriptedClock(t0_s=0.0, planning_s=0.1)
    robot = ScriptedRobot(clock, [1.2, 0.2])
    robot.knows_arrival = True  # as the closed loop's checked route does
    motion = ClutterMotion(0.0, 0.0, 0.1, 0.0)
    cfg = DynamicPlannerConfig(time_before_moving=before_moving)
    a = grasp_moving_object("o1", motion, lambda o, q: _grasps(2), robot, clock, cfg)
    if before_moving:
        # n=3: it would arrive at 1.3, 1.8 >= 1: it stays. n=4: from 0.2 it arrives at 1.4, 1.9 < 2.
        assert [(s.accepted, s.rejected, s.t_m_s) for s in a.tries] == [
            (False, "too_late_to_move", 0.0),
            (True, None, pytest.approx(1.2)),
        ]
        assert a.n == 4 and a.t_m_s == pytest.approx(1.2)
    else:
        # The paper's loop: it moves for n=3 (1.2 s), misses it, and is taken at n=5.
        assert [s.accepted for s in a.tries] == [False, False, True] and a.n == 5


@pytest.mark.parametrize("skip", [True, False])
def test_states_whose_time_is_gone_before_planning_are_passed_over(skip: bool) -> None:
    """``t_2`` came while the program still planned: Algorithm 1 starts 1.7 s after it, so n = 3
    (t_2 + 1 s) is gone, and n = 4 cannot hold even with no planning or motion (1.7 + 0.5 >= 2)."""
    clock = ScriptedClock(t0_s=11.7, planning_s=0.1)
    robot = ScriptedRobot(clock, [0.3])
    motion = ClutterMotion(t_2_s=10.0, p_2_x_m=0.0, speed_m_s=0.33, lead_p0_x_m=0.0)
    cfg = DynamicPlannerConfig(skip_missed_states=skip)
    a = grasp_moving_object("o1", motion, lambda o, q: _grasps(2), robot, clock, cfg)
    assert a.grasped
    if skip:
        # Planned and moved for n = 5 alone: t_c = 1.7 + 0.1 + 0.3 = 2.1, wait 3 - 2.6 = 0.4 s.
        assert [s.n for s in a.tries] == [5] and a.missed_states == 2
        assert a.t_m_s == pytest.approx(0.3) and a.wait_s == pytest.approx(0.4)
        assert robot.grasped_at_s == pytest.approx(13.0) and robot.gave_way == 0
    else:
        # Each hopeless state still costs a planning and a move (0.4 s): n = 5 is missed too
        # (t_c 2.9 + 0.5 >= 3), and the grasp comes a state later, at t_2 + 4 s.
        assert [s.n for s in a.tries] == [3, 4, 5, 6] and a.missed_states == 0
        assert robot.grasped_at_s == pytest.approx(14.0) and robot.gave_way == 3


def test_later_object_starts_from_delayed_t2_with_propagated_position() -> None:
    motion = ClutterMotion(t_2_s=5.0, p_2_x_m=-0.3, speed_m_s=0.11, lead_p0_x_m=0.0)
    later = motion.delayed(12.0)
    assert later.t_2_s == 12.0
    assert later.p_2_x_m == pytest.approx(-0.3 + 0.11 * 7.0)
    # The prediction of any future time is the same from either: the clutter's motion is unchanged.
    np.testing.assert_allclose(later.offset_at(14.0), motion.offset_at(14.0))
    clock = ScriptedClock(t0_s=12.0, planning_s=0.05)
    robot = ScriptedRobot(clock, [0.4])
    a = grasp_moving_object("o2", later, lambda o, q: _grasps(1), robot, clock)
    assert a.t_2_s == 12.0 and a.grasped and robot.grasped_at_s == pytest.approx(13.0)


def test_no_feasible_grasp_ever_ends_cleanly() -> None:
    clock = ScriptedClock(t0_s=0.0, planning_s=0.01)
    robot = ScriptedRobot(clock, [0.5])
    cfg = DynamicPlannerConfig(max_lookahead_s=10.0)
    a = grasp_moving_object(
        "o1", ClutterMotion(0.0, 0.0, 0.1, 0.0), lambda o, q: _grasps(4, False), robot, clock, cfg
    )
    assert not a.grasped and a.reason == "no_feasible_grasp_before_belt_end"
    assert len(a.tries) == 10 and robot.grasped_at_s is None
    assert a.t_m_s == 0.0


def test_chooses_the_feasible_grasp_nearest_the_current_configuration() -> None:
    check = _grasps(5)
    check.feasible[[0, 4]] = False
    assert choose_grasp(check, np.full(6, 0.9)) == 3
    assert choose_grasp(check, np.zeros(6)) == 1
    check.feasible[:] = False
    assert choose_grasp(check, np.zeros(6)) is None
    check.feasible[:] = True
    assert choose_grasp(check, np.full(6, 2.0), max_distance_rad=0.5) is None  # nearest is 1 rad away
    assert choose_grasp(check, np.full(6, 1.2), max_distance_rad=0.5) == 4


def test_no_big_swing_once_beside_the_clutter() -> None:
    """After a first pregrasp, a state whose only grasp needs a large joint swing is skipped without
    moving; the robot takes a later state whose grasp is near where it waits."""
    clock = ScriptedClock(t0_s=0.0, planning_s=0.1)
    robot = ScriptedRobot(clock, [1.2, 0.2])

    def check_at(offset: np.ndarray, q: np.ndarray) -> FeasibleGrasps:
        near = _grasps(1)
        near.q_rad[:] = 0.3  # the grasp first moved to
        if offset[0] < 0.15:
            return near
        if offset[0] < 0.25:  # n = 4: the only feasible grasp is on another branch
            far = _grasps(1)
            far.q_rad[:] = 2.5
            return far
        return near  # n = 5 onwards

    a = grasp_moving_object("o1", ClutterMotion(0.0, 0.0, 0.1, 0.0), check_at, robot, clock)
    assert [s.n for s in a.tries] == [3, 4, 5]
    assert [s.t_m_s for s in a.tries] == pytest.approx([1.2, 0.0, 0.2])
    assert a.grasped and a.n == 5
    assert np.allclose(robot.q, 0.3)


def test_a_grasp_rejected_at_the_pregrasp_is_not_executed_and_the_next_state_is_tried() -> None:
    clock = ScriptedClock(t0_s=10.0, planning_s=0.05)
    robot = ScriptedRobot(clock, [0.3], reject=1)
    motion = ClutterMotion(t_2_s=10.0, p_2_x_m=-0.4, speed_m_s=0.055, lead_p0_x_m=0.05)
    grasps = _grasps(3)
    attempt = grasp_moving_object("obj", motion, lambda _o, _q: grasps, robot, clock, DynamicPlannerConfig())
    assert attempt.grasped and attempt.n == 4  # n = 3 rejected at the pregrasp, n = 4 executed
    first, second = attempt.tries
    assert first.rejected == "jaw_off_target" and not first.accepted
    assert second.accepted and second.rejected is None
    assert attempt.grasp_index != 0  # the rejected grasp (the nearest at n = 3) is not taken again
    assert len(robot.waited) == 2


def _too_wide_robot(clock: ScriptedClock) -> ScriptedRobot:
    """Rejects its first grasp as the object being wider along the jaw than the stroke; checks its
    moves (as the closed loop does), so a far grasp may be taken next."""
    robot = ScriptedRobot(clock, [0.3], reject=1, reject_as="wider_than_the_stroke", along_jaw=True)
    robot.checks_motions = True
    return robot


def test_a_grasp_too_wide_along_its_jaw_takes_out_every_grasp_closing_along_that_axis() -> None:
    clock = ScriptedClock(t0_s=10.0, planning_s=0.05)
    robot = _too_wide_robot(clock)
    motion = ClutterMotion(t_2_s=10.0, p_2_x_m=-0.4, speed_m_s=0.055, lead_p0_x_m=0.05)
    grasps = _grasps(5)
    # Jaws: 0 and 1 along +y, 2 along -y (the same axis), 3 at 15° from y, 4 along x. 0 is the nearest.
    for i, deg in enumerate((0.0, 0.0, 180.0, 15.0, 90.0)):
        a = np.radians(deg)
        grasps.grasps.T_frame_grasp[i, :3, :3] = [
            [np.cos(a), -np.sin(a), 0],
            [np.sin(a), np.cos(a), 0],
            [0, 0, 1],
        ]
    attempt = grasp_moving_object("obj", motion, lambda _o, _q: grasps, robot, clock, DynamicPlannerConfig())
    assert attempt.grasped and attempt.n == 4 and len(attempt.tries) == 2
    assert attempt.tries[0].rejected == "wider_than_the_stroke"
    assert attempt.grasp_index == 4  # the only one not closing across the too-wide extent
    # At 10°, the grasp at 15° would stay.
    narrow = DynamicPlannerConfig(same_jaw_axis_deg=10.0)
    robot = _too_wide_robot(ScriptedClock(t0_s=10.0, planning_s=0.05))
    again = grasp_moving_object("obj", motion, lambda _o, _q: grasps, robot, robot.clock, narrow)
    assert again.grasped and again.grasp_index == 3


def test_a_grasp_whose_pregrasp_move_is_blocked_gives_way_to_the_next_nearest() -> None:
    clock = ScriptedClock(t0_s=10.0, planning_s=0.05)
    robot = ScriptedRobot(clock, [0.3], blocked_x_m=(0.0,))  # grasp 0 (nearest q = 0) is blocked
    motion = ClutterMotion(t_2_s=10.0, p_2_x_m=-0.4, speed_m_s=0.055, lead_p0_x_m=0.05)
    grasps = _grasps(3)
    attempt = grasp_moving_object("obj", motion, lambda _o, _q: grasps, robot, clock, DynamicPlannerConfig())
    assert attempt.grasped and attempt.grasp_index == 1
    assert attempt.tries[0].blocked == 1
    robot_all = ScriptedRobot(ScriptedClock(10.0, 0.05), [0.3], blocked_x_m=(0.0, 0.01, 0.02))
    none = grasp_moving_object(
        "obj",
        motion,
        lambda _o, _q: grasps,
        robot_all,
        robot_all.clock,
        DynamicPlannerConfig(max_lookahead_s=3.0),
    )
    assert not none.grasped and none.reason == "no_feasible_grasp_before_belt_end"
    assert all(t.blocked == 3 and t.feasible == 0 for t in none.tries)


def test_grasps_blocked_at_an_earlier_state_are_tried_after_the_fresh_ones() -> None:
    # The three nearest grasps are always blocked, and each state checks at most two: without the
    # queue, every state would check grasps 0 and 1 and the attempt would never grasp.
    clock = ScriptedClock(t0_s=10.0, planning_s=0.05)
    robot = ScriptedRobot(clock, [0.3], blocked_x_m=(0.0, 0.01, 0.02))
    checked: list[int] = []
    clear = robot.path_is_clear

    def recording(T: np.ndarray, q: np.ndarray, width_m: float, t_close_s: float) -> bool:
        checked.append(round(float(T[0, 3]) / 0.01))
        return clear(T, q, width_m, t_close_s)

    robot.path_is_clear = recording  # type: ignore[method-assign]
    motion = ClutterMotion(t_2_s=10.0, p_2_x_m=-0.4, speed_m_s=0.055, lead_p0_x_m=0.05)
    grasps = _grasps(8)
    attempt = grasp_moving_object(
        "obj",
        motion,
        lambda _o, _q: grasps,
        robot,
        clock,
        DynamicPlannerConfig(max_blocked_per_state=2, requeue_blocked=True),
    )
    assert attempt.grasped and attempt.grasp_index == 3
    assert checked == [0, 1, 2, 3]
    assert [t.blocked for t in attempt.tries] == [2, 1]
