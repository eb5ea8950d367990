"""Closed-loop execution: track every object, look again from the pregrasp, check, then close.

The paper's execution is open loop after ``t_2``: ``p_n = p_2 + v·Δt`` and nothing looks again. Here:

1. **Tracks** (:mod:`beltgrasp.pipeline.tracked_clutter`). Every planned object gets a
   constant-velocity Kalman track of its planar pose (:mod:`beltgrasp.perception.object_tracking`),
   started from its registered pose at the global view and the belt-speed estimate, updated by the
   local view's leading edge at ``t_2``. Algorithm 1's prediction for the target is its track's.
2. **A clear move.** Before the arm swings to a pregrasp, the joint motion is checked against every
   object's predicted place along it (:mod:`beltgrasp.grasping.motion_check`); a blocked grasp gives
   way to the next nearest.
3. **Look again.** While the hand waits at the pregrasp, depth frames of the wrist camera are cut
   around the target's predicted pose (:mod:`beltgrasp.perception.pregrasp_view`) and the reference
   model is re-registered to them (:mod:`beltgrasp.matching.reregistration`); each result updates the
   track.
4. **Correct and check.** The grasp is moved with the target (x, y, yaw) to where the track puts it at
   closing, and checked against what the camera saw (:mod:`beltgrasp.grasping.verification`): both jaws
   on observed surface, the target between them, no neighbour in the fingers' sweep. A grasp that
   fails is not executed; Algorithm 1 takes the next.
5. **Notice a miss** (the cycle, :mod:`beltgrasp.pipeline.cycle`): jaws closed well below the planned
   width closed on nothing; the hand backs off and the target is tried again while the belt allows.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.se3 import invert
from beltgrasp.grasping.arm_geometry import hand_at_width, hand_corners_tcp
from beltgrasp.grasping.dynamic_planner import GraspDecision
from beltgrasp.grasping.motion_check import motion_is_clear
from beltgrasp.grasping.static_types import FROM_ABOVE_APPROACH_Z
from beltgrasp.grasping.verification import verify_grasp
from beltgrasp.matching.reregistration import reregister
from beltgrasp.perception.clutter_shift import fit_clutter_shift
from beltgrasp.perception.object_track_types import PoseMeasurement
from beltgrasp.perception.pregrasp_view import cut_out_target, predicted_box, tcp_at_capture
from beltgrasp.pipeline.actions import WorldGraspActions
from beltgrasp.pipeline.pregrasp_route import PregraspRoute, candidate_routes, hand_lowest_offset_m
from beltgrasp.pipeline.tracked_clutter import TrackedClutter, TrackedObject
from beltgrasp.robot.camera_poses import camera_housing_box
from beltgrasp.robot.cartesian import UnreachableError, rise_path
from beltgrasp.robot.gripper import Box
from beltgrasp.robot.trajectory import JointTrajectory, plan_point_to_point

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


class ClosedLoopActions(WorldGraspActions):
    """Algorithm 1's robot actions with the loop closed (see the module docstring).

    Attributes:
        log: per attempt, what the loop saw and decided: re-registrations, the correction and the
            check of the executed grasp (JSON-able).
    """

    def __init__(self, loop: TrackedClutter, name: str) -> None:
        super().__init__(loop.world, loop.speed_m_s, loop.config)
        self.loop = loop
        self.name = name
        self.log: dict[str, Any] = {
            "reregistrations": [],
            "blocked_moves": 0,
            "blocked_by": {},
            "checks": [],
        }
        self._approach: tuple[FloatArray, JointTrajectory] | None = None
        self._route: tuple[FloatArray, PregraspRoute] | None = None

    checks_motions = True
    """Every move to a pregrasp is checked against the clutter's predicted places."""

    open_while_approaching = True
    """The opening (widened for the object as seen) is set during the approach, which is timed to
    end as the target arrives."""

    # -- where to wait ---------------------------------------------------------------------------------
    def backoff_m(self, T_world_grasp: FloatArray) -> float:
        """How far back along the approach the hand waits: the planner's back-off, or further for a grasp
        from above, so that the fingertips clear the top of the clutter passing under the waiting hand
        (a tall object grasped at mid-height would otherwise run into the fingers).

        Tried and not kept (3bc9bbb): the top of the objects in the hand's lane only (those reaching
        across the belt into the open fingers' footprint at the pregrasp), which lowered the waits
        of P2-C4-A6's box from 20 cm to 9-13 cm back. In a partial sweep the targets then ran into
        the fingers of a hand left at a rejected pregrasp (P1-C3-A4 and -A9 at 5.5 cm/s, protective
        stops on the bottles), which stays there between states unless ``route.step_up_m`` is set.
        """
        d = self.cfg.static.pregrasp_distance_m
        a_z = float(T_world_grasp[2, 2])
        if a_z > FROM_ABOVE_APPROACH_Z:
            return self._side_backoff_m(T_world_grasp) if self.cfg.closed_loop.side_clear_of_target else d
        spec = self.world.gripper.spec
        lowest_at_grasp = float(T_world_grasp[2, 3]) + a_z * spec.fingertip_z_m
        top = self.loop.clutter_top_z_m(self.world.clock.now_s())
        need = (top + self.cfg.closed_loop.hover_clearance_m - lowest_at_grasp) / -a_z
        return float(min(max(d, need), self.cfg.closed_loop.max_backoff_m))

    def _side_backoff_m(self, T_world_grasp: FloatArray) -> float:
        """A side grasp's back-off that keeps the waiting fingertips ``hover_clearance_m`` out of the
        target's lane: the belt moves the target along x only, so across the belt (the approach with
        its x part taken out) the target's near face stays where it is, and the hand waiting beside
        the lane is not run into (measured: P3-C1-A4 at 5.5 cm/s, the first box's side grasps at the
        planner's 8 cm were blocked at state after state, the fingers on the target 1-10 s before the
        approach). An approach mostly along the belt keeps the planner's back-off."""
        d = self.cfg.static.pregrasp_distance_m
        a = T_world_grasp[:3, 2]
        across = np.array([0.0, a[1], a[2]])
        share = float(np.linalg.norm(across))
        if share < 0.5:
            return d
        across /= share
        points = self.loop.object_points_at(self.name, self.world.clock.now_s())
        near_face = float(np.min((points - T_world_grasp[:3, 3]) @ across))
        tip = self.world.gripper.spec.fingertip_z_m
        need = tip - (near_face - self.cfg.closed_loop.hover_clearance_m) / share
        return float(min(max(d, need), self.cfg.closed_loop.max_backoff_m))

    def pregrasp_of(self, T_world_grasp: FloatArray, backoff_m: float | None = None) -> FloatArray:
        """The pose to wait at: backed off along the approach (:meth:`backoff_m`, unless given) and
        upstream by the belt's travel during the approach, so the descent runs with the object:
        straight down its approach axis in the object's frame, not onto it from the side."""
        T = np.array(T_world_grasp, dtype=float)
        back = self.backoff_m(T_world_grasp) if backoff_m is None else backoff_m
        T[:3, 3] -= back * T[:3, 2]
        T[0, 3] -= self.speed_m_s * self.cfg.dynamic.approach_s
        return T

    def pregrasp_candidates(self, T_world_grasp: FloatArray) -> Iterator[FloatArray]:
        """The full back-off first, then shorter ones down to the planner's.

        A steep grasp whose back-off clears the clutter's top reaches far out along a tilted approach,
        and there the pregrasp can be out of reach while the grasp is not (P1-C3-A6 at 5.5 cm/s: the
        first bottle's 23 grasps, tilted 68° from the vertical, wanted the 0.2 m cap and had no IK
        solution there; their pregrasps at the planner's 8 cm were out of reach too, so the fallback
        did not save that bottle). A shorter wait
        lets the passing clutter nearer the fingers, which the route's check of the wait covers.

        Off by default (``closed_loop.backoff_fallback``): in P2-C1-A3 at 5.5 cm/s it made 18 grasps
        of the first bottle feasible at the first state where none had been; the move there came too
        late for the state, and from that lower wait every later route ran into the bottle (at three
        states before, the hand went at the seventh and placed it)."""
        full = self.backoff_m(T_world_grasp)
        if not self.cfg.closed_loop.backoff_fallback:
            yield self.pregrasp_of(T_world_grasp, full)
            return
        shortest = self.cfg.static.pregrasp_distance_m
        steps = max(1, int(np.ceil((full - shortest) / self.cfg.closed_loop.backoff_step_m)))
        for back in np.linspace(full, shortest, steps + 1) if full > shortest else (full,):
            yield self.pregrasp_of(T_world_grasp, float(back))

    # -- the move to a pregrasp ------------------------------------------------------------------------
    def path_is_clear(
        self, T_world_grasp: FloatArray, q_grasp_rad: FloatArray, width_m: float, t_close_s: float
    ) -> bool:
        """Whether some route from here to this grasp's pregrasp (:mod:`.pregrasp_route`: leaving
        late, directly or over the pregrasp), with the stand before it and the wait after it until
        the approach, keeps clear of every object (the belt brings them on). The first clear route
        is kept for :meth:`move_to_pregrasp`."""
        self._route = None
        found = self.pregrasp_ik(T_world_grasp, q_grasp_rad)
        if found is None:
            return False
        T_pre, q_pre = found
        w = self.world
        now = w.clock.now_s()
        approach_starts = t_close_s - self.cfg.dynamic.approach_s
        opening = max(w.gripper.width_m(), self.pre_close_width(width_m))
        lowest = self._hand_lowest_offset_m(T_pre, opening)
        hits: list[str] = []
        with w.clock.compute("closed_loop:motion_check"):
            routes = candidate_routes(
                self.kin,
                w.arm.limits,
                w.arm.joint_positions(),
                q_pre,
                T_pre,
                now,
                approach_starts,
                lowest,
                self.loop.clutter_top_z_m(now),
                self.cfg.closed_loop.route,
            )
            for late in routes:
                # Standing where the arm is may not be safe (beside the clutter after a rejected
                # grasp, the objects come on): then the same route, leaving at once.
                for route in (late, dataclasses.replace(late, depart_s=now)):
                    check = self._motion_check(route.trajectory(now, approach_starts), opening)
                    if check.clear:
                        self._route = (np.array(T_world_grasp, dtype=float), route)
                        return True
                    hits.append(f"{check.hit_link}/{check.hit_box or '-'} on the {check.hit_obstacle}")
                    if late.depart_s <= now or (check.hit_time_s or now) >= late.depart_s:
                        break
        self.log["blocked_moves"] += 1
        for what in hits:
            self.log["blocked_by"][what] = self.log["blocked_by"].get(what, 0) + 1
        log.debug("%s: every route to a pregrasp is blocked (%s)", self.name, "; ".join(hits))
        return False

    def arrival_s(self, T_world_grasp: FloatArray) -> float | None:
        """When the route :meth:`path_is_clear` kept for this grasp reaches its pregrasp."""
        if self._route is None or not np.allclose(self._route[0], T_world_grasp):
            return None
        route = self._route[1]
        return route.depart_s + route.motion_s

    def move_to_pregrasp(self, T_world_grasp: FloatArray, q_grasp_rad: FloatArray, width_m: float) -> float:
        """Take the route :meth:`path_is_clear` found for this grasp: stand until it leaves, then its
        legs. Returns the time in motion (the stand is a wait, not motion)."""
        if self._route is None or not np.allclose(self._route[0], T_world_grasp):
            return super().move_to_pregrasp(T_world_grasp, q_grasp_rad, width_m)
        route = self._route[1]
        self._route = None
        w = self.world
        w.clock.wait_until(route.depart_s, "wait_before_pregrasp")
        self.raise_if_stopped()
        w.gripper.open(self.pre_close_width(width_m), blocking=False)
        legs = route.legs
        if np.max(np.abs(w.arm.joint_positions() - legs[0].start)) > 1e-4:
            # Compute after the check moved nothing, but a stand can drift a real arm by a hair.
            legs = (plan_point_to_point(w.arm.joint_positions(), legs[0].end, w.arm.limits), *legs[1:])
        for leg in legs:
            w.arm.move(leg, "motion:to_pregrasp")
        self.log.setdefault("routes", []).append(
            {"via": route.via, "left_s": round(route.depart_s, 3), "motion_s": round(route.motion_s, 3)}
        )
        return route.motion_s

    # -- the wait at the pregrasp: look, re-register, correct, check ---------------------------------
    def wait_for_object(
        self, wait_s: float, T_world_grasp: FloatArray, width_m: float, t_close_s: float
    ) -> GraspDecision:
        """Look at the target while waiting; the grasp corrected to where it will be, or a rejection."""
        w = self.world
        cl = self.cfg.closed_loop
        obj = self.loop.objects[self.name]
        t_end = w.clock.now_s() + max(wait_s, 0.0)
        # The grasp relative to the target as planned for this state (the plan moved it with the
        # target's predicted offset): corrected, it moves with the target's tracked pose.
        T_model_grasp = invert(self._planned_model_pose(T_world_grasp, t_close_s)) @ T_world_grasp
        last_view = None
        # Look in the last part of the wait: the object arrives at the grasp at the end of the
        # approach, so the latest frames see it nearest to where the jaws will close (and the
        # earliest may not see it at all: it is still upstream, out of the camera's view).
        window_s = min(max(wait_s, 0.0), cl.observe_window_s)
        if max(wait_s, 0.0) - window_s >= cl.belt_check_early_s and cl.belt_change_tolerance_m > 0.0:
            # A wait long enough has one look at its start too, for the belt: when the belt runs
            # faster than assumed, the clutter is here early, and by the window may have passed.
            # Only the belt: the target itself may still be out of view, and is left to the window.
            for frame in self._depth_frames(1.0 / cl.observe_fps_hz):
                with w.clock.compute("closed_loop:belt_check"):
                    self._check_belt(self._cut(frame, obj)[2])
                break
        w.clock.wait_until(t_end - window_s, "wait_for_object")
        for frames, frame in enumerate(self._depth_frames(window_s), start=1):
            with w.clock.compute("closed_loop:reregistration"):
                view, rr = self._look(frame, obj, check_belt=frames == 1 and cl.belt_change_tolerance_m > 0.0)
            if rr is not None and rr.ok and self.loop.on_reregistered is not None:
                self.loop.on_reregistered(self.name, rr.T_world_model, obj.scale, frame.stamp_s)
            last_view = view
            if frames >= cl.max_frames:
                break
        w.clock.wait_until(t_end, "wait_for_object")
        self.raise_if_stopped()
        # Close where the target will be when the approach ends: the approach is planned first,
        # since the joint limits can stretch it beyond approach_s (a long descent from a high wait).
        t_close = max(t_close_s, w.clock.now_s() + self.cfg.dynamic.approach_s)
        T_corrected = self.loop.predicted_pose(self.name, t_close) @ T_model_grasp
        if last_view is not None:
            T_model_grasp = T_model_grasp @ self._centring(T_corrected, width_m, t_close, last_view)
            T_corrected = self.loop.predicted_pose(self.name, t_close) @ T_model_grasp
        try:
            path = self.approach_path(T_corrected, self.cfg.dynamic.approach_s)
            if path.duration_s > t_close - w.clock.now_s() + 1e-3:
                t_close = w.clock.now_s() + path.duration_s
                T_corrected = self.loop.predicted_pose(self.name, t_close) @ T_model_grasp
                path = self.approach_path(T_corrected, path.duration_s)
        except UnreachableError:
            return self._reject("approach_unreachable", {})
        self._approach = (T_corrected, path)
        return self._check(T_world_grasp, T_corrected, width_m, t_close, last_view)

    # -- between future states ---------------------------------------------------------------------
    def give_way(self) -> None:
        """Where the hand stands in the clutter's way, raise it over the clutter.

        After a rejected grasp, or a move that came too late for its state, the hand waits at a
        pregrasp it will not use while the belt brings the objects on: within a few tenths of a
        second every route from there starts inside the target's margin and is blocked (measured on
        P2-C5-A6 at 5.5 cm/s: every route of the second target's last 30 states, until the belt's
        end). Whether it stands in the way is the motion check of standing still for ``dt_s``. It
        then rises straight up (at least ``route.step_up_m``) until the hand's lowest point is
        ``route.over_clearance_m`` above the clutter's top, where the next route starts. The rise is
        checked against the neighbours and the belt, not against the target the hand stands beside
        (it starts inside the target's margin by the premise).
        """
        w = self.world
        rc = self.cfg.closed_loop.route
        if rc.step_up_m <= 0.0:
            return
        q = w.arm.joint_positions()
        with w.clock.compute("closed_loop:motion_check"):
            if self._motion_check(JointTrajectory.hold(q, self.cfg.dynamic.dt_s)).clear:
                return
            T = self.kin.tcp_pose(q)
            lowest = float(T[2, 3]) + self._hand_lowest_offset_m(T, w.gripper.width_m())
            top = self.loop.clutter_top_z_m(w.clock.now_s())
            up_m = max(rc.step_up_m, top + rc.over_clearance_m - lowest)
            try:
                path = rise_path(self.kin, q, up_m, up_m / rc.descent_speed_m_s, w.arm.limits, 0.0)
            except UnreachableError:
                return
            clear = self._motion_check(path, with_target=False).clear
        if clear:
            w.arm.move(path, "motion:give_way")
            self.log["gave_way"] = self.log.get("gave_way", 0) + 1

    def _housing(self) -> tuple[Box, ...]:
        """The boxes mounted on the flange that the motion check counts as part of the hand."""
        return (camera_housing_box(self.world.camera.T_flange_camera),)

    def _hand_lowest_offset_m(self, T_world_tcp: FloatArray, opening_m: float) -> float:
        """How far (m, <= 0) the hand's lowest corner, camera housing included, lies below the TCP
        at this pose's orientation and this opening."""
        hand = hand_at_width(self.world.gripper.spec, opening_m, self._housing())
        return hand_lowest_offset_m(hand_corners_tcp(hand), T_world_tcp[:3, :3])

    def _motion_check(
        self, trajectory: JointTrajectory, opening_m: float | None = None, with_target: bool = True
    ) -> Any:
        """The motion check of ``trajectory`` from now against the clutter's and (``with_target``)
        the target's predicted points, the belt and the hand with its camera housing."""
        w = self.world
        return motion_is_clear(
            trajectory,
            self.kin,
            w.gripper.spec,
            w.gripper.width_m() if opening_m is None else opening_m,
            lambda t: self.loop.clutter_points_at(t, skip=self.name),
            w.clock.now_s(),
            self.cfg.closed_loop.motion,
            target_points_at=(lambda t: self.loop.object_points_at(self.name, t)) if with_target else None,
            belt=w.cell.belt,
            flange_boxes=self._housing(),
        )

    def approach_path(self, T_world_grasp: FloatArray, approach_s: float) -> JointTrajectory:
        """The approach planned at the decision, when it is the one asked for; else a new one."""
        if self._approach is not None and np.allclose(self._approach[0], T_world_grasp):
            return self._approach[1]
        return super().approach_path(T_world_grasp, approach_s)

    def _cut(
        self, frame: Any, obj: TrackedObject, margin_m: float | None = None
    ) -> tuple[FloatArray, Any, Any]:
        """The target's predicted pose at the frame, its box, and the frame's points cut around it."""
        w = self.world
        cl = self.cfg.closed_loop
        tcp = tcp_at_capture(frame, w.camera.T_flange_camera, w.gripper.spec)
        T = self.loop.predicted_pose(self.name, frame.stamp_s)
        b = predicted_box(T, obj.model.mesh.bounds, obj.scale)
        cfg = cl.view if margin_m is None else dataclasses.replace(cl.view, margin_m=margin_m)
        return (
            T,
            b,
            cut_out_target(frame, tcp, w.gripper.spec, w.gripper.width_m(), b, w.cell.belt.top_z_m, cfg),
        )

    def _look(self, frame: Any, obj: TrackedObject, check_belt: bool = False) -> tuple[Any, Any]:
        """One frame: cut the target out around its predicted pose, re-register, update the track.

        With ``check_belt`` the belt is checked first (:meth:`_check_belt`, before any track takes
        this frame): if the tracks move with a new belt speed, the target is cut out again around
        its new prediction. When the re-registration fails (the target is not where it was
        predicted: pushed, or the belt changed speed) the target is looked for again in a wider gate,
        from its observed piece's centre. Returns the view the check is made on and the
        re-registration (None when nothing was usable).
        """
        w = self.world
        cl = self.cfg.closed_loop
        track = self.loop.tracks.get(self.name)

        T_pred, box, view = self._cut(frame, obj)
        if check_belt:
            with w.clock.compute("closed_loop:belt_check"):
                moved = self._check_belt(view)
            if moved:
                T_pred, box, view = self._cut(frame, obj)
        rr = reregister(obj.model, obj.scale, T_pred, view, cl.reregistration) if view.usable else None
        how = "predicted"
        reacquired: dict[str, Any] = {}
        if rr is None or not rr.ok:
            _, _, view_w = self._cut(frame, obj, cl.reacquire_margin_m)
            if view_w.usable:
                T_start = T_pred.copy()
                T_start[:2, 3] += view_w.target_points_world[:, :2].mean(axis=0) - box.T_parent_box[:2, 3]
                relaxed = dataclasses.replace(cl.reregistration, max_correction_m=cl.reacquire_margin_m)
                rr_w = reregister(obj.model, obj.scale, T_start, view_w, relaxed)
                shift = float(np.linalg.norm(rr_w.T_world_model[:2, 3] - T_pred[:2, 3]))
                reacquired = {"ok": rr_w.ok, "reason": rr_w.reason, "shift_m": round(shift, 4)}
                if rr_w.ok and shift <= cl.reacquire_max_m:
                    view, rr, how = view_w, rr_w, "reacquired"
            else:
                reacquired = {"ok": False, "reason": f"{view_w.n_target} points in the wide gate"}
        if rr is not None and rr.ok:
            # A large turn from a partial view of a near-symmetric shape (a can matched to a brick)
            # is not trusted: the position is, the yaw is left to the track.
            dyaw = _yaw_between(T_pred, rr.T_world_model)
            yaw_ok = track.symmetry in ("none", "box") and abs(dyaw) <= cl.max_yaw_step_rad
            m = PoseMeasurement.from_transform(
                rr.T_world_model,
                cl.tracker.pregrasp,
                track.predict(frame.stamp_s).T_planar_object,
                use_yaw=yaw_ok,
            )
            self.loop.tracks.update(self.name, frame.stamp_s, m)
        entry: dict[str, Any] = {"stamp_s": round(frame.stamp_s, 4), "points": view.n_target, "how": how}
        if reacquired:
            entry["reacquire"] = reacquired
        if rr is not None:
            entry.update(
                {
                    "ok": rr.ok,
                    "reason": rr.reason,
                    "fitness": round(rr.fitness, 3),
                    "rmse_m": round(rr.rmse_m, 5),
                    "correction": np.round(
                        [*(rr.T_world_model[:2, 3] - T_pred[:2, 3]), _yaw_between(T_pred, rr.T_world_model)],
                        4,
                    ).tolist(),
                    "seconds": round(rr.seconds, 4),
                }
            )
        else:
            entry.update({"ok": False, "reason": "too few target points in view"})
        self.log["reregistrations"].append(entry)
        return view, rr

    def _check_belt(self, view: Any) -> bool:
        """Fit the whole view to the clutter's predicted points, shifted along the belt: a clear shift
        means the belt changed speed, and every track moves with it (``TrackedClutter.check_belt``).
        Run before any track takes the frame. Returns whether the tracks moved."""
        observed = np.vstack([view.target_points_world, view.other_points_world])
        fit = fit_clutter_shift(
            observed, self.loop.clutter_points_at(view.stamp_s), self.cfg.closed_loop.belt_check
        )
        self.log.setdefault("belt_checks", []).append(fit.to_dict())
        if not fit.found:
            if fit.score_unshifted >= self.cfg.closed_loop.belt_check.min_score:
                # The clutter is where its tracks put it: the speed is confirmed up to this frame, so
                # a later change is measured over the time since (not since the last shift seen).
                self.loop.check_belt(view.stamp_s, 0.0)
            return False
        change = self.loop.check_belt(view.stamp_s, fit.shift_x_m)
        if change is not None:
            self.speed_m_s = self.loop.speed_m_s  # this attempt too follows the belt at its new speed
            log.warning(
                "%s: the clutter is %.1f mm along the belt from its tracks: the belt runs at %.4f m/s, "
                "not %.4f; every track moves at the new speed",
                self.name,
                1e3 * fit.shift_x_m,
                change["to_m_s"],
                change["from_m_s"],
            )
            self.log["belt_change"] = change
        return change is not None

    def _planned_model_pose(self, T_world_grasp: FloatArray, t_close_s: float) -> FloatArray:
        """Where the plan put the target for this grasp: its global pose moved like the grasp was."""
        obj = self.loop.objects[self.name]
        T = obj.T_world_model_global.copy()
        T[:3, 3] += self.loop.plan.offset_m + self.loop.motion_for(self.name, 0.0).offset_at(t_close_s)
        return T

    def _check(
        self,
        T_planned: FloatArray,
        T_corrected: FloatArray,
        width_m: float,
        t_close_s: float,
        view: Any,
    ) -> GraspDecision:
        cl = self.cfg.closed_loop
        shift = T_corrected[:3, 3] - T_planned[:3, 3]
        turn = _rotation_angle(T_planned[:3, :3].T @ T_corrected[:3, :3])
        entry: dict[str, Any] = {
            "correction_m": np.round(shift, 4).tolist(),
            "correction_rad": round(turn, 4),
        }
        if float(np.linalg.norm(shift[:2])) > cl.max_correction_m or turn > cl.max_correction_rad:
            return self._reject("correction_too_large", entry)
        if self.kin.ik_nearest(T_corrected, self.world.arm.joint_positions()) is None:
            return self._reject("corrected_grasp_unreachable", entry)
        if view is not None:
            with self.world.clock.compute("closed_loop:verification"):
                dt = t_close_s - view.stamp_s
                target = self._target_seen(view, t_close_s)
                other = view.other_points_world + np.array([self.speed_m_s * dt, 0.0, 0.0])
                # The jaws open for the object as seen: a reference narrower than the object (a
                # scaled model of another shape) would put the pads on its edges.
                seen_w = seen_width_m(T_corrected, target, self.world.gripper.spec)
                if seen_w > width_m:
                    entry["width_seen_m"] = round(seen_w, 4)
                    width_m = seen_w
                if width_m + 2.0 * self.cfg.static.pre_close_clearance_m > self.world.gripper.spec.stroke_m:
                    return self._reject("wider_than_the_stroke", entry)
                planner = dataclasses.replace(self.cfg.static, pregrasp_distance_m=self.backoff_m(T_planned))
                verdict = verify_grasp(
                    T_corrected,
                    width_m,
                    target,
                    other,
                    self.world.gripper.spec,
                    cl.verification,
                    self.world.cell.belt,
                    planner,
                    contacts_in_view(T_corrected, width_m, view, t_close_s, self.loop, self.name),
                )
            entry["verification"] = {
                "ok": verdict.ok,
                "reason": verdict.reason,
                "contact_distance_m": [
                    round(float(d), 4) if np.isfinite(d) else None for d in verdict.contact_distance_m
                ],
                "n_between_jaws": int(verdict.n_between_jaws),
                "n_other_in_hand": int(verdict.n_other_in_hand),
            }
            if not verdict.ok:
                return self._reject(str(verdict.reason), entry)
        self.log["executed"] = entry
        return GraspDecision(T_corrected, width_m)

    def _centring(self, T_world_grasp: FloatArray, width_m: float, t_close_s: float, view: Any) -> FloatArray:
        """A move (4, 4, TCP frame) along the jaw axis that centres the jaws on the target as seen.

        The jaws close symmetrically about the TCP: a grasp off the object's middle (a reference of
        another shape, a registration a few millimetres off) pushes it aside as the first pad
        touches. Only when both contacts were in view (a half-seen object's middle is not its
        middle) and the move is at most ``max_centring_m``.
        """
        move = np.eye(4)
        cl = self.cfg.closed_loop
        if cl.max_centring_m <= 0.0:
            return move
        if not contacts_in_view(T_world_grasp, width_m, view, t_close_s, self.loop, self.name).all():
            return move
        target = view.target_points_world + (
            self.loop.displacement_at(self.name, t_close_s)
            - self.loop.displacement_at(self.name, view.stamp_s)
        )
        offset = seen_middle_m(T_world_grasp, target, self.world.gripper.spec)
        if offset is not None and 1e-4 < abs(offset) <= cl.max_centring_m:
            move[1, 3] = offset
            self.log["centring_m"] = round(offset, 4)
        return move

    def _target_seen(self, view: Any, t_s: float) -> FloatArray:
        """The target's points in ``view`` moved with its track to where they will be at ``t_s``."""
        loop = self.loop
        return view.target_points_world + (
            loop.displacement_at(self.name, t_s) - loop.displacement_at(self.name, view.stamp_s)
        )

    def _reject(self, reason: str, entry: dict[str, Any]) -> GraspDecision:
        entry["rejected"] = reason
        self.log["checks"].append(entry)
        log.info("%s: grasp rejected at the pregrasp (%s)", self.name, reason)
        return GraspDecision(None, 0.0, reason, along_jaw=reason == "wider_than_the_stroke")

    def _depth_frames(self, duration_s: float) -> Any:
        cam = self.world.camera
        fps = self.cfg.closed_loop.observe_fps_hz
        try:
            return cam.stream(duration_s, fps, with_ids=False, with_rgb=False)  # type: ignore[call-arg]
        except TypeError:
            return cam.stream(duration_s, fps)


def _between_the_fingers(
    T_world_grasp: FloatArray, target_points_world: FloatArray, gripper: Any
) -> FloatArray:
    """Jaw-axis coordinates (k,) of the target's points the fingers would pass (at a depth the
    fingers span, within their width across), TCP frame."""
    if len(target_points_world) == 0:
        return np.zeros(0)
    T_tcp_world = invert(T_world_grasp)
    p = target_points_world @ T_tcp_world[:3, :3].T + T_tcp_world[:3, 3]
    between = (
        (p[:, 2] >= gripper.palm_end_z_m)
        & (p[:, 2] <= gripper.fingertip_z_m)
        & (np.abs(p[:, 0]) <= gripper.finger_width_m / 2.0 + 0.005)
    )
    return p[between, 1]


def seen_width_m(T_world_grasp: FloatArray, target_points_world: FloatArray, gripper: Any) -> float:
    """The opening (m) the target's observed points ask for between the jaws, centred on the TCP:
    twice the farthest point from the jaw plane, of the points the fingers would pass."""
    y = _between_the_fingers(T_world_grasp, target_points_world, gripper)
    return float(2.0 * np.abs(y).max()) if len(y) else 0.0


def seen_middle_m(T_world_grasp: FloatArray, target_points_world: FloatArray, gripper: Any) -> float | None:
    """Where (m, along the jaw axis from the TCP) the middle of the target's observed points between
    the fingers lies, or None when none are."""
    y = _between_the_fingers(T_world_grasp, target_points_world, gripper)
    return float((y.max() + y.min()) / 2.0) if len(y) else None


def contacts_in_view(
    T_world_grasp: FloatArray, width_m: float, view: Any, t_close_s: float, loop: TrackedClutter, name: str
) -> NDArray[np.bool_]:
    """Mask (2,) of the grasp's two contacts that fell inside the frame the view was cut from.

    The contacts are moved back from the time of closing to the frame's time with the target's track,
    projected into that frame's camera and kept 10 px inside its edges: the camera sits beside the
    TCP, so from a pregrasp it often sees only the near half of the target.
    """
    offsets = np.array([0.5, -0.5])[:, None] * width_m * T_world_grasp[:3, 1][None, :]
    contacts = T_world_grasp[:3, 3][None, :] + offsets
    contacts = contacts - (loop.displacement_at(name, t_close_s) - loop.displacement_at(name, view.stamp_s))
    T_camera_world = invert(np.asarray(view.T_world_camera, dtype=float))
    p = contacts @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    K = view.intrinsics
    margin = 10.0
    out = np.zeros(2, dtype=bool)
    for i, (x, y, z) in enumerate(p):
        if z <= 1e-3:
            continue
        u, v = K.fx_px * x / z + K.cx_px, K.fy_px * y / z + K.cy_px
        out[i] = margin <= u <= K.width_px - margin and margin <= v <= K.height_px - margin
    return out


def _yaw_between(T_a: FloatArray, T_b: FloatArray) -> float:
    """Turn (rad) about world z from pose ``T_a`` to ``T_b`` (4, 4), in [-π, π)."""
    R = T_b[:3, :3] @ T_a[:3, :3].T
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _rotation_angle(R: FloatArray) -> float:
    """Angle (rad) of a rotation matrix (3, 3)."""
    return float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
