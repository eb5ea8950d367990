"""The robot's actions of the task cycle on a World: pregrasp, approach and close, lift and place, recover."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator

import numpy as np
from numpy.typing import NDArray

from beltgrasp.cell import BoxConfig
from beltgrasp.errors import ArmStoppedError
from beltgrasp.geometry.se3 import make_transform
from beltgrasp.grasping.dynamic_planner import GraspDecision
from beltgrasp.grasping.load_clearance import box_load_points_tcp
from beltgrasp.interfaces import World
from beltgrasp.pipeline.carry import choose_drop_move, levelled
from beltgrasp.pipeline.config import PipelineConfig
from beltgrasp.pipeline.stages import TaskCycleError, kinematics_for
from beltgrasp.robot.cartesian import UnreachableError, linear_path, rise_path
from beltgrasp.robot.trajectory import JointTrajectory, plan_point_to_point

log = logging.getLogger(__name__)


class WorldGraspActions:
    """Algorithm 1's robot actions on a World, as the paper executes them (open loop after ``t_2``):
    pregrasp motions, a wait, the approach and the close (tracking the belt)."""

    def __init__(self, world: World, speed_m_s: float, config: PipelineConfig) -> None:
        self.world = world
        self.kin = kinematics_for(world)
        self.speed_m_s = speed_m_s
        self.cfg = config
        self.last_phase: dict[str, float] = {}

    def joint_positions(self) -> NDArray[np.float64]:
        return self.world.arm.joint_positions()

    checks_motions = False
    """The paper's execution does not check moves against the clutter."""

    open_while_approaching = False
    """The paper's execution sets the opening before it approaches."""

    def path_is_clear(
        self,
        T_world_grasp: NDArray[np.float64],
        q_grasp_rad: NDArray[np.float64],
        width_m: float,
        t_close_s: float,
    ) -> bool:
        """The paper's execution does not check the joint move to a pregrasp."""
        return True

    def arrival_s(self, T_world_grasp: NDArray[np.float64]) -> float | None:
        """The paper's execution measures its motion time once it has moved."""
        return None

    def wait_for_object(
        self, wait_s: float, T_world_grasp: NDArray[np.float64], width_m: float, t_close_s: float
    ) -> GraspDecision:
        """The paper's execution waits for the object and executes the planned grasp."""
        self.world.clock.wait(wait_s, "wait_for_object")
        self.raise_if_stopped()
        return GraspDecision(T_world_grasp, width_m)

    def give_way(self) -> None:
        """The paper's execution stays where it is between future states."""

    def raise_if_stopped(self) -> None:
        """Raise the protective stop that came while the arm stood still (the belt pushed an
        object into the waiting hand): the attempt ends as a collision, as one during a motion does.

        Raises:
            ArmStoppedError: the arm is stopped.
        """
        fault = self.world.arm.fault
        if fault is not None:
            raise fault

    def pregrasp_of(self, T_world_grasp: NDArray[np.float64]) -> NDArray[np.float64]:
        back = self.cfg.static.pregrasp_distance_m
        T = np.array(T_world_grasp, dtype=float)
        T[:3, 3] -= back * T[:3, 2]
        return T

    def pregrasp_candidates(self, T_world_grasp: NDArray[np.float64]) -> Iterator[NDArray[np.float64]]:
        """The pregrasps to wait at for this grasp, the preferred first (here only the planner's)."""
        yield self.pregrasp_of(T_world_grasp)

    def pregrasp_ik(
        self, T_world_grasp: NDArray[np.float64], q_grasp_rad: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The first of :meth:`pregrasp_candidates` in reach on the grasp's own IK branch, with its
        joint solution: within ``max_approach_turn_rad`` (every joint) of ``q_grasp_rad``, so the
        straight approach stays on one branch. None where no candidate is."""
        limit = self.cfg.execution.max_approach_turn_rad
        for T_pre in self.pregrasp_candidates(T_world_grasp):
            q_pre = self.kin.ik_nearest(T_pre, q_grasp_rad)
            if q_pre is not None and float(np.max(np.abs(q_pre - q_grasp_rad))) <= limit:
                return T_pre, q_pre
        return None

    def pre_close_width(self, width_m: float) -> float:
        """The opening before closing: the grasp width plus the planner's clearance on each side."""
        return self.world.gripper.spec.clamp_width(width_m + 2.0 * self.cfg.static.pre_close_clearance_m)

    def move_to_pregrasp(
        self, T_world_grasp: NDArray[np.float64], q_grasp_rad: NDArray[np.float64], width_m: float
    ) -> float:
        found = self.pregrasp_ik(T_world_grasp, q_grasp_rad)
        if found is None:
            raise UnreachableError("pregrasp out of reach on the grasp's IK branch")
        traj = plan_point_to_point(self.world.arm.joint_positions(), found[1], self.world.arm.limits)
        # The hand pre-shapes to the grasp's opening while the arm moves.
        self.world.gripper.open(self.pre_close_width(width_m), blocking=False)
        self.world.arm.move(traj, "motion:to_pregrasp")
        return traj.duration_s

    def approach_path(self, T_world_grasp: NDArray[np.float64], approach_s: float) -> JointTrajectory:
        """The straight approach from here to the grasp (``approach_s`` long, or longer where the
        joint limits stretch it)."""
        return linear_path(self.kin, self.world.arm.joint_positions(), T_world_grasp, approach_s)

    def approach_and_grasp(
        self, T_world_grasp: NDArray[np.float64], width_m: float, approach_s: float
    ) -> None:
        w = self.world
        spec = w.gripper.spec
        open_w = self.pre_close_width(width_m)
        if abs(w.gripper.width_m() - open_w) > 0.003:
            # The closed loop opens while it descends (its timing is planned to the closing); the
            # paper's execution opens first.
            w.gripper.open(open_w, blocking=not self.open_while_approaching)
        path = self.approach_path(T_world_grasp, approach_s)
        w.arm.move(path, "motion:approach")
        follow_end_s = None
        if self.cfg.execution.track_belt_while_closing and self.speed_m_s > 0.0:
            close_s = (open_w - max(width_m - 0.01, 0.0)) / spec.closing_speed_m_s + 0.2
            T_follow = np.array(T_world_grasp, dtype=float)
            T_follow[0, 3] += self.speed_m_s * close_s
            try:
                follow_end_s = w.arm.start(linear_path(self.kin, w.arm.joint_positions(), T_follow, close_s))
            except UnreachableError:
                log.debug("cannot follow the belt while closing; closing in place")
        w.gripper.close()
        if follow_end_s is not None:
            w.clock.wait_until(follow_end_s, "motion:follow_belt")


def lift_and_place(
    world: World,
    config: PipelineConfig,
    on_lifted: Callable[[], None] | None = None,
    times: dict[str, float] | None = None,
    slot: int = 0,
    load_points_tcp: NDArray[np.float64] | None = None,
    carry: dict[str, float | int | bool] | None = None,
) -> dict[str, float]:
    """Lift straight up, carry to the box, open; returns the phase end times (world clock).

    ``times`` (optional) is filled as the phases end, so a caller keeps them when a phase fails
    (a protective stop on the way to the box). ``slot`` picks where in the box the object is let
    go (:func:`drop_point`): the objects placed before may stand above the rim. ``load_points_tcp``
    (K, 3) is the held object in the TCP frame, which the carry keeps the arm's links clear of
    (:mod:`.carry`); None stands a box as wide as the jaws' opening, down to the belt, in for it.
    ``carry`` (optional) is filled with the chosen move's ``clearance_m`` (free space between the
    links and the load), ``candidate`` (0: the drop configuration nearest the swung pose) and
    ``clear`` (False: no move kept the asked clearance, and the clearest was taken).
    """
    kin = kinematics_for(world)
    ex = config.execution
    times = times if times is not None else {}
    belt, box = world.cell.belt, world.cell.box
    T = kin.tcp_pose(world.arm.joint_positions())
    # The object hangs below the TCP by the TCP's height above the belt at closing.
    clear_z = box.rim_z_m + (T[2, 3] - belt.top_z_m) + ex.rim_clearance_m
    rise_m = max(ex.lift_m, clear_z - T[2, 3])
    lift_s = ex.lift_s * rise_m / ex.lift_m
    # Straight up; where the arm cannot (measured, P2-C5-A1: a hand low at the edge of the reach, the
    # straight way up ending 3.5 cm above the belt), the ways a retreat from a collision takes.
    try:
        _back_up(world, config, rise_m, lift_s, "motion:lift")
    except TaskCycleError as exc:
        raise TaskCycleError(f"the held object cannot be lifted out of the clutter: {exc}") from exc
    times["lifted_s"] = world.clock.now_s()
    if on_lifted is not None:
        on_lifted()
    drop_z = max(box.floor_z_m + ex.drop_height_m, clear_z)
    T_drop = make_transform(np.diag([1.0, -1.0, -1.0]), [*drop_point(box, slot), drop_z])
    limits = world.arm.limits.scaled(ex.carry_speed_fraction)
    # Swing over on the base joint alone, so the arm keeps the lifted pose's shape: a straight
    # joint-space move to the drop pose folds the elbow and the forearm can hit the held object
    # (measured: a 9 cm can knocked out of the grip at the end of the carry).
    q = world.arm.joint_positions()
    tcp = kin.tcp_pose(q)[:3, 3] - world.arm.T_world_base[:3, 3]
    target = np.asarray(T_drop[:3, 3]) - world.arm.T_world_base[:3, 3]
    swing = math.atan2(target[1], target[0]) - math.atan2(tcp[1], tcp[0])
    swing = (swing + math.pi) % (2.0 * math.pi) - math.pi
    q_swung = q.copy()
    q_swung[0] += swing
    world.arm.move(plan_point_to_point(q, q_swung, limits), "motion:carry")
    # Then straight to the point above the box with the hand's orientation kept: a fixed drop
    # orientation made the nearest IK solution a looping move whose wrist turn flung the object
    # out of the jaws (measured: a 9 cm can, the jaws forced open to 0.17 m).
    # Its IK solution is the one nearest the swung pose whose move keeps the links off the load;
    # failing that, the hand levelled, then the fixed drop orientation.
    if load_points_tcp is None:
        load_points_tcp = box_load_points_tcp(world.gripper.width_m(), T[2, 3] - belt.top_z_m)
    # The slot's drop point first, then the box's other drop points (measured, P2-C2-A4: the slot's
    # pose was out of reach from the swung arm).
    first = slot % len(_DROP_SLOTS)
    q_swung = world.arm.joint_positions()
    R_swung = kin.tcp_pose(q_swung)[:3, :3]
    drop = None
    for s in [first] + [s for s in range(len(_DROP_SLOTS)) if s != first]:
        T_drop = make_transform(np.diag([1.0, -1.0, -1.0]), [*drop_point(box, s), drop_z])
        T_keep = make_transform(R_swung, T_drop[:3, 3])
        drop = choose_drop_move(
            kin,
            q_swung,
            [T_keep, levelled(T_keep), T_drop],
            load_points_tcp,
            limits,
            config.static.link_radius_m,
            ex.load_clearance_m,
        )
        if drop is not None:
            if s != first:
                log.warning("carry: drop point %d is out of reach; letting go over drop point %d", first, s)
            break
    if drop is None:
        raise TaskCycleError(
            f"no drop pose above the box is in reach of the carried arm (the box's centre at x = "
            f"{box.center_x_m:.2f} m, y = {box.center_y_m:.2f} m, {len(_DROP_SLOTS)} drop points tried); "
            "move the box nearer the robot's base in the cell description ([cell.box] center_x_m, "
            "center_y_m)"
        )
    if carry is not None:
        carry.update(clearance_m=round(drop.clearance_m, 4), candidate=drop.rank, clear=drop.clear)
    world.arm.move(drop.trajectory, "motion:carry")
    times["carried_s"] = world.clock.now_s()
    world.gripper.open()
    times["released_s"] = world.clock.now_s()
    return times


_DROP_SLOTS = ((0.0, 0.0), (1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))
"""The box's drop points, as shares of a quarter of its inner size from its centre: the centre,
then the corners of its middle half in turn."""


def drop_point(box: BoxConfig, slot: int) -> tuple[float, float]:
    """Where (x, y, world) the ``slot``-th object is let go: the first one over the box's centre,
    the next ones over its quadrants in turn, away from what was dropped before."""
    sx, sy = _DROP_SLOTS[slot % len(_DROP_SLOTS)]
    return (
        box.center_x_m + sx * box.inner_size_m[0] / 4.0,
        box.center_y_m + sy * box.inner_size_m[1] / 4.0,
    )


def recover_from_stop(world: World, config: PipelineConfig) -> None:
    """After a protective stop: unlock the arm, back straight up out of the clutter, open the hand.

    Backing away comes first: the hand rests on what it hit, and opening the jaws there would push
    into it again. If backing away stops the arm too (the fingers drag what they touch), the jaws
    are opened and the arm backs away once more.

    Raises:
        TaskCycleError: the arm cannot be moved clear (the cycle cannot go on safely).
    """
    for tries_left in (1, 0):
        world.arm.clear_fault()
        try:
            _back_up(world, config)
            break
        except ArmStoppedError as exc:
            if tries_left == 0:
                raise TaskCycleError(
                    f"the arm stopped again while backing away from a collision: {exc}"
                ) from exc
            log.warning("the arm stopped while backing away (%s); opening the jaws and trying again", exc)
            world.arm.clear_fault()
            world.gripper.open()
    world.gripper.open()


def _retreat_in_joint_space(
    world: World, config: PipelineConfig, q: NDArray[np.float64], why: str, label: str = "motion:retreat"
) -> None:
    """The last way out, where no straight line leaves (a stretched arm over the box, its reach ending
    a few centimetres up): a joint move, slow, to a pose up to ``retreat_m`` higher and drawn in
    towards the base, the nearest IK solution of the first that has one.

    Raises:
        TaskCycleError: none of those poses is reachable near ``q``.
    """
    kin = kinematics_for(world)
    ex = config.execution
    T = kin.tcp_pose(q)
    towards_base = np.asarray(kin.T_world_base[:2, 3], dtype=float) - T[:2, 3]
    towards_base /= max(float(np.linalg.norm(towards_base)), 1e-9)
    for rise in (ex.retreat_m, 0.5 * ex.retreat_m):
        for draw_in in (0.0, 0.05, 0.10):
            T_c = T.copy()
            T_c[2, 3] += rise
            T_c[:2, 3] += draw_in * towards_base
            q_c = kin.ik_nearest(T_c, q)
            if q_c is None or float(np.max(np.abs(q_c - q))) > _MAX_RETREAT_JOINT_RAD:
                continue
            log.warning(
                "no straight way back from the collision (%s); a joint move %.0f mm up and %.0f mm in",
                why,
                1e3 * rise,
                1e3 * draw_in,
            )
            world.arm.move(plan_point_to_point(q, q_c, world.arm.limits.scaled(0.5)), label)
            return
    raise TaskCycleError(f"the arm cannot back away from the collision: {why}")


# A retreat that would turn a joint further than this is a swing, not a retreat.
_MAX_RETREAT_JOINT_RAD = 0.8


def _back_up(
    world: World,
    config: PipelineConfig,
    rise_m: float | None = None,
    duration_s: float | None = None,
    label: str = "motion:retreat",
) -> None:
    """Move the TCP straight up by ``rise_m`` (the retreat height by default; drawn in towards the
    base where the arm's reach ends, see :func:`.rise_path`); where the arm cannot start straight up
    (an IK branch ends a few centimetres up, measured beside a wrist singularity), back out along the
    approach axis, the way the hand came in, and rise from there as far as the arm allows; failing
    that, a joint move up and in (:func:`_retreat_in_joint_space`).

    Raises:
        TaskCycleError: none of those ways out is open.
    """
    kin = kinematics_for(world)
    ex = config.execution
    rise_m = ex.retreat_m if rise_m is None else rise_m
    duration_s = ex.lift_s * rise_m / ex.lift_m if duration_s is None else duration_s
    q = world.arm.joint_positions()
    try:
        world.arm.move(rise_path(kin, q, rise_m, duration_s), label)
        return
    except UnreachableError as exc:
        up_exc = exc
    T = kin.tcp_pose(q)
    T_out = T.copy()
    T_out[:3, 3] -= ex.retreat_m * T[:3, 2]
    if T_out[2, 3] < T[2, 3] - 1e-3:
        _retreat_in_joint_space(world, config, q, f"{up_exc}", label)
        return
    try:
        world.arm.move(linear_path(kin, q, T_out, duration_s), label)
    except UnreachableError as exc:
        _retreat_in_joint_space(world, config, q, f"{up_exc}; nor back along the approach: {exc}", label)
        return
    log.info("backed out along the approach (straight up was out of reach: %s)", up_exc)
    try:
        world.arm.move(
            rise_path(kin, world.arm.joint_positions(), rise_m, duration_s, min_straight_m=0.0), label
        )
    except UnreachableError:
        log.info("no rise after backing out along the approach; the arm stays there")
