"""The MuJoCo gripper: geoms equal the planners' boxes, the jaws stroke symmetrically, grasps hold.

All physics is real MuJoCo stepping; objects are held by contact and friction only.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import axis_angle, invert, make_transform, quat_wxyz_from_matrix, rot_x, rot_z
from beltgrasp.robot.gripper import ROBOTIQ_2F85, ROBOTIQ_2F140, GripperSpec
from beltgrasp.world import contacts
from beltgrasp.world.gripper_model import (
    GripperController,
    GripperHandles,
    add_gripper,
    configure_contact_options,
    ctrl_for_width,
    qpos_for_width,
    set_width_qpos,
    width_from_qpos,
)

PRESETS = [ROBOTIQ_2F140, ROBOTIQ_2F85]
GEOMETRY_TOL_M = 1e-6


def assert_no_warnings(data: mujoco.MjData) -> None:
    counts = {mujoco.mjtWarning(i).name: int(n) for i, n in enumerate(data.warning.number) if n}
    assert not counts, f"MuJoCo warnings: {counts}"


def pose_of_site(data: mujoco.MjData, site_id: int) -> np.ndarray:
    return make_transform(data.site_xmat[site_id].reshape(3, 3), data.site_xpos[site_id])


def pose_of_body(data: mujoco.MjData, body_id: int) -> np.ndarray:
    return make_transform(data.xmat[body_id].reshape(3, 3), data.xpos[body_id])


def build_floating_hand(
    gripper: GripperSpec, T_world_flange: np.ndarray
) -> tuple[mujoco.MjSpec, GripperHandles]:
    """A gripper on a fixed flange body in an otherwise empty world."""
    spec = mujoco.MjSpec()
    configure_contact_options(spec)
    flange = spec.worldbody.add_body()
    flange.name = "flange"
    flange.pos = T_world_flange[:3, 3]
    flange.quat = quat_wxyz_from_matrix(T_world_flange[:3, :3])
    return spec, add_gripper(spec, flange, gripper)


# --- 1. geometry agreement -------------------------------------------------------------------------


@pytest.mark.parametrize("gripper", PRESETS, ids=lambda g: g.name)
def test_geoms_equal_planner_boxes_at_every_width(gripper: GripperSpec) -> None:
    T_world_flange = make_transform(axis_angle([0.3, -0.5, 0.8], 1.1), [0.4, -0.2, 0.7])
    spec, handles = build_floating_hand(gripper, T_world_flange)
    model = spec.compile()
    data = mujoco.MjData(model)
    ids = handles.resolve(model)
    for width_m in [0.0, 0.003, 0.04, gripper.stroke_m / 2.0, gripper.stroke_m * 0.9, gripper.stroke_m]:
        set_width_qpos(model, data, ids, gripper, width_m)
        mujoco.mj_forward(model, data)
        T_world_tcp = pose_of_site(data, ids.tcp_site_id)
        np.testing.assert_allclose(T_world_tcp, T_world_flange @ gripper.T_flange_tcp, atol=GEOMETRY_TOL_M)
        boxes = gripper.collision_boxes(width_m)
        assert {b.name for b in boxes} == set(ids.geom_ids)
        for box in boxes:
            g = ids.geom_ids[box.name]
            assert model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
            T_world_box = T_world_tcp @ box.T_parent_box
            np.testing.assert_allclose(model.geom_size[g], box.half_extents_m, atol=GEOMETRY_TOL_M)
            np.testing.assert_allclose(data.geom_xpos[g], T_world_box[:3, 3], atol=GEOMETRY_TOL_M)
            np.testing.assert_allclose(data.geom_xmat[g].reshape(3, 3), T_world_box[:3, :3], atol=1e-9)
        q0, q1 = (data.qpos[a] for a in ids.qpos_adr)
        assert width_from_qpos(q0, q1) == pytest.approx(width_m, abs=1e-12)


def test_width_conventions() -> None:
    g = ROBOTIQ_2F140
    assert width_from_qpos(*qpos_for_width(0.05)) == pytest.approx(0.05)
    assert ctrl_for_width(0.05, g) == pytest.approx(0.05)
    assert ctrl_for_width(-0.01, g) == 0.0
    assert ctrl_for_width(1.0, g) == pytest.approx(g.stroke_m)
    with pytest.raises(InputDataError):
        ctrl_for_width(float("nan"), g)


# --- 4. both presets build, collision classes ------------------------------------------------------


@pytest.mark.parametrize("gripper", PRESETS, ids=lambda g: g.name)
def test_preset_builds_and_compiles(gripper: GripperSpec) -> None:
    spec, handles = build_floating_hand(gripper, np.eye(4))
    model = spec.compile()
    ids = handles.resolve(model)
    assert model.nu == 1 and model.ntendon == 1 and model.neq == 1
    assert model.actuator_ctrlrange[ids.actuator_id].tolist() == pytest.approx([0.0, gripper.stroke_m])
    assert model.actuator_forcerange[ids.actuator_id].tolist() == pytest.approx(
        [-gripper.max_force_n, gripper.max_force_n]
    )
    assert model.body_mass[list(ids.body_ids)].sum() == pytest.approx(
        gripper.palm_mass_kg + 2 * gripper.finger_mass_kg
    )
    for g in ids.geom_ids.values():
        assert (model.geom_contype[g], model.geom_conaffinity[g]) == (
            contacts.CONTYPE_ROBOT,
            contacts.CONAFFINITY_ROBOT,
        )
    for pad in ids.pad_geom_ids:
        assert model.geom_friction[pad, 0] == pytest.approx(gripper.pad_friction)
        assert model.geom_solref[pad].tolist() == pytest.approx([0.004, 1.0])
        assert model.geom_condim[pad] == 4
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.noslip_iterations == 10 and model.opt.impratio == pytest.approx(10.0)


def test_collision_classes() -> None:
    robot, obj, static = contacts.ROBOT, contacts.OBJECT, contacts.STATIC
    assert not robot.collides_with(robot)
    assert robot.collides_with(obj) and obj.collides_with(robot)
    assert obj.collides_with(obj) and obj.collides_with(static)
    assert not robot.collides_with(static) and not static.collides_with(static)
    assert not contacts.VISUAL.collides_with(obj)


def test_timestep_too_long_for_pads_is_rejected() -> None:
    with pytest.raises(ConfigError):
        configure_contact_options(mujoco.MjSpec(), timestep_s=0.005)


# --- 2. stroke -------------------------------------------------------------------------------------


@pytest.mark.parametrize("gripper", PRESETS, ids=lambda g: g.name)
@pytest.mark.parametrize("jaw_axis_vertical", [False, True], ids=["jaw_horizontal", "jaw_vertical"])
def test_full_stroke_closes_and_opens_symmetrically(gripper: GripperSpec, jaw_axis_vertical: bool) -> None:
    # Pointing down; with the jaw axis vertical, gravity pulls the fingers apart along their slides.
    R = rot_x(np.pi) if not jaw_axis_vertical else rot_x(np.pi / 2.0)
    spec, handles = build_floating_hand(gripper, make_transform(R, [0.0, 0.0, 1.0]))
    model = spec.compile()
    data = mujoco.MjData(model)
    ctl = GripperController(model, data, handles, gripper)
    ctl.reset_width(gripper.stroke_m)
    mujoco.mj_forward(model, data)
    dt = model.opt.timestep
    max_asymmetry_m = 0.0
    for target_m in (0.0, gripper.stroke_m):
        ctl.command_width(target_m)
        n_steps = int((gripper.stroke_m / gripper.closing_speed_m_s + 0.3) / dt)
        for _ in range(n_steps):
            ctl.step_ramp(dt)
            mujoco.mj_step(model, data)
            q0, q1 = (data.qpos[a] for a in ctl.ids.qpos_adr)
            max_asymmetry_m = max(max_asymmetry_m, abs(q0 - q1))
        assert ctl.width_m() == pytest.approx(target_m, abs=1e-3)
        assert ctl.is_settled(1e-3)
        assert not ctl.is_grasping()
    assert max_asymmetry_m < 1e-4
    assert_no_warnings(data)


def test_closing_speed_is_the_spec_speed() -> None:
    g = ROBOTIQ_2F140
    spec, handles = build_floating_hand(g, make_transform(rot_x(np.pi), [0.0, 0.0, 1.0]))
    model = spec.compile()
    data = mujoco.MjData(model)
    ctl = GripperController(model, data, handles, g)
    ctl.reset_width(g.stroke_m)
    ctl.command_width(0.0)
    for _ in range(300):
        ctl.step_ramp(model.opt.timestep)
        mujoco.mj_step(model, data)
    assert ctl.finger_speed_m_s() == pytest.approx(-g.closing_speed_m_s, rel=0.02)
    assert not ctl.is_settled()


# --- 3. holding objects by friction ----------------------------------------------------------------

CAN_RADIUS_M = 0.033
CAN_HEIGHT_M = 0.10
CAN_MASS_KG = 0.35
BOX_SIZE_M = (0.16, 0.06, 0.21)  # world x, y (across the jaws), z
BOX_MASS_KG = 0.41
OBJECT_FRICTION = 0.8
LIFT_M = 0.20
LIFT_TIME_S = 1.0
HOLD_TIME_S = 2.0
SETTLE_TIME_S = 0.2
CLOSE_TIME_S = 1.2


@dataclass(frozen=True)
class HoldResult:
    rise_m: float
    max_slip_m: float
    final_slip_m: float
    max_tilt_rad: float
    grip_width_m: float
    grasped_after_close: bool
    grasped_at_end: bool


def _carriage_hand_scene(
    gripper: GripperSpec, shape: str, T_world_tcp: np.ndarray
) -> tuple[mujoco.MjModel, mujoco.MjData, GripperController, int]:
    """Floor, one object on it, and the hand on a kinematically driven x/y/z/yaw carriage."""
    spec = mujoco.MjSpec()
    configure_contact_options(spec)
    floor = spec.worldbody.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [1.0, 1.0, 0.1]
    floor.friction = [OBJECT_FRICTION, 0.005, 0.0001]
    contacts.STATIC.apply(floor)

    obj = spec.worldbody.add_body()
    obj.name = "object"
    obj.add_freejoint()
    geom = obj.add_geom()
    if shape == "can":
        geom.type = mujoco.mjtGeom.mjGEOM_CYLINDER
        geom.size = [CAN_RADIUS_M, CAN_HEIGHT_M / 2.0, 0.0]
        geom.mass = CAN_MASS_KG
        obj.pos = [0.0, 0.0, CAN_HEIGHT_M / 2.0]
    else:
        geom.type = mujoco.mjtGeom.mjGEOM_BOX
        geom.size = np.asarray(BOX_SIZE_M) / 2.0
        geom.mass = BOX_MASS_KG
        obj.pos = [0.0, 0.0, BOX_SIZE_M[2] / 2.0]
    geom.friction = [OBJECT_FRICTION, 0.005, 0.0001]
    contacts.OBJECT.apply(geom)

    # Huge armature makes the carriage deaf to contact forces; its qpos/qvel are set every step.
    carriage = spec.worldbody.add_body()
    carriage.name = "carriage"
    carriage.gravcomp = 1.0
    carriage.add_geom(
        type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0], mass=1.0, contype=0, conaffinity=0
    )
    for axis, jtype in (
        ((1, 0, 0), mujoco.mjtJoint.mjJNT_SLIDE),
        ((0, 1, 0), mujoco.mjtJoint.mjJNT_SLIDE),
        ((0, 0, 1), mujoco.mjtJoint.mjJNT_SLIDE),
        ((0, 0, 1), mujoco.mjtJoint.mjJNT_HINGE),
    ):
        carriage.add_joint(type=jtype, axis=axis, armature=1e4)
    # Flange z (the approach) points down; the carriage origin is the TCP.
    flange = carriage.add_body()
    flange.quat = quat_wxyz_from_matrix(rot_x(np.pi))
    flange.pos = [0.0, 0.0, gripper.flange_to_tcp_m]
    handles = add_gripper(spec, flange, gripper)
    model = spec.compile()
    data = mujoco.MjData(model)
    ctl = GripperController(model, data, handles, gripper)
    return model, data, ctl, int(model.body("object").id)


def _carriage_qpos(T_world_tcp: np.ndarray) -> np.ndarray:
    yaw = np.arctan2(T_world_tcp[1, 0], T_world_tcp[0, 0])
    return np.array([*T_world_tcp[:3, 3], yaw])


def run_hold(
    gripper: GripperSpec, shape: str, offset_xy_m: tuple[float, float] = (0.0, 0.0), yaw_rad: float = 0.0
) -> HoldResult:
    """Close on the object, lift it 20 cm in 1 s (minimum jerk), hold 2 s; measure slip in the hand.

    The maximum slip includes a lag of about half a step's travel (0.3 mm at the 0.375 m/s peak) from
    driving the carriage by setting its state between steps; the final slip is creep alone.
    """
    grasp_z_m = CAN_HEIGHT_M / 2.0 if shape == "can" else BOX_SIZE_M[2] + 0.01 - gripper.tcp_from_palm_end_m
    T_world_tcp0 = make_transform(rot_z(yaw_rad), [offset_xy_m[0], offset_xy_m[1], grasp_z_m])
    model, data, ctl, obj_id = _carriage_hand_scene(gripper, shape, T_world_tcp0)
    dt = model.opt.timestep
    q_carriage0 = _carriage_qpos(T_world_tcp0)
    open_m = 0.10 if shape == "can" else 0.12
    ctl.reset_width(min(open_m, gripper.stroke_m))
    data.qpos[7:11] = q_carriage0  # after the object's free joint (7 qpos)
    mujoco.mj_forward(model, data)

    def step(q_carriage: np.ndarray, qd_carriage: np.ndarray) -> None:
        data.qpos[7:11] = q_carriage
        data.qvel[6:10] = qd_carriage
        ctl.step_ramp(dt)
        mujoco.mj_step(model, data)

    zero = np.zeros(4)
    for _ in range(int(SETTLE_TIME_S / dt)):
        step(q_carriage0, zero)
    ctl.command_width(0.0)
    for _ in range(int(CLOSE_TIME_S / dt)):
        step(q_carriage0, zero)
    grasped_after_close = ctl.is_grasping() and obj_id in ctl.touched_bodies()
    grip_width_m = ctl.width_m()

    T_tcp_obj0 = invert(pose_of_site(data, ctl.ids.tcp_site_id)) @ pose_of_body(data, obj_id)
    z0 = data.xpos[obj_id, 2]
    max_slip_m, max_tilt_rad = 0.0, 0.0
    n_lift = int(LIFT_TIME_S / dt)
    for k in range(n_lift + int(HOLD_TIME_S / dt)):
        s = min((k + 1) / n_lift, 1.0)
        lift = LIFT_M * (10 * s**3 - 15 * s**4 + 6 * s**5)
        lift_speed = LIFT_M * (30 * s**2 - 60 * s**3 + 30 * s**4) / LIFT_TIME_S if s < 1.0 else 0.0
        step(q_carriage0 + np.array([0.0, 0.0, lift, 0.0]), np.array([0.0, 0.0, lift_speed, 0.0]))
        T_tcp_obj = invert(pose_of_site(data, ctl.ids.tcp_site_id)) @ pose_of_body(data, obj_id)
        max_slip_m = max(max_slip_m, float(np.linalg.norm(T_tcp_obj[:3, 3] - T_tcp_obj0[:3, 3])))
        R_rel = T_tcp_obj0[:3, :3].T @ T_tcp_obj[:3, :3]
        max_tilt_rad = max(max_tilt_rad, float(np.arccos(np.clip((np.trace(R_rel) - 1) / 2, -1, 1))))
    assert_no_warnings(data)
    return HoldResult(
        rise_m=float(data.xpos[obj_id, 2] - z0),
        max_slip_m=max_slip_m,
        final_slip_m=float(np.linalg.norm(T_tcp_obj[:3, 3] - T_tcp_obj0[:3, 3])),
        max_tilt_rad=max_tilt_rad,
        grip_width_m=grip_width_m,
        grasped_after_close=grasped_after_close,
        grasped_at_end=ctl.is_grasping(),
    )


def assert_held(r: HoldResult) -> None:
    assert r.grasped_after_close and r.grasped_at_end, r
    assert r.rise_m == pytest.approx(LIFT_M, abs=0.005), r
    assert r.max_slip_m < 0.005, r
    assert r.final_slip_m < 0.002, r
    assert r.max_tilt_rad < np.deg2rad(2.5), r


@pytest.mark.parametrize("gripper", PRESETS, ids=lambda g: g.name)
def test_can_is_lifted_and_held_by_friction(gripper: GripperSpec) -> None:
    r = run_hold(gripper, "can")
    assert_held(r)
    # The pads stop on the can's surface: solref 4 ms lets them sink only a little under 100 N.
    assert r.grip_width_m == pytest.approx(2 * CAN_RADIUS_M, abs=0.002)


def test_box_is_lifted_and_held_across_its_narrow_side() -> None:
    r = run_hold(ROBOTIQ_2F140, "box")
    assert_held(r)
    assert r.grip_width_m == pytest.approx(BOX_SIZE_M[1], abs=0.002)


PERTURBATIONS = [
    ((0.005, 0.005), np.deg2rad(10.0)),
    ((-0.005, -0.005), np.deg2rad(-10.0)),
    ((0.005, -0.005), np.deg2rad(-10.0)),
    ((-0.005, 0.005), np.deg2rad(10.0)),
]


@pytest.mark.parametrize("shape", ["can", "box"])
@pytest.mark.parametrize(
    ("offset_xy_m", "yaw_rad"), PERTURBATIONS, ids=[f"p{i}" for i in range(len(PERTURBATIONS))]
)
def test_perturbed_grasp_still_holds(shape: str, offset_xy_m: tuple[float, float], yaw_rad: float) -> None:
    assert_held(run_hold(ROBOTIQ_2F140, shape, offset_xy_m, yaw_rad))
