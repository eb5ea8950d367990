"""The episode judge on real physics: scripted attempts built to end in each outcome class.

Each test puts one or two objects on the stopped belt, drives the arm with the pipeline's own actions
(pregrasp, straight approach, close, lift and place) and lets :class:`EpisodeJudge` watch the
physics, then checks :func:`classify`'s verdict by the paper's definitions: every closed grasp is
performed, whatever it held.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from beltgrasp.errors import ArmStoppedError
from beltgrasp.experiments.judge import EpisodeJudge, classify
from beltgrasp.geometry.se3 import make_transform, rot_x
from beltgrasp.objects import open_database
from beltgrasp.objects.model import ObjectModel, PlacedObject
from beltgrasp.pipeline import (
    PipelineConfig,
    WorldGraspActions,
    kinematics_for,
    lift_and_place,
    recover_from_stop,
)
from beltgrasp.world.sim import SimWorld
from carry_scene import demo_box_in_the_jaws

CONFIG = PipelineConfig()
CAN_XY = (-0.40, 0.55)


@pytest.fixture(scope="module")
def can() -> ObjectModel:
    return open_database("builtin").get("005_tomato_soup_can")


@contextlib.contextmanager
def _world(objects: list[tuple[ObjectModel, tuple[float, float]]]) -> Iterator[SimWorld]:
    placed = [
        PlacedObject(m, make_transform(translation=[x, y, 0.001]), f"o{i}")
        for i, (m, (x, y)) in enumerate(objects)
    ]
    with SimWorld(objects=placed) as world:
        world.settle(0.3)
        yield world


def _top_grasp(x: float, y: float, z: float) -> np.ndarray:
    return make_transform(rot_x(np.pi), [x, y, z])


def _close_at(world: SimWorld, judge: EpisodeJudge, T_grasp: np.ndarray, width_m: float) -> dict[str, Any]:
    """Pregrasp, approach and close at ``T_grasp`` as Algorithm 1 does; the record the pipeline writes."""
    actions = WorldGraspActions(world, 0.0, CONFIG)
    q = kinematics_for(world).ik_nearest(T_grasp, world.arm.joint_positions())
    assert q is not None
    actions.move_to_pregrasp(T_grasp, q, width_m)
    actions.approach_and_grasp(T_grasp, width_m, 0.5)
    record: dict[str, Any] = {"object": "can0", "grasped": True}
    judge.closed(record)
    return record


def _place(world: SimWorld, judge: EpisodeJudge, record: dict[str, Any], on_lifted: Any = None) -> None:
    def lifted() -> None:
        judge.lifted(record)
        if on_lifted is not None:
            on_lifted()

    record["phase_times"] = lift_and_place(world, CONFIG, lifted)
    world.clock.wait(0.8, "settle_after_release")
    judge.placed(record)


def test_a_grasp_carried_into_the_box_is_a_performed_success(can: ObjectModel) -> None:
    with _world([(can, CAN_XY)]) as world:
        judge = EpisodeJudge(world)
        h = float(can.extents_m[2])
        record = _close_at(world, judge, _top_grasp(*CAN_XY, 0.6 * h), float(can.extents_m[0]))
        assert record["held_instances"] == [0]
        _place(world, judge, record)
        verdict = classify(record, target=0)
        assert verdict["outcome"] == "success"
        assert verdict["performed"] and verdict["closed_on_target"]
        assert verdict["collided_with"] == []  # the pads touching the target is the grasp, not a hit


def test_closing_beside_the_object_is_a_performed_miss(can: ObjectModel) -> None:
    with _world([(can, CAN_XY)]) as world:
        judge = EpisodeJudge(world)
        # 12 cm beside the can, across the belt: the jaws close on air.
        record = _close_at(world, judge, _top_grasp(CAN_XY[0], CAN_XY[1] - 0.12, 0.06), 0.07)
        assert record["held_instances"] == []
        assert world.gripper.width_m() < 0.005  # fully closed
        verdict = classify(record, target=0)
        assert verdict["outcome"] == "missed"
        assert verdict["performed"] and not verdict["closed_on_target"]


def test_a_hand_landing_on_the_object_is_a_protective_stop_and_a_collision(can: ObjectModel) -> None:
    with _world([(can, CAN_XY)]) as world:
        judge = EpisodeJudge(world)
        # 5 cm beside the can's axis, 4 cm above the belt: one finger comes down on the lid.
        with pytest.raises(ArmStoppedError, match="protective stop") as stop:
            _close_at(world, judge, _top_grasp(CAN_XY[0], CAN_XY[1] + 0.05, 0.04), 0.07)
        limit = world.config.arm.protective_stop_force_n
        assert stop.value.details["force_n"] > limit and stop.value.details["part"] in ("hand", "pad")
        # The arm holds where it stopped and refuses motions until the fault is cleared.
        q = world.arm.joint_positions()
        world.clock.wait(0.2)
        assert np.allclose(world.arm.joint_positions(), q, atol=1e-6)
        with pytest.raises(ArmStoppedError):
            world.arm.move_to(q)
        record: dict[str, Any] = {"object": "can0", "grasped": False, "protective_stop": stop.value.details}
        judge.closed(record)
        recover_from_stop(world, CONFIG)  # unlocks, opens, backs away up
        assert world.tcp_pose()[2, 3] > 0.04 + CONFIG.execution.retreat_m - 0.01
        verdict = classify(record, target=0)
        assert verdict["outcome"] == "collision" and verdict["performed"]
        assert verdict["collided_with"] == [0]
        (contact,) = record["contacts_before_close"]
        assert contact["instance"] == 0 and contact["peak_force_n"] > limit
        # The can was stopped against, not driven through the belt (the kinematic arm used to).
        assert world.object_pose(0)[2, 3] > -0.01


def test_the_jaws_opening_during_the_lift_is_a_slip(can: ObjectModel) -> None:
    with _world([(can, CAN_XY)]) as world:
        judge = EpisodeJudge(world)
        h = float(can.extents_m[2])
        record = _close_at(world, judge, _top_grasp(*CAN_XY, 0.6 * h), float(can.extents_m[0]))
        world.gripper.open(0.12, blocking=False)  # lets go while the arm lifts
        _place(world, judge, record)
        verdict = classify(record, target=0)
        assert verdict["outcome"] == "slipped"
        assert verdict["lost_at_s"] <= record["phase_times"]["lifted_s"]


def test_the_jaws_opening_on_the_way_to_the_box_is_a_drop_in_transit(can: ObjectModel) -> None:
    with _world([(can, CAN_XY)]) as world:
        judge = EpisodeJudge(world)
        h = float(can.extents_m[2])
        record = _close_at(world, judge, _top_grasp(*CAN_XY, 0.6 * h), float(can.extents_m[0]))
        _place(world, judge, record, on_lifted=lambda: world.gripper.open(0.12, blocking=False))
        verdict = classify(record, target=0)
        assert verdict["outcome"] == "dropped_in_transit"
        times = record["phase_times"]
        assert times["lifted_s"] < verdict["lost_at_s"] < times["carried_s"]


def test_an_object_released_outside_the_box_is_not_in_the_box(can: ObjectModel) -> None:
    with _world([(can, CAN_XY)]) as world:
        judge = EpisodeJudge(world)
        h = float(can.extents_m[2])
        record = _close_at(world, judge, _top_grasp(*CAN_XY, 0.6 * h), float(can.extents_m[0]))
        t = world.clock.now_s()
        world.gripper.open()  # released back onto the belt instead of being carried
        record["phase_times"] = {"lifted_s": t, "carried_s": t, "released_s": world.clock.now_s()}
        world.clock.wait(0.5)
        judge.placed(record)
        assert classify(record, target=0)["outcome"] == "not_in_box"


def test_a_neighbour_grasped_and_placed_is_a_success_not_on_target(can: ObjectModel) -> None:
    box = open_database("builtin").get("004_sugar_box")
    other_xy = (CAN_XY[0] + 0.20, CAN_XY[1])
    with _world([(can, CAN_XY), (box, other_xy)]) as world:
        judge = EpisodeJudge(world)
        h = float(box.extents_m[2])
        # The planned target is the can (instance 0); the hand closes on the box beside it.
        record = _close_at(world, judge, _top_grasp(*other_xy, 0.7 * h), float(box.extents_m[1]))
        assert record["held_instances"] == [1]
        _place(world, judge, record)
        verdict = classify(record, target=0)
        assert verdict["outcome"] == "success"
        assert verdict["performed"] and not verdict["closed_on_target"]


def test_an_attempt_without_a_grasp_is_not_performed() -> None:
    record = {"object": "can0", "grasped": False, "reason": "no_feasible_grasp_before_belt_end"}
    verdict = classify(record, target=0)
    assert verdict["outcome"] == "no_feasible_grasp_before_belt_end"
    assert not verdict["performed"] and not verdict["closed_on_target"]
    assert classify({"grasped": False, "reason": "unreachable: pregrasp"}, None)["outcome"] == "unreachable"


@pytest.mark.parametrize("load_clearance_m", [-1.0, CONFIG.execution.load_clearance_m])
def test_the_arm_pressing_on_its_load_in_the_carry_is_recorded(load_clearance_m: float) -> None:
    """The demo's box, carried with a clearance of -1 m asked (any move that keeps the hand up will
    do, and the nearest, which folds the forearm onto the box, does) and with the default."""
    config = replace(CONFIG, execution=replace(CONFIG.execution, load_clearance_m=load_clearance_m))
    with demo_box_in_the_jaws(config) as world:
        judge = EpisodeJudge(world)
        record: dict[str, Any] = {"object": "box1", "grasped": True}
        judge.closed(record)
        record["phase_times"] = lift_and_place(world, config)
        judge.placed(record)
        on_the_load = [c for c in record["contacts_in_transit"] if c["instance"] == 0 and "arm" in c["parts"]]
        if load_clearance_m < 0.0:
            assert on_the_load and on_the_load[0]["peak_force_n"] > 20.0
        else:
            assert on_the_load == []
