"""The scan before a target is taken: is any grasp feasible at any of Algorithm 1's future states?"""

from __future__ import annotations

import numpy as np

from beltgrasp.grasping.dynamic_planner import ClutterMotion, DynamicPlannerConfig, FeasibleGrasps
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.pipeline.cycle import feasible_somewhere
from beltgrasp.world.clock import ClockConfig, WorldClock

MOTION = ClutterMotion(t_2_s=10.0, p_2_x_m=-0.4, speed_m_s=0.055, lead_p0_x_m=0.05)
CFG = DynamicPlannerConfig(max_lookahead_s=12.0)


def _frozen_clock() -> WorldClock:
    t = [10.0]
    return WorldClock(
        lambda: t[0], lambda dt: t.__setitem__(0, t[0] + dt), ClockConfig(compute_time_scale=0.0)
    )


def _check_feasible_beyond(x_m: float, seen: list[float]):
    """check_at whose one grasp is feasible once the clutter is ``x_m`` or more beyond ``p_0``."""
    grasps = GraspSet(
        np.eye(4)[None], np.full(1, 0.06), np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), np.ones(1), "world"
    )

    def check_at(offset: np.ndarray, q_ref: np.ndarray) -> FeasibleGrasps:
        seen.append(float(offset[0]))
        return FeasibleGrasps(grasps, np.array([offset[0] >= x_m]), np.zeros((1, 6)))

    return check_at


def test_a_grasp_feasible_at_a_late_state_is_found_and_the_scan_stops_there() -> None:
    seen: list[float] = []
    # The clutter's offset at state n is p_2 + v (n - 2) dt - lead: -0.45 + 0.055 (n - 2).
    assert feasible_somewhere(MOTION, _check_feasible_beyond(-0.1, seen), np.zeros(6), _frozen_clock(), CFG)
    expected = [MOTION.offset_at(MOTION.t_2_s + (n - 2) * CFG.dt_s)[0] for n in range(3, 10)]
    np.testing.assert_allclose(seen, expected)  # states 3..9: the 9th, at -0.065, is the first
    assert seen[-1] >= -0.1 > seen[-2]


def test_an_object_feasible_at_no_state_is_told_after_every_state_was_checked() -> None:
    seen: list[float] = []
    assert not feasible_somewhere(
        MOTION, _check_feasible_beyond(5.0, seen), np.zeros(6), _frozen_clock(), CFG
    )
    # The states Algorithm 1 steps through: n = 3 .. while (n - 2) dt <= max_lookahead_s.
    assert len(seen) == int(CFG.max_lookahead_s / CFG.dt_s)
