"""A steep grasp's pregrasp backs off as far as the clutter's top asks, or less where that is out of
reach on the grasp's IK branch (``ClosedLoopActions.pregrasp_ik``).

The twin's arm and the real kinematics; the tracks are a stand-in that gives the clutter's top.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from beltgrasp.geometry.se3 import make_transform
from beltgrasp.pipeline.closed_loop import ClosedLoopActions
from beltgrasp.pipeline.config import PipelineConfig

SPEED_M_S = 0.055
# Tilted 68° from the vertical, over the belt towards the base: backing off goes out, away from it.
APPROACH = np.array([0.0, -0.93, -0.37]) / np.linalg.norm([0.0, -0.93, -0.37])
R_TILTED = np.column_stack([[1.0, 0.0, 0.0], np.cross(APPROACH, [1.0, 0.0, 0.0]), APPROACH])


FALLBACK = PipelineConfig(
    closed_loop=dataclasses.replace(PipelineConfig().closed_loop, backoff_fallback=True)
)


class TallClutter:
    """Stands in for the tracks (``TrackedClutter``): only the clutter's top, 30 cm up, which asks a
    grasp at 9 cm for the longest back-off. The back-off's fallback is on."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.config = FALLBACK
        self.speed_m_s = SPEED_M_S

    def clutter_top_z_m(self, t_s: float) -> float:
        return 0.30

    def object_points_at(self, name: str, t_s: float) -> np.ndarray:
        """The target, a 12 cm (across the belt) box whose near face is at y = 0.44, moving along x."""
        g = np.arange(0.0, 1.0 + 1e-9, 0.1)
        X, Y, Z = np.meshgrid(0.1 * g - 0.05 + SPEED_M_S * t_s, 0.44 + 0.12 * g, 0.15 * g)
        return np.c_[X.ravel(), Y.ravel(), Z.ravel()]


@pytest.fixture(scope="module")
def actions(twin_world: Any) -> ClosedLoopActions:
    return ClosedLoopActions(TallClutter(twin_world), "target")  # type: ignore[arg-type]


def _grasp(actions: ClosedLoopActions, y_m: float) -> tuple[np.ndarray, np.ndarray]:
    T = make_transform(R_TILTED, [0.0, y_m, 0.09])
    q = actions.kin.ik_nearest(T, actions.joint_positions())
    assert q is not None, "the grasp itself must be in reach"
    return T, q


def _backoff_of(T_grasp: np.ndarray, T_pre: np.ndarray) -> float:
    """How far back along the approach the pregrasp is (the belt's upstream shift taken out)."""
    d = T_grasp[:3, 3] - T_pre[:3, 3]
    d[0] -= SPEED_M_S * PipelineConfig().dynamic.approach_s
    return float(d @ T_grasp[:3, 2])


def test_without_the_fallback_only_the_full_back_off(actions: ClosedLoopActions) -> None:
    T, q = _grasp(actions, 0.44)
    actions.cfg = PipelineConfig()
    try:
        (only,) = list(actions.pregrasp_candidates(T))
        assert _backoff_of(T, only) == pytest.approx(actions.backoff_m(T), abs=1e-9)
        assert actions.pregrasp_ik(T, q) is None  # the full back-off is out of reach there
    finally:
        actions.cfg = FALLBACK


def test_the_full_back_off_where_it_is_in_reach(actions: ClosedLoopActions) -> None:
    T, q = _grasp(actions, 0.30)
    full = actions.backoff_m(T)
    assert full == pytest.approx(PipelineConfig().closed_loop.max_backoff_m)
    found = actions.pregrasp_ik(T, q)
    assert found is not None
    T_pre, q_pre = found
    assert _backoff_of(T, T_pre) == pytest.approx(full, abs=1e-9)
    np.testing.assert_allclose(actions.kin.tcp_pose(q_pre), T_pre, atol=1e-6)


def test_a_shorter_back_off_where_the_full_one_is_out_of_reach(actions: ClosedLoopActions) -> None:
    T, q = _grasp(actions, 0.44)
    cfg = PipelineConfig()
    T_full = actions.pregrasp_of(T)
    assert actions.kin.ik_nearest(T_full, q) is None, "the premise: the full back-off is out of reach"
    found = actions.pregrasp_ik(T, q)
    assert found is not None
    T_pre, q_pre = found
    back = _backoff_of(T, T_pre)
    # The longest candidate in reach, no shorter than the planner's.
    assert cfg.static.pregrasp_distance_m - 1e-9 <= back < cfg.closed_loop.max_backoff_m - 0.04
    # The candidates, longest first, at most backoff_step_m apart: every one before it is out of reach.
    backs = [_backoff_of(T, c) for c in actions.pregrasp_candidates(T)]
    assert backs[0] == pytest.approx(cfg.closed_loop.max_backoff_m) and backs[-1] == pytest.approx(0.08)
    assert np.all(-np.diff(backs) <= cfg.closed_loop.backoff_step_m + 1e-9)
    earlier = [c for c, b in zip(actions.pregrasp_candidates(T), backs, strict=True) if b > back + 1e-9]
    assert earlier and all(actions.kin.ik_nearest(c, q) is None for c in earlier)
    assert float(np.max(np.abs(q_pre - q))) <= cfg.execution.max_approach_turn_rad
    np.testing.assert_allclose(actions.kin.tcp_pose(q_pre), T_pre, atol=1e-6)


def test_none_where_even_the_planners_back_off_is_out_of_reach(actions: ClosedLoopActions) -> None:
    T, q = _grasp(actions, 0.54)
    assert actions.pregrasp_ik(T, q) is None


def test_a_side_grasps_hand_waits_out_of_the_targets_lane_when_asked(actions: ClosedLoopActions) -> None:
    import dataclasses

    # From the base's side across the belt (+y), level, the TCP 4 cm into the box at mid-height.
    R_side = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    T = make_transform(R_side, [0.0, 0.48, 0.075])
    cfg = FALLBACK
    assert actions.backoff_m(T) == pytest.approx(cfg.static.pregrasp_distance_m)  # off by default
    on = dataclasses.replace(cfg, closed_loop=dataclasses.replace(cfg.closed_loop, side_clear_of_target=True))
    actions.cfg = on
    try:
        back = actions.backoff_m(T)
        tip_y = 0.48 + actions.world.gripper.spec.fingertip_z_m - back
        # The fingertips wait hover_clearance_m short of the near face (y = 0.44).
        assert tip_y == pytest.approx(0.44 - on.closed_loop.hover_clearance_m, abs=1e-9)
        assert back > cfg.static.pregrasp_distance_m
        # Along the belt (the target rides into or away from it) the planner's back-off stays.
        R_along = np.column_stack([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
        assert actions.backoff_m(make_transform(R_along, [0.0, 0.5, 0.075])) == pytest.approx(
            cfg.static.pregrasp_distance_m
        )
    finally:
        actions.cfg = cfg
