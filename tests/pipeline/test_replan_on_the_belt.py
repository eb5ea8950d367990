"""An object planned as if an earlier one had left the belt is planned again when that one is still
there (``cycle.planned_against_the_belt``), and Algorithm 1's passed-over objects say why.

The twin's clock, gripper and cell, the real kinematics and the static planner; the clutter is two
hand-built boxes with top-down grasps.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.static_planner import plan_static
from beltgrasp.grasping.static_types import PlanningObject, StaticPlannerConfig
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.cycle import planned_against_the_belt
from beltgrasp.pipeline.stages import kinematics_for

X0 = -1.2  # the clutter as seen, upstream; the planner moves it to p_0
SIZE = (0.06, 0.05, 0.10)


def _box_points(x: float, y: float) -> np.ndarray:
    """Points 4 mm apart on the top and sides of a 6 x 5 x 10 cm box on the belt."""
    sx, sy, sz = SIZE
    g = np.arange(0.0, 1.0 + 1e-9, 0.004 / min(sx, sy))
    X, Y, Z = np.meshgrid((g - 0.5) * sx, (g - 0.5) * sy, np.arange(0.0, sz + 1e-9, 0.004))
    pts = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    on_face = (
        (np.abs(pts[:, 0]) >= sx / 2 - 1e-9) | (np.abs(pts[:, 1]) >= sy / 2 - 1e-9) | (pts[:, 2] >= sz - 1e-9)
    )
    return pts[on_face] + [x, y, 0.0]


def _topdown(x: float, y: float, yaw_rad: float) -> GraspSet:
    """A grasp from above 2 cm under the top, the jaw at ``yaw_rad`` from +y, across the box."""
    jaw = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    z = np.array([0.0, 0.0, -1.0])
    T = np.eye(4)
    T[:3, :3] = np.c_[np.cross(jaw, z), jaw, z]
    T[:3, 3] = [x, y, SIZE[2] - 0.02]
    half = min(SIZE[1] / 2 / max(abs(jaw[1]), 1e-12), SIZE[0] / 2 / max(abs(jaw[0]), 1e-12))
    c = T[:3, 3]
    contacts = np.array([[c + jaw * half, c - jaw * half]])
    return GraspSet(T[None], np.array([2 * half]), contacts, np.array([[jaw, -jaw]]), np.ones(1), "world")


@pytest.fixture(scope="module")
def world(twin_world: Any) -> Any:
    return twin_world


def test_a_later_object_is_planned_again_against_an_earlier_one_left_on_the_belt(world: Any) -> None:
    # a is planned first (more grasps). b, 8 cm downstream, has one grasp whose jaw along x cuts a,
    # and one along y clear of it: planned after a (a assumed gone), b keeps both.
    a = PlanningObject(
        "a",
        _box_points(X0, 0.5),
        GraspSet.concatenated([_topdown(X0, 0.5, 0.0), _topdown(X0, 0.5, 0.17)]),
        0.9,
        0.8,
    )
    b = PlanningObject(
        "b",
        _box_points(X0 + 0.08, 0.5),
        GraspSet.concatenated([_topdown(X0 + 0.08, 0.5, math.pi / 2), _topdown(X0 + 0.08, 0.5, 0.0)]),
        0.95,
        0.9,
    )
    config = PipelineConfig(static=StaticPlannerConfig(settle_into_object=False))
    plan = plan_static([b, a], kinematics_for(world), world.gripper.spec, config.static, cell=world.cell)
    ea, eb = plan.sequence
    assert (ea.name, eb.name) == ("a", "b") and len(eb.grasps) == 2

    # a grasped (off the belt): b's plan stands, the very object.
    assert planned_against_the_belt(world, plan, eb, [eb], config) is eb
    # a still there: b is planned again, and only the grasp clear of a is left.
    before = world.clock.totals_s().get("static_planning:replan", 0.0)
    again = planned_against_the_belt(world, plan, eb, [ea, eb], config)
    assert again is not eb and again.name == "b" and again.rank == eb.rank
    assert len(again.grasps) == 1
    assert abs(again.grasps.T_frame_grasp[0][1, 1]) == pytest.approx(1.0, abs=1e-9)  # the jaw along y
    assert again.rejected["neighbour_collision"] == 1
    # The planning is charged to the world's clock.
    assert world.clock.totals_s()["static_planning:replan"] > before


def test_objects_the_plan_found_no_usable_grasp_for_are_passed_over_with_the_reason(world: Any) -> None:
    from beltgrasp.grasping.dynamic_planner import ClutterMotion
    from beltgrasp.pipeline.cycle import dynamic_grasping

    a = PlanningObject("a", _box_points(X0, 0.5), _topdown(X0, 0.5, 0.0), 0.9, 0.8)
    bare = PlanningObject("bare", _box_points(X0 + 0.2, 0.5), GraspSet.empty("world"), 0.9, 0.8)
    config = PipelineConfig(static=StaticPlannerConfig(settle_into_object=False))
    plan = plan_static([a, bare], kinematics_for(world), world.gripper.spec, config.static, cell=world.cell)
    passed: list[dict[str, str]] = []
    # No target asked: nothing moves, and the object with no usable grasp is listed.
    motion = ClutterMotion(t_2_s=world.clock.now_s(), p_2_x_m=-0.5, speed_m_s=0.055, lead_p0_x_m=0.0)
    assert dynamic_grasping(world, plan, motion, 0, config, passed_over=passed) == []
    assert passed == [
        {"object": "bare", "reason": "no usable grasp (no grasps were transferred to the object)"}
    ]
