"""Static planner on hand-built clutters: box-shaped objects as sampled clouds, hand-made grasps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from beltgrasp.cell import Cell
from beltgrasp.grasping.feasibility import check_grasps_at, settle_into_object
from beltgrasp.grasping.grasps import GraspSet
from beltgrasp.grasping.reachability import link_points
from beltgrasp.grasping.stability import classify_stability, contact_angles
from beltgrasp.grasping.static_planner import plan_static, replan_object
from beltgrasp.grasping.static_types import REJECTION_REASONS, PlanningObject, StaticPlannerConfig
from beltgrasp.robot.gripper import ROBOTIQ_2F140
from beltgrasp.robot.kinematics import UR5eKinematics

# The hand-built grasps sit at the heights the tests put them; do not move them to mid-height.
HAND_BUILT = StaticPlannerConfig(settle_into_object=False)
CELL = Cell()
KIN = UR5eKinematics(T_flange_tcp=ROBOTIQ_2F140.T_flange_tcp)
SIZE = (0.06, 0.05, 0.10)  # x, y, z of the default box


def box_cloud(
    center_xy: tuple[float, float],
    size: tuple[float, float, float] = SIZE,
    step: float = 0.004,
    faces: tuple[str, ...] = ("top", "+y", "-y", "+x", "-x"),
) -> np.ndarray:
    """Points on the faces of a box resting on the belt (z = 0)."""
    sx, sy, sz = size
    xs = np.arange(-sx / 2, sx / 2 + 1e-9, step)
    ys = np.arange(-sy / 2, sy / 2 + 1e-9, step)
    zs = np.arange(0.0, sz + 1e-9, step)
    pts = []
    if "top" in faces:
        X, Y = np.meshgrid(xs, ys)
        pts.append(np.c_[X.ravel(), Y.ravel(), np.full(X.size, sz)])
    for s in (1, -1):
        if f"{'+' if s > 0 else '-'}y" in faces:
            X, Z = np.meshgrid(xs, zs)
            pts.append(np.c_[X.ravel(), np.full(X.size, s * sy / 2), Z.ravel()])
        if f"{'+' if s > 0 else '-'}x" in faces:
            Y, Z = np.meshgrid(ys, zs)
            pts.append(np.c_[np.full(Y.size, s * sx / 2), Y.ravel(), Z.ravel()])
    return np.vstack(pts) + np.array([center_xy[0], center_xy[1], 0.0])


def grasp(
    center: tuple[float, float, float],
    approach: tuple[float, float, float],
    jaw: tuple[float, float, float],
    width: float,
    quality: float = 1.0,
) -> GraspSet:
    """One grasp: TCP at ``center``, z along ``approach``, y along ``jaw``; contacts ±width/2 on the jaw."""
    z = np.asarray(approach, float) / np.linalg.norm(approach)
    y = np.asarray(jaw, float) / np.linalg.norm(jaw)
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, :3] = np.c_[x, y, z]
    T[:3, 3] = center
    c = np.asarray(center, float)
    contacts = np.array([[c + y * width / 2, c - y * width / 2]])
    return GraspSet(T[None], np.array([width]), contacts, np.array([[y, -y]]), np.array([quality]), "world")


def topdown(
    center_xy: tuple[float, float],
    yaw_rad: float = 0.0,
    size: tuple[float, float, float] = SIZE,
    depth: float = 0.02,
    dx: float = 0.0,
    quality: float = 1.0,
) -> GraspSet:
    """A top-down grasp of a box, the jaw at ``yaw_rad`` from +y; contacts on the box faces it meets."""
    sx, sy, sz = size
    jaw = np.array([-math.sin(yaw_rad), math.cos(yaw_rad), 0.0])
    # Half the width: where the jaw line leaves the box.
    t = min(sy / 2 / max(abs(jaw[1]), 1e-12), sx / 2 / max(abs(jaw[0]), 1e-12))
    c = (center_xy[0] + dx, center_xy[1], sz - depth)
    return grasp(c, (0, 0, -1), tuple(jaw), 2 * t, quality)


def obj(
    name: str,
    xy: tuple[float, float],
    grasps: GraspSet | None = None,
    S_c: float = 0.9,
    S_f: float = 0.8,
    size: tuple[float, float, float] = SIZE,
    cloud: np.ndarray | None = None,
) -> PlanningObject:
    g = grasps if grasps is not None else GraspSet.concatenated([topdown(xy, size=size)])
    return PlanningObject(name, box_cloud(xy, size) if cloud is None else cloud, g, S_c, S_f)


def entry(plan, name):  # type: ignore[no-untyped-def]
    return next(e for e in plan.sequence if e.name == name)


# Clutters sit at x ≈ -1.2 (the belt's start) and are moved to p_0 (x = 0) by the planner.
X0 = -1.2


def test_single_object_planned_at_p0() -> None:
    plan = plan_static([obj("a", (X0, 0.5))], KIN, config=HAND_BUILT, cell=CELL)
    np.testing.assert_allclose(plan.offset_m, [-X0, 0, 0], atol=1e-9)
    e = plan.sequence[0]
    assert e.G_p == 1 and e.G_u == 0 and e.labels == ("stable",)
    np.testing.assert_allclose(e.grasps.centers[0], [0.0, 0.5, 0.08], atol=1e-9)
    # The IK solution reaches the grasp at p_0.
    np.testing.assert_allclose(KIN.tcp_pose(e.q_rad[0]), e.grasps.T_frame_grasp[0], atol=1e-9)


def test_pregrasp_in_collision_area_rejected() -> None:
    # A tall neighbour upstream in the same lane: its red area covers the target's pregrasp column.
    a = obj("a", (X0, 0.5))
    tall = obj("tall", (X0 - 0.12, 0.5), size=(0.06, 0.05, 0.30), grasps=GraspSet.empty("world"))
    plan = plan_static([a, tall], KIN, config=HAND_BUILT, cell=CELL)
    ea = entry(plan, "a")
    assert ea.G_p == 0
    assert ea.rejected["pregrasp_in_collision_area"] == 1
    # A short one there leaves the pregrasp (8 cm above the grasp) outside.
    short = obj("short", (X0 - 0.12, 0.5), size=(0.06, 0.05, 0.10), grasps=GraspSet.empty("world"))
    assert entry(plan_static([a, short], KIN, config=HAND_BUILT, cell=CELL), "a").G_p == 1
    # A side grasp from upstream has its pregrasp in the target's own blue area (swept backwards).
    side = grasp((X0 - 0.03 + 0.02, 0.5, 0.05), (1, 0, 0), (0, 1, 0), 0.05)
    plan = plan_static([obj("a", (X0, 0.5), grasps=side)], KIN, config=HAND_BUILT, cell=CELL)
    assert plan.sequence[0].rejected["pregrasp_in_collision_area"] == 1


def test_hand_in_the_targets_path_rejected_when_checked() -> None:
    # A side grasp across the box's diagonal. Approached from upstream, the pregrasp's TCP point lies
    # beside the blue area (the paper's test passes), but one open finger is in the box's lane,
    # upstream of it: the box arriving on the belt would run into the waiting hand.
    size = (0.06, 0.05, 0.14)
    c = (X0, 0.5, 0.09)
    s = math.sqrt(0.5)
    width = math.hypot(size[0], size[1])
    upstream = grasp(c, (s, s, 0.0), (-s, s, 0.0), width)
    checked = dataclasses.replace(HAND_BUILT, hand_clear_of_target_path=True)
    e = plan_static([obj("a", (X0, 0.5), grasps=upstream, size=size)], KIN, config=checked, cell=CELL)
    assert e.sequence[0].rejected["pregrasp_in_collision_area"] == 0
    assert e.sequence[0].rejected["hand_in_target_path"] == 1
    # The paper's test alone (the default) keeps it.
    kept = plan_static([obj("a", (X0, 0.5), grasps=upstream, size=size)], KIN, config=HAND_BUILT, cell=CELL)
    assert kept.sequence[0].G_p == 1
    # The mirror image, approached from downstream: the box moves away from the waiting hand.
    downstream = grasp(c, (-s, s, 0.0), (-s, -s, 0.0), width)
    e = plan_static([obj("a", (X0, 0.5), grasps=downstream, size=size)], KIN, config=checked, cell=CELL)
    assert e.sequence[0].G_p == 1, e.sequence[0].rejected


def test_finger_cutting_a_neighbour_rejected() -> None:
    # Jaw along x: the downstream finger lands in the neighbour 2 cm ahead.
    g = topdown((X0, 0.5), yaw_rad=math.pi / 2)
    a = obj("a", (X0, 0.5), grasps=g)
    b = obj("b", (X0 + 0.08, 0.5), grasps=GraspSet.empty("world"))
    assert (
        entry(plan_static([a, b], KIN, config=HAND_BUILT, cell=CELL), "a").rejected["neighbour_collision"]
        == 1
    )
    assert entry(plan_static([a], KIN, config=HAND_BUILT, cell=CELL), "a").G_p == 1


def test_fingers_in_the_target_and_empty_closing_region_rejected() -> None:
    # Too narrow an opening for the box: the pads sit inside it.
    g = topdown((X0, 0.5))
    narrow = GraspSet(g.T_frame_grasp, np.array([0.02]), g.contacts, g.normals, g.quality, "world")
    assert (
        plan_static([obj("a", (X0, 0.5), grasps=narrow)], KIN, config=HAND_BUILT, cell=CELL)
        .sequence[0]
        .rejected["fingers_hit_target"]
        == 1
    )
    # A grasp 20 cm beside the box closes on nothing.
    off = topdown((X0, 0.70))
    assert (
        plan_static([obj("a", (X0, 0.5), grasps=off)], KIN, config=HAND_BUILT, cell=CELL)
        .sequence[0]
        .rejected["target_not_in_closing_region"]
        == 1
    )


@pytest.mark.parametrize(("theta_deg", "unstable"), [(40.0, True), (20.0, False)])
def test_theta_decides_unstable(theta_deg: float, unstable: bool) -> None:
    g = topdown((X0, 0.5), yaw_rad=math.radians(theta_deg))
    e = plan_static([obj("a", (X0, 0.5), grasps=g)], KIN, config=HAND_BUILT, cell=CELL).sequence[0]
    assert e.G_p == 1
    assert e.G_u == (1 if unstable else 0)
    theta = contact_angles(g, box_cloud((X0, 0.5)))
    np.testing.assert_allclose(np.degrees(theta), theta_deg, atol=1.0)


def test_classify_stability() -> None:
    th = np.radians([[10, 20], [10, 40], [np.nan, 10], [np.nan, 45], [np.nan, np.nan]])
    assert classify_stability(th, math.radians(30)).tolist() == [0, 2, 1, 2, 1]


def test_priority_follows_eq1() -> None:
    # 4 stable grasps (jaw 0-20° off the face normal) and 3 unstable ones (40-60°).
    g = GraspSet.concatenated(
        [topdown((X0, 0.5), math.radians(a), quality=0.5 + a / 200) for a in (0, 5, 15, 20, 40, 50, 60)]
    )
    objects = [obj("a", (X0, 0.5), grasps=g, S_c=0.9, S_f=0.7)]
    e = plan_static(objects, KIN, config=HAND_BUILT, cell=CELL).sequence[0]
    assert (e.G_p, e.G_u) == (7, 3)
    assert pytest.approx(0.9 * 0.7 * (7 - 3) / 5.0, rel=1e-12) == e.P
    e2 = plan_static(
        objects, KIN, config=StaticPlannerConfig(time_window_s=2.0, settle_into_object=False), cell=CELL
    ).sequence[0]
    assert pytest.approx(0.9 * 0.7 * 4 / 2.0, rel=1e-12) == e2.P
    # Only the stable ones are usable, best quality first.
    assert e.labels == ("stable",) * 4
    assert np.all(np.diff(e.grasps.quality) <= 0)


def test_the_window_T_is_counted_on_the_timer_given() -> None:
    # A timer that jumps 4 s per reading: the window (5 s) closes after the first chunk of grasps, so
    # the rest are "not checked in the time window", whatever the wall clock says.
    g = GraspSet.concatenated([topdown((X0, 0.5), math.radians(a)) for a in range(0, 60, 2)])
    objects = [obj("a", (X0, 0.5), grasps=g)]
    cfg = StaticPlannerConfig(time_window_s=5.0, settle_into_object=False, chunk=8)
    readings = iter(np.arange(0.0, 1000.0, 4.0))
    e = plan_static(objects, KIN, config=cfg, cell=CELL, timer=lambda: float(next(readings))).sequence[0]
    assert e.rejected.get("not_checked_in_time_window") == len(g) - 8
    untimed = plan_static(objects, KIN, config=cfg, cell=CELL).sequence[0]
    assert untimed.rejected.get("not_checked_in_time_window", 0) == 0


def test_sequence_by_priority_and_removal_unblocks_a_neighbour() -> None:
    # a: two grasps, jaw along y. b, 8 cm downstream: one grasp with the jaw along x, whose upstream
    # finger cuts a; once a is planned (grasped first) it no longer blocks b.
    ga = GraspSet.concatenated([topdown((X0, 0.5)), topdown((X0, 0.5), math.radians(10))])
    gb = topdown((X0 + 0.08, 0.5), yaw_rad=math.pi / 2)
    a = obj("a", (X0, 0.5), grasps=ga, S_c=0.9, S_f=0.8)
    b = obj("b", (X0 + 0.08, 0.5), grasps=gb, S_c=0.95, S_f=0.9)
    plan = plan_static([b, a], KIN, config=HAND_BUILT, cell=CELL)
    assert [e.name for e in plan.sequence] == ["a", "b"]
    ea, eb = plan.sequence
    assert pytest.approx(0.9 * 0.8 * 2 / 5.0) == ea.P
    assert eb.G_p == 1 and pytest.approx(0.95 * 0.9 * 1 / 5.0) == eb.P
    # With a still on the belt, b's grasp is blocked by it.
    blocked = check_grasps_at(eb, np.zeros(3), KIN, plan.q_ref_rad, neighbours=[ea.object], belt=CELL.belt)
    assert not blocked.feasible[0]
    assert REJECTION_REASONS[blocked.reason[0]] == "neighbour_collision"
    free = check_grasps_at(eb, np.zeros(3), KIN, plan.q_ref_rad, belt=CELL.belt)
    assert free.feasible[0]


def test_an_object_planned_again_with_an_earlier_one_still_on_the_belt_keeps_only_grasps_clear_of_it() -> (
    None
):
    # As above, and b has a second grasp, its jaw along y, clear of a. Planned after a (a assumed
    # grasped), b keeps both; planned again with a left on the belt, only the one clear of a.
    ga = GraspSet.concatenated([topdown((X0, 0.5)), topdown((X0, 0.5), math.radians(10))])
    gb = GraspSet.concatenated([topdown((X0 + 0.08, 0.5), yaw_rad=math.pi / 2), topdown((X0 + 0.08, 0.5))])
    a = obj("a", (X0, 0.5), grasps=ga, S_c=0.9, S_f=0.8)
    b = obj("b", (X0 + 0.08, 0.5), grasps=gb, S_c=0.95, S_f=0.9)
    plan = plan_static([b, a], KIN, config=HAND_BUILT, cell=CELL)
    ea, eb = plan.sequence
    assert (ea.name, eb.name) == ("a", "b") and len(eb.grasps) == 2
    again = replan_object(eb, [ea.object], KIN, ROBOTIQ_2F140, HAND_BUILT, plan.q_ref_rad, belt=CELL.belt)
    assert again.rank == eb.rank and again.name == "b"
    assert len(again.grasps) == 1 and again.G_p == 1
    jaw = again.grasps.T_frame_grasp[0][:3, 1]
    assert abs(jaw[1]) == pytest.approx(1.0, abs=1e-9)  # the jaw along y
    assert again.rejected["neighbour_collision"] == 1
    # Every kept grasp is feasible at p_0 with a there.
    chk = check_grasps_at(again, np.zeros(3), KIN, plan.q_ref_rad, neighbours=[ea.object], belt=CELL.belt)
    assert chk.feasible.all()
    # With a grasp of b through a only (its jaw along x), nothing is left, and the reason says why.
    through_a = [i for i in range(2) if abs(eb.grasps.T_frame_grasp[i][0, 1]) > 0.99]
    assert len(through_a) == 1
    only = replan_object(
        dataclasses.replace(
            eb, object=dataclasses.replace(eb.object, grasps_world=eb.grasps.subset(through_a))
        ),
        [ea.object],
        KIN,
        ROBOTIQ_2F140,
        HAND_BUILT,
        plan.q_ref_rad,
        belt=CELL.belt,
    )
    assert len(only.grasps) == 0 and only.reason is not None and "neighbour_collision 1" in only.reason


def test_planned_again_with_the_checks_of_the_future_states_not_the_collision_area() -> None:
    # a's grasp from above has its pregrasp in the red area of a tall neighbour upstream: the plan
    # rejects it. Planned again against the same neighbour it is kept, as every future state's check
    # (check_grasps_at) keeps it: the collision area orders the sequence at p_0 only.
    a = obj("a", (X0, 0.5))
    tall = obj("tall", (X0 - 0.12, 0.5), size=(0.06, 0.05, 0.30), grasps=GraspSet.empty("world"))
    plan = plan_static([a, tall], KIN, config=HAND_BUILT, cell=CELL)
    ea, et = entry(plan, "a"), entry(plan, "tall")
    assert ea.rejected["pregrasp_in_collision_area"] == 1 and len(ea.grasps) == 0
    again = replan_object(ea, [et.object], KIN, ROBOTIQ_2F140, HAND_BUILT, plan.q_ref_rad, belt=CELL.belt)
    assert len(again.grasps) == 1 and again.rejected["pregrasp_in_collision_area"] == 0
    chk = check_grasps_at(again, np.zeros(3), KIN, plan.q_ref_rad, neighbours=[et.object], belt=CELL.belt)
    assert chk.feasible.all()


def test_check_grasps_at_translates_and_rechecks_ik() -> None:
    plan = plan_static([obj("a", (X0, 0.5))], KIN, config=HAND_BUILT, cell=CELL)
    e = plan.sequence[0]
    ahead = check_grasps_at(e, [0.1, 0.0, 0.0], KIN, plan.q_ref_rad, belt=CELL.belt)
    assert ahead.feasible[0]
    np.testing.assert_allclose(ahead.grasps.centers[0], e.grasps.centers[0] + [0.1, 0, 0])
    np.testing.assert_allclose(KIN.tcp_pose(ahead.q_rad[0]), ahead.grasps.T_frame_grasp[0], atol=1e-9)
    gone = check_grasps_at(e, [3.0, 0.0, 0.0], KIN, plan.q_ref_rad, belt=CELL.belt)
    assert not gone.feasible[0] and REJECTION_REASONS[gone.reason[0]] == "ik_unreachable"
    assert np.isnan(gone.q_rad[0]).all()


def test_unseen_contacts_are_potential_and_only_a_fallback() -> None:
    # Cloud: the top, and the two y faces only for x <= 0 (relative to the box centre).
    full = box_cloud((X0, 0.5))
    cloud = full[(full[:, 2] > SIZE[2] - 1e-6) | (full[:, 0] <= X0 + 1e-9)]
    seen = topdown((X0, 0.5), dx=-0.02, quality=0.5)
    unseen = topdown((X0, 0.5), dx=+0.02, quality=0.9)
    a = obj("a", (X0, 0.5), grasps=GraspSet.concatenated([unseen, seen]), cloud=cloud)
    e = plan_static([a], KIN, config=HAND_BUILT, cell=CELL).sequence[0]
    assert (e.G_p, e.G_u, e.n_stable, e.n_potential) == (2, 0, 1, 1)
    assert e.labels == ("stable",)
    np.testing.assert_allclose(e.grasps.centers[0, 0], -0.02, atol=1e-9)
    e_all = plan_static(
        [a],
        KIN,
        config=StaticPlannerConfig(keep_potential_with_stable=True, settle_into_object=False),
        cell=CELL,
    ).sequence[0]
    assert e_all.labels == ("stable", "potential")
    # Without the seen grasp, the potential one is used.
    only = plan_static(
        [obj("a", (X0, 0.5), grasps=unseen, cloud=cloud)], KIN, config=HAND_BUILT, cell=CELL
    ).sequence[0]
    assert only.labels == ("potential",) and only.reason is None
    assert np.isnan(only.theta_rad[0]).all()


def test_ik_unreachable_rejected() -> None:
    far = obj("far", (X0, 1.4))  # 1.4 m beside the robot base
    e = plan_static([far], KIN, config=HAND_BUILT, cell=CELL).sequence[0]
    assert e.rejected["ik_unreachable"] == 1 and e.G_p == 0
    assert e.reason is not None and "ik_unreachable" in e.reason


def test_belt_collision_rejected() -> None:
    # A flat box grasped from the side 2 cm above the belt: the palm would go through the belt.
    size = (0.06, 0.05, 0.04)
    low = grasp((X0, 0.5 - 0.025 + 0.02, 0.02), (0, 1, 0), (1, 0, 0), 0.06)
    e = plan_static(
        [obj("flat", (X0, 0.5), grasps=low, size=size)], KIN, config=HAND_BUILT, cell=CELL
    ).sequence[0]
    assert e.rejected["belt_collision"] == 1


def test_low_object_grasp_lifted_off_the_belt() -> None:
    # A 3 cm box grasped top-down 2 cm deep: the fingertips would end 1.25 cm into the belt.
    size = (0.06, 0.05, 0.03)
    g = topdown((X0, 0.5), size=size, depth=0.02)
    a = obj("low", (X0, 0.5), grasps=g, size=size)
    e = plan_static([a], KIN, config=HAND_BUILT, cell=CELL).sequence[0]
    assert e.G_p == 1
    tip_z = e.grasps.centers[0, 2] - ROBOTIQ_2F140.pad_length_m / 2
    assert tip_z >= 0.003 - 1e-9
    # The contacts stay on the pads, and are unchanged.
    np.testing.assert_allclose(e.grasps.contacts, g.contacts + e.offset_m)
    off = plan_static(
        [a], KIN, config=StaticPlannerConfig(lift_off_belt=False, settle_into_object=False), cell=CELL
    ).sequence[0]
    assert off.rejected["belt_collision"] == 1


def test_link_points_end_at_the_flange() -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-math.pi, math.pi, (20, 6))
    pts = link_points(q)
    for i in range(len(q)):
        np.testing.assert_allclose(pts[i, 5], KIN.flange_pose(q[i])[:3, 3], atol=1e-9)


def test_objects_without_usable_grasps_come_last_and_stay_obstacles() -> None:
    a = obj("a", (X0, 0.5), S_c=0.1, S_f=0.1)
    far = obj("far", (X0, 1.4), S_c=1.0, S_f=1.0)
    plan = plan_static([far, a], KIN, config=HAND_BUILT, cell=CELL)
    assert [e.name for e in plan.sequence] == ["a", "far"]
    assert plan.sequence[1].reason is not None
    # An ungraspable object is not removed from its neighbour's planning: the neighbour it blocks
    # stays blocked (both end the sequence with reasons).
    ungraspable = obj("tall", (X0 - 0.12, 0.5), size=(0.06, 0.05, 0.30), grasps=GraspSet.empty("world"))
    plan = plan_static([ungraspable, obj("b", (X0, 0.5))], KIN, config=HAND_BUILT, cell=CELL)
    assert all(e.G_p == 0 and e.reason is not None for e in plan.sequence)


def test_grasps_from_above_settle_to_the_targets_mid_height() -> None:
    T = np.tile(np.eye(4), (3, 1, 1))
    T[0, :3, :3] = np.diag([1.0, -1.0, -1.0])  # from above, TCP at 0.08: moves down to 0.05
    T[0, 2, 3] = 0.08
    T[1, :3, :3] = np.diag([1.0, -1.0, -1.0])  # from above but already low: stays
    T[1, 2, 3] = 0.03
    T[2, 2, 3] = 0.08  # approach along +z (from below): stays
    g = GraspSet(T, np.full(3, 0.05), np.zeros((3, 2, 3)), np.zeros((3, 2, 3)), np.ones(3), "world")
    cloud = np.array([[0.0, 0.5, 0.10], [0.01, 0.5, 0.02]])
    out = settle_into_object(g, cloud, CELL.belt)
    np.testing.assert_allclose(out.T_frame_grasp[:, 2, 3], [0.05, 0.03, 0.08], atol=1e-12)


def test_a_grasp_whose_pregrasp_is_beyond_the_reach_is_rejected_when_asked() -> None:
    # From the belt's far side towards the base, 5 cm up: the grasp is reachable, its pregrasp 8 cm
    # further out is not (no IK solution at all).
    side = grasp((X0, 0.47, 0.05), (0, -1, 0), (1, 0, 0), 0.06)
    far_side = obj("far_side", (X0, 0.47), grasps=side)
    default = plan_static([far_side], KIN, config=HAND_BUILT, cell=CELL).sequence[0]
    assert default.G_p == 1 and default.rejected.get("pregrasp_unreachable", 0) == 0
    T_pre = default.grasps.T_frame_grasp[0].copy()
    T_pre[:3, 3] -= HAND_BUILT.pregrasp_distance_m * T_pre[:3, 2]
    assert KIN.ik_nearest(T_pre, default.q_rad[0]) is None
    asked = dataclasses.replace(HAND_BUILT, check_pregrasp_reach=True)
    e = plan_static([far_side], KIN, config=asked, cell=CELL).sequence[0]
    assert e.G_p == 0 and e.rejected["pregrasp_unreachable"] == 1
