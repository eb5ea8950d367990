"""How the arm gets to a pregrasp beside the moving clutter: when it leaves, and which way it goes.

The paper's execution swings to the pregrasp at once, in joint space, and waits there for the
object. Beside a belt that brings the clutter on, both halves of that lose grasps the motion check
would otherwise pass (measured on P3-C1-A4 at 5.5 cm/s, every move to a pregrasp of the first
target blocked: 69 of 117 in the swing, its fingers through the top of a tall box, 22 in a wait of
10-14 s that the target ran into):

- **Leave late.** The arm stands where it is (above the clutter after the local view, or above the
  box after a placing) until the move would bring it to the pregrasp ``max_wait_s`` before the
  approach starts, so the objects have no time to run into the waiting hand.
- **Go over.** When the direct swing is blocked, the arm swings to a pose above the pregrasp with the
  hand's lowest point clear of the clutter's top, and descends along a straight line to it.

Both are settings of :class:`RouteConfig`, off by default (its docstring gives the A/B).
Each candidate :class:`PregraspRoute` is checked against the clutter as a whole (standing, moving,
waiting) by the caller, which executes the first that is clear.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from beltgrasp.robot.cartesian import UnreachableError, linear_path
from beltgrasp.robot.kinematics import UR5eKinematics
from beltgrasp.robot.trajectory import JointLimits, JointTrajectory, plan_point_to_point

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PregraspRoute:
    """One way to a pregrasp.

    Attributes:
        depart_s: world time at which the arm leaves (it stands still until then).
        legs: the motions in turn, the first starting at the arm's configuration.
        via: "direct" (one joint-space swing) or "over" (a swing to above the pregrasp, then a
            straight descent).
    """

    depart_s: float
    legs: tuple[JointTrajectory, ...]
    via: str

    @property
    def motion_s(self) -> float:
        """Time in motion, seconds (the stand before leaving not counted)."""
        return float(sum(leg.duration_s for leg in self.legs))

    @property
    def end(self) -> FloatArray:
        """The configuration at the pregrasp (6,)."""
        return self.legs[-1].end

    def trajectory(self, now_s: float, until_s: float) -> JointTrajectory:
        """The whole route from ``now_s`` as one trajectory: standing until it leaves, the legs, and
        standing at the pregrasp until ``until_s`` (what the motion check tests)."""
        stand = self.depart_s - now_s
        traj = JointTrajectory.hold(self.legs[0].start, stand if stand > 1e-3 else 0.0)
        for leg in self.legs:
            traj = traj.then(leg)
        hold = until_s - (now_s + traj.duration_s)
        if hold > 1e-3:
            traj = traj.then(JointTrajectory.hold(traj.end, hold))
        return traj


@dataclass(frozen=True)
class RouteConfig:
    """How routes to a pregrasp are made (:mod:`beltgrasp.pipeline.pregrasp_route`).

    The defaults are the earlier behaviour (leave at once, the direct swing only, stay between
    states). With all three on, and the planner's ``requeue_blocked``, the two episodes they were
    made on (P3-C1-A4, P2-C5-A6 at 5.5 cm/s) place 2 of 2 where the defaults place 0 and 1; on 60
    episodes (P1-P3 x C1-C5 x A3,A6, both speeds, CPU-timed) they performed 66 of 90 targets where
    the defaults performed 72, but two runs of the defaults differed by 3 on 28 of them: the A/B
    does not tell them apart. With the clock frozen (``compute_time_scale = 0``, so that two arms
    differ by the settings alone; at e13d778's behaviour), ``max_wait_s = 1``, ``over``,
    ``step_up_m = 0.05`` and ``requeue_blocked`` performed 55 of 60 targets with 49 successes on
    P1-P3 x C1-C5 x A1-A2 at 5.5 cm/s, the defaults 52 and 46: 3 episodes better, none worse. At
    11 cm/s, the same 30 scenarios and clock at cf2f941: 26 of 30 performed with 25 successes, the
    defaults 25 and 21 (4 episodes gained a success; P1-C3-A1 performed nothing where the defaults'
    one grasp was a collision). With compute on the clock (``--time-measure process``, the same 60
    episodes at both speeds, cf2f941), they performed 78 of 90 targets against 71, but with 63
    successes against 62: at 5.5 cm/s 52 performed and 42 successes against 46 and 42, with 8
    misses and collisions against 3. More grasps, not more objects placed: off until a full sweep
    says otherwise.

    Attributes:
        max_wait_s: the arm leaves so as to reach the pregrasp at most this long before the approach
            (at least the closed loop's look window: the look happens in the last part of the wait).
            ``inf`` (default): leave at once, as the paper does.
        over: whether a blocked direct swing may be replaced by a swing over the pregrasp and a
            straight descent.
        over_clearance_m: above the pregrasp, the hand's lowest point is this far above the clutter's
            top.
        descent_speed_m_s: the straight descent's speed (the joint limits may slow it), and the
            step up's.
        step_up_m: a hand left in the clutter's way between future states (a rejected grasp, a
            move too late for its state) rises over the clutter, by at least this
            (``ClosedLoopActions.give_way``; 0, the default: it stays).
    """

    max_wait_s: float = math.inf
    over: bool = False
    over_clearance_m: float = 0.04
    descent_speed_m_s: float = 0.3
    step_up_m: float = 0.0

    def __post_init__(self) -> None:
        if not self.max_wait_s > 0.0:
            raise ValueError(f"max_wait_s must be positive (inf: leave at once), got {self.max_wait_s}")
        if self.over_clearance_m < 0.0 or self.step_up_m < 0.0 or not self.descent_speed_m_s > 0.0:
            raise ValueError("over_clearance_m and step_up_m must be >= 0, and descent_speed_m_s > 0")


def candidate_routes(
    kinematics: UR5eKinematics,
    limits: JointLimits,
    q_now_rad: FloatArray,
    q_pregrasp_rad: FloatArray,
    T_world_pregrasp: FloatArray,
    now_s: float,
    approach_starts_s: float,
    lowest_offset_m: float,
    clutter_top_z_m: float,
    config: RouteConfig,
) -> Iterator[PregraspRoute]:
    """The routes to try, best first: the direct swing, then the one over the pregrasp.

    Args:
        kinematics: the arm.
        limits: its joint limits.
        q_now_rad: where it is (6,).
        q_pregrasp_rad: the pregrasp's IK solution (6,).
        T_world_pregrasp: the pregrasp TCP pose (4, 4).
        now_s: world time now.
        approach_starts_s: world time the approach from the pregrasp starts.
        lowest_offset_m: the hand's lowest point below the TCP at the pregrasp's orientation (<= 0).
        clutter_top_z_m: the highest point of the clutter.
        config: the settings.

    Routes leave at once when the move would not arrive before ``approach_starts_s - max_wait_s``.
    The route over is made only where it rises at least 2 cm above the pregrasp (lower, it is the
    direct one) and its descent is reachable along a straight line.
    """
    q_now = np.asarray(q_now_rad, dtype=float)
    direct = plan_point_to_point(q_now, q_pregrasp_rad, limits)
    yield PregraspRoute(_departure(now_s, approach_starts_s, direct.duration_s, config), (direct,), "direct")
    if not config.over:
        return
    z_over = clutter_top_z_m + config.over_clearance_m - lowest_offset_m
    rise = z_over - float(T_world_pregrasp[2, 3])
    if rise < 0.02:
        return
    T_over = np.array(T_world_pregrasp, dtype=float)
    T_over[2, 3] = z_over
    q_over = kinematics.ik_nearest(T_over, q_pregrasp_rad)
    if q_over is None:
        return
    try:
        descent = linear_path(
            kinematics, q_over, T_world_pregrasp, rise / config.descent_speed_m_s, limits=limits
        )
    except UnreachableError:
        return
    swing = plan_point_to_point(q_now, q_over, limits)
    motion_s = swing.duration_s + descent.duration_s
    yield PregraspRoute(_departure(now_s, approach_starts_s, motion_s, config), (swing, descent), "over")


def _departure(now_s: float, approach_starts_s: float, motion_s: float, config: RouteConfig) -> float:
    """When to leave: to arrive ``max_wait_s`` before the approach, or now when that is past."""
    return max(now_s, approach_starts_s - config.max_wait_s - motion_s)


def hand_lowest_offset_m(corners_tcp: FloatArray, R_world_tcp: FloatArray) -> float:
    """How far (m, <= 0 when below) the lowest of the hand's corners (k, 3, TCP frame) lies from the
    TCP in world z, for a TCP turned by ``R_world_tcp`` (3, 3)."""
    z = np.asarray(corners_tcp, dtype=float) @ np.asarray(R_world_tcp, dtype=float)[2, :]
    return float(min(z.min(), 0.0))
