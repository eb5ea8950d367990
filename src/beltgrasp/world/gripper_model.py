"""MuJoCo model of the parallel gripper, built from :class:`~beltgrasp.robot.gripper.GripperSpec`.

The geoms are exactly ``GripperSpec.collision_boxes(width_m)`` (same names, sizes and poses in the
TCP frame at the same opening), so the planners' collision checks and the physics agree.

Kinematic tree (all names carry the prefix, ``gripper/`` by default)::

    parent (robot flange, z = approach)
      palm            body at the flange; geom "palm"; site "tcp" at T_flange_tcp
        finger0       slide joint "finger0_joint" along +y_tcp; geoms "finger0", "pad0"
        finger1       slide joint "finger1_joint" along -y_tcp; geoms "finger1", "pad1"

Joint convention: each finger joint's position is the distance of its pad's inner face from the TCP
plane ``y_tcp = 0`` (both in ``[0, stroke/2]``), so the opening between the pads is
``width = q0 + q1`` (:func:`width_from_qpos`). The fixed tendon "jaw" is that sum, and the one
position actuator "jaw" acts on the tendon, so its ``ctrl`` *is* the target opening in metres
(:func:`ctrl_for_width`). A joint equality ``q0 = q1`` keeps the fingers symmetric.

Physics settings (measured to hold 30/30 perturbed grasps on this stack, see DESIGN.md): tendon
coupling plus equality; actuator kp 5000 N/m, kv 100 N s/m, force limited to ``±max_force_n``; the
controller ramps ``ctrl`` at ``closing_speed_m_s`` (:class:`GripperController`); pads with
``solref`` [0.004, 1] (2x the 2 ms step) and the spec's friction, taking priority over whatever they
touch so those values are what the contact uses. Pads also get ``condim`` 4 (torsional friction):
without it a box squeezed 10° off-axis hangs on one pad-corner point per side and swings about the
line through them (12° and 6 mm in the tests); with it, under 1° and 1 mm. The symmetry equality
uses the same stiff ``solref``. The whole model needs the global options set by
:func:`configure_contact_options`: elliptic cones, impratio 10, 10 no-slip iterations, 2 ms step and
the implicitfast integrator (the actuator's kv on 0.1 kg fingers is too stiff for explicit Euler).

Collision: every gripper geom is in the ``robot`` class of :mod:`beltgrasp.world.contacts`: it
touches objects, never itself, the arm, or static scenery.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError, InputDataError
from beltgrasp.geometry.se3 import quat_wxyz_from_matrix
from beltgrasp.robot.gripper import GripperSpec
from beltgrasp.world.contacts import ROBOT

logger = logging.getLogger(__name__)

TIMESTEP_S = 0.002
"""Physics step the gripper settings were tuned for, in seconds."""
PAD_SOLREF = (2.0 * TIMESTEP_S, 1.0)
"""Pad contact (time constant [s], damping ratio): the stiffest MuJoCo allows at the 2 ms step."""
EQUALITY_SOLREF = (2.0 * TIMESTEP_S, 1.0)
"""Finger symmetry constraint (time constant [s], damping ratio), as stiff as the pads."""
PAD_CONDIM = 4
"""Pad contacts resist spin about their normal: a box touched at one pad corner each side swings
about the line through the two points with only sliding friction (measured: 12° and 6 mm in a
10°-misaligned grasp), as rigid pads' point contacts would where real pads would have a patch."""
PAD_TORSIONAL_FRICTION_M = 0.005
"""Torsional friction coefficient of the pads (MuJoCo's default), metres: spin torque per newton."""
PAD_ROLLING_FRICTION_M = 0.0001
"""Rolling friction coefficient of the pads (MuJoCo's default; unused at condim 4), metres."""
PAD_PRIORITY = 1
"""Contact priority of the pads, so their friction and solref win over the touched geom's."""
JAW_KP_N_M = 5000.0
"""Position gain of the jaw actuator, newtons per metre of opening error."""
JAW_KV_N_S_M = 100.0
"""Velocity gain of the jaw actuator, newtons per metre per second of opening speed."""
IMPRATIO = 10.0
"""Frictional-to-normal impedance ratio; with elliptic cones it cut creep in the grip to 1-2 mm."""
NOSLIP_ITERATIONS = 10
"""No-slip solver iterations; they cut slip in the grip to under 4 mm."""

BODY_RGBA = (0.2, 0.2, 0.22, 1.0)
PAD_RGBA = (0.7, 0.7, 0.65, 1.0)

BOX_NAMES = ("palm", "finger0", "pad0", "finger1", "pad1")
"""Names of the boxes of ``GripperSpec.collision_boxes``, which are also the geom names (after the prefix)."""


@dataclass(frozen=True)
class GripperHandles:
    """Names of the gripper's elements in the spec (stable across compiles).

    Attributes:
        prefix: prefix of every name.
        palm_body: palm body name.
        finger_bodies: finger body names (finger 0 on +y, finger 1 on -y).
        finger_joints: slide joint names, same order.
        geoms: geom name per box name ("palm", "finger0", "pad0", "finger1", "pad1").
        pad_geoms: pad geom names (pad 0, pad 1).
        tcp_site: site at the TCP.
        tendon: fixed tendon whose length is the opening.
        equality: joint equality keeping the fingers symmetric.
        actuator: position actuator on the tendon; its ctrl is the target opening in metres.
    """

    prefix: str
    palm_body: str
    finger_bodies: tuple[str, str]
    finger_joints: tuple[str, str]
    geoms: dict[str, str]
    pad_geoms: tuple[str, str]
    tcp_site: str
    tendon: str
    equality: str
    actuator: str

    def resolve(self, model: mujoco.MjModel) -> GripperIds:
        """Ids and addresses of these elements in a compiled model.

        Raises:
            InputDataError: the model has no gripper with these names.
        """

        def obj_id(kind: mujoco.mjtObj, name: str) -> int:
            i = int(mujoco.mj_name2id(model, kind, name))
            if i < 0:
                raise InputDataError(
                    f"model has no {kind.name.removeprefix('mjOBJ_').lower()} '{name}'; "
                    "was it built with add_gripper and this prefix?"
                )
            return i

        joints = tuple(obj_id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.finger_joints)
        geoms = {k: obj_id(mujoco.mjtObj.mjOBJ_GEOM, n) for k, n in self.geoms.items()}
        bodies = tuple(obj_id(mujoco.mjtObj.mjOBJ_BODY, n) for n in (self.palm_body, *self.finger_bodies))
        return GripperIds(
            body_ids=bodies,
            qpos_adr=(int(model.jnt_qposadr[joints[0]]), int(model.jnt_qposadr[joints[1]])),
            dof_adr=(int(model.jnt_dofadr[joints[0]]), int(model.jnt_dofadr[joints[1]])),
            geom_ids=geoms,
            pad_geom_ids=(geoms["pad0"], geoms["pad1"]),
            tcp_site_id=obj_id(mujoco.mjtObj.mjOBJ_SITE, self.tcp_site),
            tendon_id=obj_id(mujoco.mjtObj.mjOBJ_TENDON, self.tendon),
            actuator_id=obj_id(mujoco.mjtObj.mjOBJ_ACTUATOR, self.actuator),
        )


@dataclass(frozen=True)
class GripperIds:
    """Ids of the gripper's elements in one compiled model (see :meth:`GripperHandles.resolve`).

    Attributes:
        body_ids: palm, finger 0, finger 1 body ids.
        qpos_adr: ``qpos`` addresses of the finger joints (finger 0, finger 1).
        dof_adr: ``qvel`` addresses of the finger joints.
        geom_ids: geom id per box name.
        pad_geom_ids: pad 0 and pad 1 geom ids.
        tcp_site_id: TCP site id.
        tendon_id: jaw tendon id.
        actuator_id: jaw actuator id.
    """

    body_ids: tuple[int, ...]
    qpos_adr: tuple[int, int]
    dof_adr: tuple[int, int]
    geom_ids: dict[str, int]
    pad_geom_ids: tuple[int, int]
    tcp_site_id: int
    tendon_id: int
    actuator_id: int


def width_from_qpos(q0_m: float, q1_m: float) -> float:
    """Opening between the pads' inner faces in metres, from the two finger joint positions in metres."""
    return float(q0_m + q1_m)


def qpos_for_width(width_m: float) -> tuple[float, float]:
    """Finger joint positions (q0, q1) in metres that put the pads ``width_m`` apart, symmetrically."""
    return (width_m / 2.0, width_m / 2.0)


def ctrl_for_width(width_m: float, gripper: GripperSpec) -> float:
    """Jaw actuator ``ctrl`` for a target opening: the opening itself, clipped to the stroke."""
    if not math.isfinite(width_m):
        raise InputDataError(f"gripper width must be finite, got {width_m}")
    return gripper.clamp_width(width_m)


def configure_contact_options(spec: mujoco.MjSpec, timestep_s: float = TIMESTEP_S) -> None:
    """Set the global options the gripper's grasps were validated with, on the whole model.

    Elliptic friction cones, impratio 10, 10 no-slip iterations, the implicitfast integrator (the
    jaw actuator's damping is implicit there; explicit Euler is unstable with it) and the time step.

    Args:
        spec: the model being built.
        timestep_s: physics step in seconds; at most 2 ms, because the pads' solref time constant
            (4 ms) must be at least twice the step or MuJoCo silently softens the pads.

    Raises:
        ConfigError: ``timestep_s`` is not in (0, 0.002].
    """
    if not 0.0 < timestep_s <= PAD_SOLREF[0] / 2.0:
        raise ConfigError(
            f"timestep_s must be in (0, {PAD_SOLREF[0] / 2.0}] for the gripper pads' solref "
            f"{PAD_SOLREF}, got {timestep_s}"
        )
    spec.option.timestep = timestep_s
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = IMPRATIO
    spec.option.noslip_iterations = NOSLIP_ITERATIONS
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _add_box_geom(
    body: mujoco.MjsBody,
    name: str,
    T_body_box: NDArray[np.float64],
    half_extents_m: NDArray[np.float64],
    mass_kg: float,
    rgba: tuple[float, float, float, float],
) -> mujoco.MjsGeom:
    geom = body.add_geom()
    geom.name = name
    geom.type = mujoco.mjtGeom.mjGEOM_BOX
    geom.size = np.asarray(half_extents_m, dtype=float)
    geom.pos = T_body_box[:3, 3]
    geom.quat = quat_wxyz_from_matrix(T_body_box[:3, :3])
    geom.mass = mass_kg
    geom.rgba = rgba
    ROBOT.apply(geom)
    return geom


def add_gripper(
    spec: mujoco.MjSpec,
    parent: mujoco.MjsBody,
    gripper: GripperSpec,
    prefix: str = "gripper/",
) -> GripperHandles:
    """Build the gripper under ``parent``, whose frame is the robot flange (z = approach axis).

    Adds the palm and finger bodies and geoms, the finger slide joints, the TCP site, the jaw tendon,
    the symmetry equality and the jaw actuator. Call :func:`configure_contact_options` on the spec
    too. The fingers start closed (qpos 0); set an opening with :func:`set_width_qpos`.

    Args:
        spec: the model being built (owner of ``parent``).
        parent: flange body.
        gripper: dimensions and physical parameters.
        prefix: prefix of every element name.

    Returns:
        The names of the elements, to resolve after compiling.

    Raises:
        ConfigError: a non-positive force or closing speed in ``gripper``.
    """
    if gripper.max_force_n <= 0.0 or gripper.closing_speed_m_s <= 0.0:
        raise ConfigError(
            f"gripper '{gripper.name}' needs positive max_force_n and closing_speed_m_s, got "
            f"{gripper.max_force_n} and {gripper.closing_speed_m_s}"
        )
    T_flange_tcp = gripper.T_flange_tcp
    boxes_tcp = {b.name: b for b in gripper.collision_boxes(0.0)}
    geom_names = {name: prefix + name for name in BOX_NAMES}

    palm = parent.add_body()
    palm.name = prefix + "palm"
    palm_box = boxes_tcp["palm"]
    _add_box_geom(
        palm,
        geom_names["palm"],
        T_flange_tcp @ palm_box.T_parent_box,
        palm_box.half_extents_m,
        gripper.palm_mass_kg,
        BODY_RGBA,
    )
    tcp = palm.add_site()
    tcp.name = prefix + "tcp"
    tcp.pos = T_flange_tcp[:3, 3]
    tcp.quat = quat_wxyz_from_matrix(T_flange_tcp[:3, :3])
    tcp.size = [0.005, 0.005, 0.005]
    tcp.group = 4  # hidden by default in the viewer

    # Finger bodies sit at the TCP with the TCP's orientation, so at qpos 0 (closed) their geoms are
    # the boxes of collision_boxes(0) in the TCP frame, and a joint displacement q moves the pad face
    # q away from the centre plane.
    finger_vol = gripper.finger_width_m * gripper.finger_thickness_m * gripper.finger_length_m
    pad_vol = gripper.finger_width_m * gripper.pad_thickness_m * gripper.pad_length_m
    pad_mass_kg = gripper.finger_mass_kg * pad_vol / (finger_vol + pad_vol)
    finger_bodies: list[str] = []
    finger_joints: list[str] = []
    for i, side in enumerate((1.0, -1.0)):
        body = palm.add_body()
        body.name = f"{prefix}finger{i}"
        body.pos = T_flange_tcp[:3, 3]
        body.quat = quat_wxyz_from_matrix(T_flange_tcp[:3, :3])
        joint = body.add_joint()
        joint.name = f"{prefix}finger{i}_joint"
        joint.type = mujoco.mjtJoint.mjJNT_SLIDE
        joint.axis = [0.0, side, 0.0]
        joint.range = [0.0, gripper.stroke_m / 2.0]
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        finger_box = boxes_tcp[f"finger{i}"]
        _add_box_geom(
            body,
            geom_names[f"finger{i}"],
            finger_box.T_parent_box,
            finger_box.half_extents_m,
            gripper.finger_mass_kg - pad_mass_kg,
            BODY_RGBA,
        )
        pad_box = boxes_tcp[f"pad{i}"]
        pad = _add_box_geom(
            body,
            geom_names[f"pad{i}"],
            pad_box.T_parent_box,
            pad_box.half_extents_m,
            pad_mass_kg,
            PAD_RGBA,
        )
        pad.friction = [gripper.pad_friction, PAD_TORSIONAL_FRICTION_M, PAD_ROLLING_FRICTION_M]
        pad.condim = PAD_CONDIM
        pad.solref = list(PAD_SOLREF)
        pad.priority = PAD_PRIORITY
        finger_bodies.append(body.name)
        finger_joints.append(joint.name)

    # Tendon length = q0 + q1 = opening, so the actuator works in opening metres and pushes each pad
    # with its full force: the grip force on the object equals the actuator force.
    tendon = spec.add_tendon()
    tendon.name = prefix + "jaw"
    for joint_name in finger_joints:
        tendon.wrap_joint(joint_name, 1.0)

    # Without the equality the fingers move independently and one can stall against the object while
    # the other keeps pushing it off-centre; with it they stay mirrored (q0 = q1).
    equality = spec.add_equality()
    equality.name = prefix + "symmetry"
    equality.type = mujoco.mjtEq.mjEQ_JOINT
    equality.objtype = mujoco.mjtObj.mjOBJ_JOINT
    equality.name1 = finger_joints[0]
    equality.name2 = finger_joints[1]
    eq_data = np.zeros_like(equality.data)
    eq_data[1] = 1.0  # polycoef: q0 = 0 + 1 * q1
    equality.data = eq_data
    # As stiff as the step allows: the default (20 ms) let gravity skew vertical fingers by 0.7 mm.
    equality.solref = list(EQUALITY_SOLREF)

    actuator = spec.add_actuator()
    actuator.name = prefix + "jaw"
    actuator.trntype = mujoco.mjtTrn.mjTRN_TENDON
    actuator.target = tendon.name
    actuator.set_to_position(kp=JAW_KP_N_M, kv=JAW_KV_N_S_M)
    actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    actuator.ctrlrange = [0.0, gripper.stroke_m]
    actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    actuator.forcerange = [-gripper.max_force_n, gripper.max_force_n]

    logger.debug("added gripper '%s' with prefix '%s'", gripper.name, prefix)
    return GripperHandles(
        prefix=prefix,
        palm_body=palm.name,
        finger_bodies=(finger_bodies[0], finger_bodies[1]),
        finger_joints=(finger_joints[0], finger_joints[1]),
        geoms=geom_names,
        pad_geoms=(geom_names["pad0"], geom_names["pad1"]),
        tcp_site=tcp.name,
        tendon=tendon.name,
        equality=equality.name,
        actuator=actuator.name,
    )


def set_width_qpos(
    model: mujoco.MjModel, data: mujoco.MjData, ids: GripperIds, gripper: GripperSpec, width_m: float
) -> None:
    """Teleport the fingers to an opening (qpos, zero qvel, ctrl holding it); call mj_forward after.

    Meant for resets and tests, not during a grasp: it ignores anything between the pads.
    """
    w = ctrl_for_width(width_m, gripper)
    for adr_q, adr_v, q in zip(ids.qpos_adr, ids.dof_adr, qpos_for_width(w), strict=True):
        data.qpos[adr_q] = q
        data.qvel[adr_v] = 0.0
    data.ctrl[ids.actuator_id] = w


class GripperController:
    """Opening commands for the simulated gripper, ramped at the hand's closing speed.

    The target set by :meth:`command_width` is reached by moving the actuator's ``ctrl`` at
    ``closing_speed_m_s`` in :meth:`step_ramp`, called once per physics step; the position actuator
    then squeezes an object between the pads with up to ``max_force_n`` (it saturates once ``ctrl`` is
    20 mm past the object's width).

    Args:
        model: compiled model containing the gripper.
        data: its data.
        handles: what :func:`add_gripper` returned.
        gripper_spec: the spec the gripper was built from.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        handles: GripperHandles,
        gripper_spec: GripperSpec,
    ) -> None:
        self.model = model
        self.data = data
        self.spec = gripper_spec
        self.ids = handles.resolve(model)
        self._gripper_geoms = frozenset(
            int(g) for g in np.flatnonzero(np.isin(model.geom_bodyid, self.ids.body_ids))
        )
        self._target_m = float(data.ctrl[self.ids.actuator_id])

    @property
    def target_width_m(self) -> float:
        """The commanded opening in metres."""
        return self._target_m

    @property
    def ctrl_width_m(self) -> float:
        """The opening the actuator currently aims at (the ramp's current value), in metres."""
        return float(self.data.ctrl[self.ids.actuator_id])

    def command_width(self, width_m: float) -> None:
        """Set the target opening in metres (clipped to the stroke; 0 closes fully).

        Raises:
            InputDataError: ``width_m`` is NaN or infinite.
        """
        self._target_m = ctrl_for_width(width_m, self.spec)

    def reset_width(self, width_m: float) -> None:
        """Teleport the fingers to an opening and make it the target (for resets, before stepping)."""
        self.command_width(width_m)
        set_width_qpos(self.model, self.data, self.ids, self.spec, self._target_m)

    def step_ramp(self, dt_s: float) -> None:
        """Move ``ctrl`` toward the target by at most ``closing_speed_m_s * dt_s``.

        Args:
            dt_s: time since the last call in seconds (the physics step when called every step).
        """
        if not dt_s >= 0.0:
            raise InputDataError(f"dt_s must be non-negative, got {dt_s}")
        ctrl = self.ctrl_width_m
        max_step = self.spec.closing_speed_m_s * dt_s
        self.data.ctrl[self.ids.actuator_id] = ctrl + float(
            np.clip(self._target_m - ctrl, -max_step, max_step)
        )

    def width_m(self) -> float:
        """Current opening between the pads' inner faces in metres, from the joint positions."""
        q0, q1 = (float(self.data.qpos[a]) for a in self.ids.qpos_adr)
        return width_from_qpos(q0, q1)

    def finger_speed_m_s(self) -> float:
        """Rate of change of the opening in m/s (negative while closing)."""
        return float(self.data.qvel[self.ids.dof_adr[0]] + self.data.qvel[self.ids.dof_adr[1]])

    def is_settled(self, speed_tol_m_s: float = 1e-3) -> bool:
        """Whether the ramp has reached the target and the jaws have stopped (at it or on an object)."""
        return self.ctrl_width_m == self._target_m and abs(self.finger_speed_m_s()) < speed_tol_m_s

    def pad_contacts(self) -> tuple[frozenset[int], frozenset[int]]:
        """Ids of the non-gripper geoms each pad (pad 0, pad 1) is in contact with now."""
        touched: tuple[set[int], set[int]] = (set(), set())
        pads = self.ids.pad_geom_ids
        ncon = self.data.ncon
        if ncon:
            geoms = self.data.contact.geom[:ncon]
            dists = self.data.contact.dist[:ncon]
            for (g1, g2), dist in zip(geoms, dists, strict=True):
                if dist > 0.0:  # inside the margin but not touching
                    continue
                for k in (0, 1):
                    if g1 == pads[k] and g2 not in self._gripper_geoms:
                        touched[k].add(int(g2))
                    elif g2 == pads[k] and g1 not in self._gripper_geoms:
                        touched[k].add(int(g1))
        return frozenset(touched[0]), frozenset(touched[1])

    def touched_bodies(self) -> frozenset[int]:
        """Ids of the bodies both pads touch (a body held between the jaws)."""
        c0, c1 = self.pad_contacts()
        body_of = self.model.geom_bodyid
        return frozenset(int(body_of[g]) for g in c0) & frozenset(int(body_of[g]) for g in c1)

    def is_grasping(self) -> bool:
        """Whether both pads touch the same non-gripper body, i.e. something is held between them."""
        return bool(self.touched_bodies())
