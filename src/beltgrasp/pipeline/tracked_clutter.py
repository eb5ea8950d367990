"""The clutter as the closed loop follows it: one Kalman track per planned object.

Started after local detection (:meth:`TrackedClutter.start`) from the global view's registrations,
the belt-speed estimate and the leading edge at ``t_2``; updated by every re-registration from the
pregrasp (:mod:`beltgrasp.pipeline.closed_loop`). It answers where each object, and the clutter's
points, will be at a given time, and gives Algorithm 1 its motion model (:class:`TrackedMotion`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from beltgrasp.geometry.planar import planar_symmetry
from beltgrasp.grasping.static_types import PlannedObject, StaticPlan
from beltgrasp.interfaces import World
from beltgrasp.matching.matcher import MatchResult
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.perception.object_track_types import LeadingEdgeMeasurement
from beltgrasp.perception.object_tracks import ObjectTracks
from beltgrasp.perception.speed_types import SpeedEstimate
from beltgrasp.pipeline.config import PipelineConfig

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)

Reregistered = Callable[[str, FloatArray, float, float], None]
"""``(object name, T_world_model, scale, stamp_s)``: told of every accepted re-registration, at once
(nothing has moved since the frame), so the twin's judge can measure it against the truth."""


@dataclass
class TrackedObject:
    """One planned object as the closed loop follows it.

    Attributes:
        name: its name in the plan.
        model: the reference model (its canonical frame; scaled by ``scale`` on the object).
        scale: the match's scale.
        T_world_model_global: the registered pose (4, 4) at the global view.
        points_world_global: observed and model points (n, 3) at the global view, world frame.
        entry: the object's static plan (grasps at ``p_0``).
    """

    name: str
    model: ObjectModel
    scale: float
    T_world_model_global: FloatArray
    points_world_global: FloatArray
    entry: PlannedObject


@dataclass(frozen=True)
class TrackedMotion:
    """Algorithm 1's motion model from a target's track (a ``dynamic_planner.MotionModel``).

    Attributes:
        t_2_s: the time future states are counted from (``t_2``, or now for later objects).
        tracks: the tracks.
        name: the target's name.
        xy_at_p0: the target's planar position in the static plan (at ``p_0``).
    """

    t_2_s: float
    tracks: ObjectTracks
    name: str
    xy_at_p0: FloatArray

    def offset_at(self, t_s: float) -> FloatArray:
        """Translation (3,) from the target's place in the plan at ``p_0`` to its predicted one at ``t_s``."""
        xy = self.tracks.get(self.name).predict(t_s).position_xy_m
        return np.array([xy[0] - self.xy_at_p0[0], xy[1] - self.xy_at_p0[1], 0.0])


@dataclass
class TrackedClutter:
    """The closed loop's state over one cycle: the tracks and what is known of each object.

    Build it with :meth:`start` after local detection.
    """

    world: World
    config: PipelineConfig
    tracks: ObjectTracks
    objects: dict[str, TrackedObject]
    plan: StaticPlan
    speed_m_s: float
    on_reregistered: Reregistered | None = None
    placed: set[str] = field(default_factory=set)
    speed_std_m_s: float = 1e-4
    belt_checked_s: float = 0.0
    belt_changes: list[dict[str, float]] = field(default_factory=list)

    @classmethod
    def start(
        cls,
        world: World,
        config: PipelineConfig,
        plan: StaticPlan,
        matches: list[MatchResult],
        detection_of: dict[str, int],
        database: ObjectDatabase,
        t_global_s: float,
        speed: SpeedEstimate,
        lead_global_x_m: float,
        on_reregistered: Reregistered | None = None,
    ) -> TrackedClutter:
        """Tracks from the global view's registrations, the speed estimate and the leading edge at ``t_2``.

        Args:
            world: the cell.
            config: the pipeline's settings.
            plan: the static plan (its entries name the objects).
            matches: the global view's matches (one per detection).
            detection_of: each planned object's index into the detections (and ``matches``).
            database: the database the references come from.
            t_global_s: capture time of the global frame.
            speed: the speed estimate (``t_2``, ``p_2``, ``v``).
            lead_global_x_m: the clutter's frontmost observed x at the global view.
            on_reregistered: told of every accepted re-registration.
        """
        cl = config.closed_loop
        tracks = ObjectTracks(cl.tracker)
        objects: dict[str, TrackedObject] = {}
        for entry in plan.sequence:
            match = matches[detection_of[entry.name]]
            if match.T_world_model is None or match.reference is None:
                continue
            model = database.get(match.reference)
            T = np.asarray(match.T_world_model, dtype=float)
            symmetry = planar_symmetry(model.symmetry, T)
            tracks.create(
                entry.name,
                t_global_s,
                T,
                speed.speed_m_s,
                symmetry,
                velocity_std_m_s=max(speed.std_m_s, 1e-4),
            )
            # The clutter rides the belt as one: the leading edge seen at t_2 places every object.
            offset = lead_global_x_m - float(T[0, 3])
            tracks.update(
                entry.name,
                speed.t_2_s,
                LeadingEdgeMeasurement(float(speed.p_2_world[0]), offset, cl.tracker.leading_edge_x_std_m),
            )
            points = entry.object.collision_points_world - plan.offset_m  # back at the global view
            objects[entry.name] = TrackedObject(entry.name, model, match.scale, T, points, entry)
        return cls(
            world,
            config,
            tracks,
            objects,
            plan,
            speed.speed_m_s,
            on_reregistered,
            speed_std_m_s=max(speed.std_m_s, 1e-4),
            belt_checked_s=speed.t_2_s,
        )

    def check_belt(self, t_s: float, shift_x_m: float) -> dict[str, float] | None:
        """The clutter was seen ``shift_x_m`` along the belt from where the tracks put it at ``t_s``
        (:func:`beltgrasp.perception.clutter_shift.fit_clutter_shift`): did the belt change speed?

        A shift beyond ``belt_change_tolerance_m`` that implies a speed change of at least
        ``belt_change_min_fraction`` (and at most ``belt_change_max_fraction``) is the belt's: its speed
        changed at some time since it was last confirmed (``belt_checked_s``), and the clutter rides it
        as one. So the speed becomes ``v + dx / (t - belt_checked_s)`` (at least the change; a later
        check refines it), and every track still on the belt is moved by ``dx`` and on at the new speed:
        later targets are planned on it. A shift within the tolerance confirms the speed up to ``t_s``.

        Returns:
            The change applied (``at_s``, ``from_m_s``, ``to_m_s``, ``shift_x_m``), or None.
        """
        cl = self.config.closed_loop
        tol = cl.belt_change_tolerance_m
        elapsed = t_s - self.belt_checked_s
        if tol <= 0.0:
            return None
        if abs(shift_x_m) <= tol:
            self.belt_checked_s = max(self.belt_checked_s, t_s)
            return None
        if elapsed < cl.belt_change_min_elapsed_s:
            return None  # too soon after the last check to read a shift as a speed
        v_old = self.speed_m_s
        v_new = v_old + shift_x_m / elapsed
        fraction = abs(v_new - v_old) / v_old
        if fraction < cl.belt_change_min_fraction and not self.belt_changes:
            # Within what the neighbours' registrations err by: the speed stands. (Once the belt has
            # changed, a smaller correction refines the first estimate, which undershoots.)
            return None
        if fraction > cl.belt_change_max_fraction:
            log.info(
                "a clutter shift of %.1f mm in %.2f s would put the belt at %.4f m/s, not %.4f: not believed",
                1e3 * shift_x_m,
                elapsed,
                v_new,
                v_old,
            )
            return None
        std = max(abs(shift_x_m) / elapsed, self.speed_std_m_s)  # when it changed is not known
        for name in self.tracks:
            if name not in self.placed:
                track = self.tracks.get(name)
                track.follow_belt(max(t_s, track.t_s), shift_x_m, max(abs(shift_x_m) / 4.0, 1e-3), v_new, std)
        self.speed_m_s = v_new
        self.speed_std_m_s = std
        self.belt_checked_s = t_s
        change = {
            "at_s": round(t_s, 4),
            "from_m_s": round(v_old, 5),
            "to_m_s": round(v_new, 5),
            "shift_x_m": round(shift_x_m, 4),
        }
        self.belt_changes.append(change)
        return change

    def motion_for(self, name: str, t_2_s: float) -> TrackedMotion:
        """Algorithm 1's motion model for target ``name``, future states counted from ``t_2_s``."""
        obj = self.objects[name]
        xy_p0 = obj.T_world_model_global[:2, 3] + self.plan.offset_m[:2]
        return TrackedMotion(t_2_s, self.tracks, name, xy_p0)

    def displacement_at(self, name: str, t_s: float) -> FloatArray:
        """How far (3,) object ``name`` has moved from the global view by ``t_s``, by its track (planar)."""
        obj = self.objects[name]
        xy = self.tracks.get(name).predict(t_s).position_xy_m
        return np.array([xy[0] - obj.T_world_model_global[0, 3], xy[1] - obj.T_world_model_global[1, 3], 0.0])

    def clutter_top_z_m(self, t_s: float) -> float:
        """The highest point of the objects still on the belt (their height does not change)."""
        tops = [
            float(o.points_world_global[:, 2].max()) for n, o in self.objects.items() if n not in self.placed
        ]
        return max(tops) if tops else self.world.cell.belt.top_z_m

    def object_points_at(self, name: str, t_s: float) -> FloatArray:
        """Object ``name``'s points (n, 3) at its predicted place at ``t_s``, world."""
        return self.objects[name].points_world_global + self.displacement_at(name, t_s)

    def clutter_points_at(self, t_s: float, skip: str | None = None) -> FloatArray:
        """Every object still on the belt at its predicted place at ``t_s``: points (n, 3), world."""
        parts = [
            o.points_world_global + self.displacement_at(n, t_s)
            for n, o in self.objects.items()
            if n not in self.placed and n != skip
        ]
        return np.vstack(parts) if parts else np.zeros((0, 3))

    def predicted_pose(self, name: str, t_s: float) -> FloatArray:
        """The target's predicted pose (4, 4) at ``t_s`` (planar from the track, the rest registered)."""
        return self.tracks.get(name).predict(t_s).T_world_object()
